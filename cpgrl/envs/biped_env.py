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
(faster than ``ParallelEnv`` on few cores, ``docs/speed.md``); partial resets through
``"_reset"``; partial steps through torchrl's ``"_step"`` mask (what
``rollout(break_when_all_done=True)`` passes): unmarked sub-envs are not simulated and
repeat their last observation and done flags with zero reward.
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

from cpgrl.envs import kernels, rewards
from cpgrl.envs.biped_physics import (
    OBS_SIZE,
    REFERENCE_Q0,
    BipedPhysics,
    PhysicsConfig,
)
from cpgrl.validation import check_float, check_int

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
        check_int("env.n_substeps", self.n_substeps, 1)
        check_float("env.episode_s", self.episode_s, 0.0, lo_open=True)
        start_z = REFERENCE_Q0[1]
        check_float("env.fall_height", self.fall_height, hi=start_z, hi_open=True)
        check_float("env.init_noise", self.init_noise, 0.0, 1.0)
        check_float("env.height_weight", self.height_weight)
        check_float("env.speed_weight", self.speed_weight)
        if len(self.torque_limits) != 6:
            raise ValueError(f"env.torque_limits needs 6 entries, got {len(self.torque_limits)}")
        for k, lim in enumerate(self.torque_limits):
            check_float(f"env.torque_limits[{k}]", lim, 0.0, lo_open=True)
        check_float("env.blowup_velocity", self.blowup_velocity, 0.0, lo_open=True, allow_inf=True)
        # the body starts with its hip at start_z: a lower limit would flag every reset
        check_float("env.blowup_height", self.blowup_height, start_z, lo_open=True, allow_inf=True)
        if self.push_time_s is not None:
            check_float("env.push_time_s", self.push_time_s, 0.0)
        check_float("env.push_impulse_ns", self.push_impulse_ns)
        check_float("env.push_duration_s", self.push_duration_s, 0.0, lo_open=True)

    @property
    def control_dt(self) -> float:
        """Seconds per RL step."""
        return self.n_substeps * self.physics.dt

    @property
    def max_steps(self) -> int:
        """RL steps in a full episode."""
        return int(math.ceil(self.episode_s / self.control_dt - 1e-9))


