"""The physics-only time of a piece of work: what the same simulation costs in the
native physics seam alone.

    with recording() as calls:
        work()                      # anything that steps NativePhysics (stepwise envs)
    floor_s = replay(calls)         # wall seconds of the same resets and advances alone

:func:`recording` logs every ``NativePhysics.reset`` and ``advance`` call (the arguments,
copied) of every native physics built while it is open; :func:`replay` builds fresh
physics of the same sizes and settings and makes the same calls again, timing them: the
same trajectories (the physics is deterministic), with nothing around them. The ratio of
a piece of work's wall time to this is how far it is from its physics floor (issue 34).
Physics built before the recording are replayed from a copy of their state at their
first advance. Record with ``env.rollout="stepwise"`` (the compiled episode path calls the physics
kernel directly, not the seam).
"""

from __future__ import annotations

import contextlib
import copy
import time

import numpy as np

from cpgrl.envs.physics.native import NativePhysics


@contextlib.contextmanager
def recording():
    calls: list[tuple] = []  # (physics index, "reset" | "advance" | "hip", args)
    made: list[NativePhysics] = []
    init, reset, advance, hip, limits = (NativePhysics.__init__, NativePhysics.reset,
                                         NativePhysics.advance, NativePhysics.set_hip_mass,
                                         NativePhysics.set_blowup_limits)  # fmt: skip

    def _init(self, n, config=None, terrain=None, gate_ankle=True):
        init(self, n, config, terrain, gate_ankle)
        self._rec = len(made)
        made.append(self)
        calls.append((self._rec, "new", (n, self.config, self.terrain, gate_ankle)))

    def _reset(self, idx, q, dq):
        if hasattr(self, "_rec"):
            calls.append((self._rec, "reset", (np.array(idx), np.array(q), np.array(dq))))
        return reset(self, idx, q, dq)

    def _advance(self, torques, active, push=None):
        if not hasattr(self, "_rec"):  # built before the recording: replayed from a copy
            self._rec = len(made)
            made.append(self)
            calls.append((self._rec, "copy", copy.deepcopy(self)))
        calls.append((self._rec, "advance", (np.array(torques), np.array(active), push)))
        return advance(self, torques, active, push)

    def _hip(self, idx, mass):
        calls.append((self._rec, "hip", (np.array(idx), np.array(mass))))
        return hip(self, idx, mass)

    def _limits(self, v_limit=np.inf, z_limit=np.inf):
        if hasattr(self, "_rec"):
            calls.append((self._rec, "limits", (v_limit, z_limit)))
        return limits(self, v_limit, z_limit)

    patched = {"__init__": _init, "reset": _reset, "advance": _advance, "set_hip_mass": _hip,
               "set_blowup_limits": _limits}  # fmt: skip
    saved = {k: getattr(NativePhysics, k) for k in patched}
    for k, fn in patched.items():
        setattr(NativePhysics, k, fn)
    try:
        yield calls
    finally:
        for k, fn in saved.items():
            setattr(NativePhysics, k, fn)


def replay(calls: list[tuple]) -> float:
    """Wall seconds of the recorded resets and advances, made again on fresh physics."""
    phys: dict[int, NativePhysics] = {}
    wall = 0.0
    for k, kind, args in calls:
        if kind == "copy":
            phys[k] = copy.deepcopy(args)
            continue
        if kind == "new":
            n, config, terrain, gate = args
            phys[k] = NativePhysics(n, config, terrain, gate)
            continue
        if kind == "limits":
            phys[k].set_blowup_limits(*args)
            continue
        t0 = time.perf_counter()
        if kind == "reset":
            phys[k].reset(*args)
        elif kind == "advance":
            phys[k].advance(*args)
        else:
            phys[k].set_hip_mass(*args)
        wall += time.perf_counter() - t0
    return wall
