"""Taga's biped as a TorchRL environment (body only: the action is the six joint torques).

MDP (one RL step = ``n_substeps`` physics steps of ``physics.dt``, the action held):

* **Action** ``"action"``, shape ``(*batch, 6)``: model torques ``(Tr1 .. Tr6)`` in N m,
  right hip, left hip, right knee, left knee, right ankle, left ankle (spec
  ``taga_biped.md`` section 2; positive increases the angle it acts on). The ankle
  torques act only on a stance shank. Values are clamped to ``torque_limits``; a wrong
  shape or a non-finite value raises ``ValueError``.
* **Observation** (each its own key; angles from vertical, positive = distal end behind):

  ===================  =====  ==================================================
  key                  size   content
  ===================  =====  ==================================================
  ``hip_pos``          2      hip (x, z), m
  ``hip_vel``          2      hip (dx, dz), m/s
  ``theta``            4      thigh_r, thigh_l, shank_r, shank_l, rad
  ``dtheta``           4      their rates, rad/s
  ``foot_height``      2      z of the right and left foot, m
  ``contact``          2      contact flags (c_r, c_l), 0 or 1
  ``grf``              4      ground forces (Fx_r, Fz_r, Fx_l, Fz_l), N
  ``time``             1      simulated time since reset, s
  ``reward_height``    1      weighted height term of the reward
  ``reward_speed``     1      weighted speed term of the reward
  ``fall``             1      True when the episode ended by a fall
  ``nonfinite``        1      True when it ended by a simulator blow-up
  ===================  =====  ==================================================

* **Reward** ``r(t) = r~(x(t+1)) = 0.5 r_height + 0.02 r_speed`` (Sato et al. 2002), the
  sum of ``reward_height`` and ``reward_speed``.
* **Start state**: the spec's reference initial condition (section 5), plus optional
  Gaussian noise of ``init_noise`` rad on the four angles, drawn from the env's generator.
* **Episode end**: ``terminated`` when the hip falls below ``fall_height`` (a fall) or the
  state becomes non-finite or absurdly large (a blow-up: the last finite observation is
  returned, never a NaN); ``truncated`` at ``episode_s`` of simulated time.

Batching is native: ``batch_size=[N]`` holds N PyBullet clients in this process
(faster than ``ParallelEnv`` on few cores); partial resets through ``"_reset"``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from cpgrl.envs import rewards
from cpgrl.envs.biped_physics import (
    CONTACT,
    DQ,
    GRF,
    OBS_SIZE,
    REFERENCE_Q0,
    BipedPhysics,
    PhysicsConfig,
)

log = logging.getLogger(__name__)


@dataclass
class BipedEnvConfig:
    """Task settings of the biped env.

    Args:
        physics: the :class:`PhysicsConfig`.
        n_substeps: physics steps per RL step (the control interval is
            ``n_substeps * physics.dt``).
        episode_s: time limit of an episode (s); 5 s in the paper.
        fall_height: the hip below this height (m) is a fall.
        init_noise: standard deviation (rad) of Gaussian noise on the initial angles.
        height_weight, speed_weight: the reward's weights (0.5 and 0.02 in the paper).
        torque_limits: bound of each action entry (N m), Tr1..Tr6.
        blowup_velocity: a velocity (m/s or rad/s) beyond this magnitude, or a non-finite
            state, counts as a simulator blow-up (walking stays below about 20).
        blowup_height: the hip above this height (m) is a blow-up too (the body was
            thrown up by an unstable integration; it starts at 1.09 m).
        push_time_s, push_impulse_ns, push_duration_s: a horizontal push on the hip
            (N s, + forward) spread evenly over ``push_duration_s`` from ``push_time_s``
            (``None``: no push), for robustness tests.
    """

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    n_substeps: int = 5
    episode_s: float = 5.0
    fall_height: float = 0.7
    init_noise: float = 0.0
    height_weight: float = 0.5
    speed_weight: float = 0.02
    torque_limits: list[float] = field(
        default_factory=lambda: [400.0, 400.0, 150.0, 150.0, 600.0, 600.0]
    )
    blowup_velocity: float = 200.0
    blowup_height: float = 5.0
    push_time_s: float | None = None
    push_impulse_ns: float = 0.0
    push_duration_s: float = 0.1

    def __post_init__(self):
        if isinstance(self.physics, dict):
            self.physics = PhysicsConfig(**self.physics)
        if int(self.n_substeps) != self.n_substeps or self.n_substeps < 1:
            raise ValueError(f"n_substeps must be a positive integer, got {self.n_substeps!r}")
        if not self.episode_s > 0:
            raise ValueError(f"episode_s must be positive, got {self.episode_s!r}")
        if len(self.torque_limits) != 6:
            raise ValueError(f"torque_limits needs 6 entries, got {len(self.torque_limits)}")

    @property
    def control_dt(self) -> float:
        """Seconds per RL step."""
        return self.n_substeps * self.physics.dt

    @property
    def max_steps(self) -> int:
        """RL steps in a full episode."""
        return int(math.ceil(self.episode_s / self.control_dt - 1e-9))


def _bool_spec(shape):
    return Binary(n=1, shape=(*shape, 1), dtype=torch.bool)


class TagaBipedEnv(EnvBase):
    """The biped body as a TorchRL env; see the module docstring for the MDP.

    Args:
        config: :class:`BipedEnvConfig`.
        batch_size: ``()`` for one env or ``(N,)`` for N in-process PyBullet clients.
        seed: optional seed of the env's generator.
        device: torch device of the tensordicts (physics always runs on the CPU).
    """

    batch_locked = True

    def __init__(
        self, config: BipedEnvConfig | None = None, batch_size=(), seed=None, device="cpu"
    ):
        self.config = config or BipedEnvConfig()
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1:
            raise ValueError(f"batch_size must be () or (N,), got {tuple(batch_size)}")
        super().__init__(device=device, batch_size=batch_size)
        self.n_envs = int(np.prod(batch_size)) if len(batch_size) else 1
        self.physics = [BipedPhysics(self.config.physics) for _ in range(self.n_envs)]
        self._obs = np.zeros((self.n_envs, OBS_SIZE))
        self._steps = np.zeros(self.n_envs, dtype=np.int64)
        self._dead = np.zeros(self.n_envs, dtype=bool)  # blown up, waiting for a reset
        self._rng = np.random.default_rng(seed)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _body_specs(self) -> dict:
        bs = self.batch_size
        unb = {k: Unbounded(shape=(*bs, n)) for k, n in (
            ("hip_pos", 2), ("hip_vel", 2), ("theta", 4), ("dtheta", 4),
            ("foot_height", 2), ("grf", 4), ("time", 1),
            ("reward_height", 1), ("reward_speed", 1))}  # fmt: skip
        unb["contact"] = Bounded(0.0, 1.0, shape=(*bs, 2))
        unb["fall"] = _bool_spec(bs)
        unb["nonfinite"] = _bool_spec(bs)
        return unb

    def _extra_specs(self) -> dict:
        """Observation specs a subclass adds (the virtual system's CPG state)."""
        return {}

    def _make_action_spec(self):
        lim = torch.tensor(self.config.torque_limits, dtype=torch.float32)
        return Bounded(-lim.expand(*self.batch_size, 6), lim.expand(*self.batch_size, 6))

    def _make_specs(self) -> None:
        bs = self.batch_size
        self.observation_spec = Composite(**self._body_specs(), **self._extra_specs(), shape=bs)
        self.action_spec = self._make_action_spec()
        self.reward_spec = Unbounded(shape=(*bs, 1))
        self.done_spec = Composite(
            done=_bool_spec(bs), terminated=_bool_spec(bs), truncated=_bool_spec(bs), shape=bs
        )

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ hooks
    def _torques(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Model torques ``(n, 6)`` for one physics step (here: the action itself)."""
        return action

    def _advance(self, action: np.ndarray, obs: np.ndarray, alive: np.ndarray) -> None:
        """Integrate any internal state over one physics step (the virtual system's CPG)."""

    def _reset_internal(self, idx: np.ndarray) -> None:
        """Reset the internal state of envs ``idx`` (the virtual system's CPG)."""

    def _extra_obs(self) -> dict:
        """Arrays ``(n, ...)`` for the keys of :meth:`_extra_specs`."""
        return {}

    def _check_action(self, action: torch.Tensor, key: str = "action") -> np.ndarray:
        spec = self.action_spec
        if action is None:
            raise KeyError(f"the input tensordict has no {key!r} entry")
        if tuple(action.shape) != tuple(spec.shape):
            raise ValueError(
                f"{key!r} must have shape {tuple(spec.shape)}, got {tuple(action.shape)}"
            )
        a = action.detach().to("cpu", torch.float64).numpy().reshape(self.n_envs, -1)
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[:4].tolist()
            raise ValueError(f"{key!r} has non-finite entries at (env, index) {bad}")
        low = spec.space.low.detach().cpu().double().numpy().reshape(self.n_envs, -1)
        high = spec.space.high.detach().cpu().double().numpy().reshape(self.n_envs, -1)
        return np.clip(a, low, high)

    # ------------------------------------------------------------------ reset / step
    def _initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        q = np.array(REFERENCE_Q0)
        if self.config.init_noise > 0:
            q[2:] += self._rng.normal(0.0, self.config.init_noise, size=4)
        return q, np.zeros(6)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = np.ones(self.n_envs, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.n_envs, -1).any(-1).cpu().numpy()
        idx = np.flatnonzero(mask)
        for i in idx:
            q, dq = self._initial_state()
            self._obs[i] = self.physics[i].reset(q, dq)
        self._steps[idx] = 0
        self._dead[idx] = False
        self._reset_internal(idx)
        zeros = np.zeros(self.n_envs)
        fall = np.zeros(self.n_envs, dtype=bool)
        return self._pack(zeros, zeros, zeros, fall, fall, fall, reset_mask=mask)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action", None))
        alive = ~self._dead
        blown = np.zeros(self.n_envs, dtype=bool)
        live = [(i, self.physics[i]) for i in np.flatnonzero(alive)]
        c = self.config
        limit, top = c.blowup_velocity, c.blowup_height
        for _ in range(c.n_substeps):
            obs = self._obs
            tau = self._torques(action, obs)
            for i, phys in live:
                if (
                    c.push_time_s is not None
                    and 0.0 <= phys.time - c.push_time_s < c.push_duration_s - 1e-12
                ):
                    phys.step(tau[i], hip_force=c.push_impulse_ns / c.push_duration_s)
                else:
                    phys.step(tau[i])
            self._advance(action, obs, alive)
            lost = False
            for i, phys in live:
                o = phys.observe()
                if not (np.isfinite(o).all() and np.abs(o[DQ]).max() < limit and o[1] < top):
                    log.warning("env %d: simulator blow-up at t=%.4f s", i, phys.time)
                    blown[i], alive[i], self._dead[i] = True, False, True
                    lost = True
                else:
                    obs[i] = o
            if lost:
                live = [(i, p) for i, p in live if alive[i]]
        self._steps += 1
        obs = self._obs
        r_h = rewards.height_term(obs[:, 1], obs[:, 13], obs[:, 15], weight=c.height_weight)
        r_s = rewards.speed_term(obs[:, 6], weight=c.speed_weight)
        fall = (obs[:, 1] < c.fall_height) & ~blown
        terminated = fall | blown
        truncated = (self._steps >= c.max_steps) & ~terminated
        if blown.any():
            r_h = np.where(blown, 0.0, r_h)
            r_s = np.where(blown, 0.0, r_s)
        return self._pack(r_h, r_s, r_h + r_s, fall, blown, terminated, truncated)

    def _pack(self, r_h, r_s, reward, fall, blown, terminated, truncated=None, reset_mask=None):
        bs, n = self.batch_size, self.n_envs
        obs = self._obs

        def t(x, k):
            return torch.as_tensor(
                np.asarray(x, dtype=np.float32).reshape(*bs, k), device=self.device
            )

        def b(x):
            return torch.as_tensor(np.asarray(x, dtype=bool).reshape(*bs, 1), device=self.device)

        if truncated is None:
            truncated = np.zeros(n, dtype=bool)
        data = {
            "hip_pos": t(obs[:, 0:2], 2),
            "hip_vel": t(obs[:, DQ][:, 0:2], 2),
            "theta": t(obs[:, 2:6], 4),
            "dtheta": t(obs[:, 8:12], 4),
            "foot_height": t(obs[:, [13, 15]], 2),
            "contact": t(obs[:, CONTACT], 2),
            "grf": t(obs[:, GRF], 4),
            "time": t(self._steps * self.config.control_dt, 1),
            "reward_height": t(r_h, 1),
            "reward_speed": t(r_s, 1),
            "fall": b(fall),
            "nonfinite": b(blown),
            "terminated": b(terminated),
            "truncated": b(truncated),
            "done": b(np.asarray(terminated) | np.asarray(truncated)),
        }
        if reset_mask is None:
            data["reward"] = t(reward, 1)
        out = TensorDict(data, batch_size=bs, device=self.device)
        for k, v in self._extra_obs().items():
            out.set(k, t(v, v.shape[-1]))
        return out

    # ------------------------------------------------------------------ misc
    def render(self, index: int = 0, **kwargs) -> np.ndarray:
        """RGB frame (H, W, 3) of sub-env ``index`` (PyBullet's software renderer)."""
        return self.physics[index].render(**kwargs)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for p in getattr(self, "physics", []):
            p.close()
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