# Output layout: (key, size) of the float entries taken from the measurement vector, in
# buffer order, then time and the reward terms; the flags.
_BODY_FLOATS = (
    ("hip_pos", 2), ("hip_vel", 2), ("theta", 4), ("dtheta", 4), ("foot_height", 2),
    ("contact", 2), ("grf", 4), ("time", 1), ("reward_height", 1), ("reward_speed", 1),
    ("reward", 1),
)  # fmt: skip
_OBS_COLS = np.array([0, 1, 6, 7, 2, 3, 4, 5, 8, 9, 10, 11, 13, 15, 20, 21, 16, 17, 18, 19])
_N_OBS_COLS = len(_OBS_COLS)
_FLAG_KEYS = ("fall", "nonfinite", "terminated", "truncated", "done")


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
        self._obs = np.zeros((self.n_envs, OBS_SIZE))
        # each client writes its measurements straight into its row of self._obs
        self.physics = [BipedPhysics(self.config.physics, out=row) for row in self._obs]
        for phys in self.physics:
            phys.set_blowup_limits(self.config.blowup_velocity, self.config.blowup_height)
        self._steps = np.zeros(self.n_envs, dtype=np.int64)
        self._dead = np.zeros(self.n_envs, dtype=bool)  # blown up, waiting for a reset
        self._rng = np.random.default_rng(seed)
        # done flags (fall, terminated, truncated, nonfinite) of the last step
        self._last_done = tuple(np.zeros(self.n_envs, dtype=bool) for _ in range(4))
        self._layout = None  # keys, sizes, width of the float outputs (at the first _pack)
        self._last_buf = None  # the float outputs of the last step (all finite)
        self._bounds = None  # (action spec, low, high) as arrays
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
    def _begin_interval(self, action: np.ndarray, alive: np.ndarray) -> np.ndarray | None:
        """Prepare a control interval (the virtual system integrates its CPG here).
        Returns the envs whose internal state became non-finite (a blow-up), or None."""
        return None

    def _torques(self, action: np.ndarray, k: int) -> np.ndarray:
        """Model torques ``(n, 6)`` for physics step ``k`` of the interval (here: the
        action itself)."""
        return action

    def _reset_internal(self, idx: np.ndarray) -> None:
        """Reset the internal state of envs ``idx`` (the virtual system's CPG)."""

    def _extra_layout(self) -> list:
        """``(key, size)`` of the float outputs a subclass adds (in :meth:`_extra_specs`)."""
        return []

    def _fill_extra(self, buf: np.ndarray, col: int) -> None:
        """Write the :meth:`_extra_layout` outputs into ``buf[:, col:]`` (float32)."""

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
        if self._bounds is None or self._bounds[0] is not spec:
            low = spec.space.low.detach().cpu().double().numpy().reshape(self.n_envs, -1)
            high = spec.space.high.detach().cpu().double().numpy().reshape(self.n_envs, -1)
            self._bounds = (spec, low, high)
        return np.clip(a, self._bounds[1], self._bounds[2])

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
            if not np.isfinite(self.physics[i].reset(q, dq)).all():
                raise RuntimeError(
                    f"env {i}: the start state is invalid (q = {np.round(q, 4).tolist()}, "
                    f"dq = {np.round(dq, 4).tolist()}): non-finite, or beyond "
                    "env.blowup_velocity / env.blowup_height"
                )
        self._steps[idx] = 0
        self._dead[idx] = False
        for flags in self._last_done:
            flags[idx] = False
        self._reset_internal(idx)
        zeros = np.zeros(self.n_envs)
        fall = np.zeros(self.n_envs, dtype=bool)
        return self._pack(zeros, zeros, zeros, fall, fall, fall, reset_mask=mask)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action", None))
        stepping = ~self._dead
        partial = tensordict.get("_step", None)  # torchrl's partial steps
        if partial is not None:
            stepping &= partial.reshape(self.n_envs).cpu().numpy()
        alive = stepping.copy()
        blown = np.zeros(self.n_envs, dtype=bool)
        live = [(i, self.physics[i]) for i in np.flatnonzero(alive)]
        c = self.config
        push_t, push_f = c.push_time_s, c.push_impulse_ns / c.push_duration_s
        # a push window overlapping this interval: test it per physics step, else not
        pushing = push_t is not None and any(
            p.time < push_t + c.push_duration_s and p.time + c.control_dt > push_t for _, p in live
        )
        lost_inside = self._begin_interval(action, alive)
        if lost_inside is not None and lost_inside.any():
            for i in np.flatnonzero(lost_inside & alive):
                self._blow_up(i, blown, alive)
            live = [(i, p) for i, p in live if alive[i]]
        for k in range(c.n_substeps):
            tau = self._torques(action, k)
            lost = False
            for i, phys in live:
                hf = 0.0
                if pushing and 0.0 <= phys.time - push_t < c.push_duration_s - 1e-12:
                    hf = push_f
                if not phys.step(tau[i], True, hf):
                    lost = self._blow_up(i, blown, alive)
            if lost:
                live = [(i, p) for i, p in live if alive[i]]
        for i, phys in live:
            if not phys.refresh():
                self._blow_up(i, blown, alive)
        self._steps[stepping] += 1
        obs = self._obs
        r_h = rewards.height_term(obs[:, 1], obs[:, 13], obs[:, 15], weight=c.height_weight)
        r_s = rewards.speed_term(obs[:, 6], weight=c.speed_weight)
        fall = (obs[:, 1] < c.fall_height) & ~blown
        terminated = fall | blown
        truncated = (self._steps >= c.max_steps) & ~terminated
        if not stepping.all():
            # a sub-env that was not stepped repeats its last output with no reward
            r_h = np.where(stepping, r_h, 0.0)
            r_s = np.where(stepping, r_s, 0.0)
            fall = np.where(stepping, fall, self._last_done[0])
            terminated = np.where(stepping, terminated, self._last_done[1])
            truncated = np.where(stepping, truncated, self._last_done[2])
            blown = np.where(stepping, blown, self._last_done[3])
        if blown.any():
            r_h = np.where(blown, 0.0, r_h)
            r_s = np.where(blown, 0.0, r_s)
        self._last_done = (fall, terminated, truncated, blown)
        return self._pack(r_h, r_s, r_h + r_s, fall, blown, terminated, truncated)

    def _flag_nonfinite(self, buf: np.ndarray, flags: np.ndarray, reset: bool) -> None:
        """The last line of defence: a row of the outputs with a non-finite value (which
        the checks upstream should have caught) ends that env's episode as a blow-up and
        repeats its previous, finite outputs; after a reset it is an error."""
        bad = ~np.isfinite(buf).all(axis=1)
        if not bad.any():
            return
        rows = np.flatnonzero(bad).tolist()
        if reset or self._last_buf is None:
            raise RuntimeError(f"reset produced non-finite outputs in envs {rows}: the start "
                               "state is invalid (check env.init_noise and the physics)")  # fmt: skip
        log.warning("envs %s: non-finite outputs, ended as a blow-up", rows)
        buf[bad] = self._last_buf[bad]
        flags[bad, 1:3] = True  # nonfinite, terminated
        flags[bad, 0] = flags[bad, 3] = False  # not a fall, not truncated
        self._dead[bad] = True
        fall, terminated, truncated, blown = self._last_done
        fall[bad], terminated[bad], truncated[bad], blown[bad] = False, True, False, True

    def _blow_up(self, i: int, blown: np.ndarray, alive: np.ndarray) -> bool:
        log.warning("env %d: simulator blow-up at t=%.4f s", i, self.physics[i].time)
        blown[i], alive[i], self._dead[i] = True, False, True
        return True

    def _pack(self, r_h, r_s, reward, fall, blown, terminated, truncated=None, reset_mask=None):
        """The output tensordict: every float entry a view of one fresh float32 buffer,
        every flag a view of one bool buffer (one conversion each, not one per key)."""
        bs, n = self.batch_size, self.n_envs
        if self._layout is None:
            layout = [*_BODY_FLOATS, *self._extra_layout()]
            self._layout = (
                [k for k, _ in layout],
                [m for _, m in layout],
                sum(m for _, m in layout),
            )
        keys, sizes, width = self._layout
        buf = np.empty((n, width), dtype=np.float32)
        t = self._steps * self.config.control_dt
        kernels.pack_body(self._obs, _OBS_COLS, t, r_h, r_s, reward, buf)
        self._fill_extra(buf, _N_OBS_COLS + 4)
        flags = np.empty((n, 5), dtype=bool)
        flags[:, 0], flags[:, 1], flags[:, 2] = fall, blown, terminated
        flags[:, 3] = False if truncated is None else truncated
        self._flag_nonfinite(buf, flags, reset_mask is not None)
        np.logical_or(flags[:, 2], flags[:, 3], out=flags[:, 4])
        self._last_buf = buf
        floats = torch.from_numpy(buf).view(*bs, width)
        bools = torch.from_numpy(flags).view(*bs, 5)
        if self.device != floats.device:
            floats, bools = floats.to(self.device), bools.to(self.device)
        data, nested = {}, {}
        for k, v in zip(keys, floats.split(sizes, -1)):
            if type(k) is tuple:
                nested.setdefault(k[0], {})[k[1]] = v
            else:
                data[k] = v
        data.update(zip(_FLAG_KEYS, bools.split(1, -1)))
        if reset_mask is not None:
            del data["reward"]
        for k, sub in nested.items():
            data[k] = TensorDict(sub, batch_size=bs, device=self.device)
        return TensorDict(data, batch_size=bs, device=self.device)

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
