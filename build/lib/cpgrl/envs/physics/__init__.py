"""The batched physics seam (:mod:`.base`) and its backends: :mod:`.bullet` (PyBullet,
the default and the reference) and :mod:`.native` (the model compiled, batched)."""

from __future__ import annotations

from cpgrl.envs.physics.base import PhysicsBase, PhysicsConfig, PushSchedule

BACKENDS = ("bullet", "native")


def make_physics(backend: str, n: int, config: PhysicsConfig, terrain, gate_ankle: bool = True):
    """A backend of the seam by name, with ``n`` sub-envs."""
    if backend == "bullet":
        from cpgrl.envs.physics.bullet import BulletPhysics

        return BulletPhysics(n, config, terrain, gate_ankle=gate_ankle)
    if backend == "native":
        from cpgrl.envs.physics.native import NativePhysics

        return NativePhysics(n, config, terrain, gate_ankle=gate_ankle)
    raise ValueError(f"env.backend must be one of {BACKENDS}, got {backend!r}")


__all__ = ["BACKENDS", "PhysicsBase", "PhysicsConfig", "PushSchedule", "make_physics"]
