"""Taga's biped as a TorchRL environment (body only: the action is the six joint torques).

The env is the MDP only: the body is simulated behind the batched physics seam
(:mod:`cpgrl.envs.physics`, ``env.backend``), its layout is the table of
:mod:`cpgrl.envs.body`, the reward terms are :mod:`cpgrl.envs.rewards`, the ground is
:mod:`cpgrl.envs.terrain` and the perturbations :mod:`cpgrl.envs.perturbations`.

MDP (one RL step = ``n_substeps`` physics steps of ``physics.dt``, the action held):

* **Action** ``"action"``, shape ``(*batch, 6)``: model torques ``(Tr1 .. Tr6)`` in N m,
  right hip, left hip, right knee, left knee, right ankle, left ankle (spec
  ``docs/spec/taga_biped.md`` section 2; positive increases the angle it acts on). The ankle
  torques act only on a stance shank. Values are clamped to ``torque_limits``; a wrong
  shape or a non-finite value raises ``ValueError``.
* **Observation** (each its own key; angles from vertical, positive = distal end behind):

  ===================  =====  ==================================================
  key                  size   content
  ===================  =====  ==================================================
  ``hip_pos``          2      hip (x, z), m, world frame
  ``hip_vel``          2      hip (dx, dz), m/s
  ``hip_height``       1      hip above the ground under it, m
  ``theta``            4      thigh_r, thigh_l, shank_r, shank_l, rad
  ``dtheta``           4      their rates, rad/s
  ``foot_height``      2      right and left foot above the ground under it, m
  ``contact``          2      contact flags (c_r, c_l), 0 or 1
  ``grf``              4      ground forces (Fx_r, Fz_r, Fx_l, Fz_l), N
  ``time``             1      simulated time since reset, s
  ``reward_<term>``    1      each weighted term of the reward (``env.reward``)
  ``fall``             1      True when the episode ended by a fall
  ``nonfinite``        1      True when it ended by a simulator blow-up
  ===================  =====  ==================================================

* **Reward**: the sum of its terms. ``env.reward.preset="paper"`` (the default):
  ``r(t) = r~(x(t+1)) = 0.5 r_height + 0.02 r_speed`` (Sato et al. 2002);
  ``"locomotion"``: forward speed + alive bonus - control cost (gymnasium's walkers).
* **Start state**: the spec's reference initial condition (section 5), plus optional
  Gaussian noise of ``init_noise`` rad on the four angles, drawn from the env's generator.
* **Episode end**: ``terminated`` when the hip falls below ``fall_height`` above the
  ground or a thigh passes ``thigh_limit`` from vertical (a fall) or the state becomes non-finite or absurdly large (a blow-up: the last
  finite observation is returned, never a NaN); ``truncated`` at ``episode_s`` of
  simulated time.
* **World**: ``env.terrain`` (flat, a slope, steps, uneven ground) and
  ``env.perturbations`` (hip pushes, a load on the hip, a change of u0).

Batching is native: ``batch_size=[N]`` holds N sub-envs in this process (N PyBullet
clients with the default backend, faster than ``ParallelEnv`` on few cores,
``docs/speed.md``); partial resets through ``"_reset"``; partial steps through torchrl's
``"_step"`` mask (what ``rollout(break_when_all_done=True)`` passes): unmarked sub-envs
are not simulated and repeat their last observation and done flags with zero reward.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from cpgrl.envs import body, kernels, perturbations, rewards
from cpgrl.envs.perturbations import Perturbation
from cpgrl.envs.physics import BACKENDS, PhysicsConfig, make_physics
from cpgrl.envs.terrain import Terrain, TerrainConfig
from cpgrl.validation import check_choice, check_float, check_int, choice_enum

log = logging.getLogger(__name__)


Backend = choice_enum("Backend", BACKENDS)


@dataclass
class BipedEnvConfig:
    """Task settings of the biped env.

    Args:
        physics: the :class:`PhysicsConfig`; backend: the physics seam's backend.
        terrain: the ground (:class:`TerrainConfig`); perturbations: what the env applies
            during an episode (a list of :class:`Perturbation`).
        reward: the reward (:class:`~cpgrl.envs.rewards.RewardConfig`).
        n_substeps: physics steps per RL step (the control interval is
            ``n_substeps * physics.dt``).
        episode_s: time limit of an episode (s); 5 s in the paper.
        fall_height: the hip below this height above the ground (m) is a fall.
        thigh_limit: a thigh beyond this angle from vertical (rad) is a fall too, as
            gymnasium's Walker2d bounds its torso angle (``inf``: off, the paper's rule;
            the walk test's own thigh bound is pi/2).
        init_noise: standard deviation (rad) of Gaussian noise on the initial angles.
        init_noise_rate: standard deviation (rad/s) of Gaussian noise on the initial
            angular velocities (drawn after the angles'; 0: none, no draw).
        torque_limits: bound of each action entry (N m), Tr1..Tr6.
        blowup_velocity: a velocity (m/s or rad/s) beyond this magnitude, or a non-finite
            state, counts as a simulator blow-up (walking stays below about 20).
        blowup_height: the hip above this height (m) is a blow-up too (the body was
            thrown up by an unstable integration; it starts at 1.09 m).
    """

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    backend: Backend = Backend.bullet
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    perturbations: list[Perturbation] = field(default_factory=list)
    reward: rewards.RewardConfig = field(default_factory=rewards.RewardConfig)
    n_substeps: int = 5
    episode_s: float = 5.0
    fall_height: float = 0.7
    thigh_limit: float = math.inf
    init_noise: float = 0.0
    init_noise_rate: float = 0.0
    torque_limits: list[float] = field(
        default_factory=lambda: [400.0, 400.0, 150.0, 150.0, 600.0, 600.0]
    )
    blowup_velocity: float = 200.0
    blowup_height: float = 5.0

    def __post_init__(self):
        for name, cls in (("physics", PhysicsConfig), ("terrain", TerrainConfig),
                          ("reward", rewards.RewardConfig)):  # fmt: skip
            if isinstance(getattr(self, name), dict):
                setattr(self, name, cls(**getattr(self, name)))
        self.perturbations = [Perturbation(**p) if isinstance(p, dict) else p
                              for p in self.perturbations]  # fmt: skip
        check_choice("env.backend", self.backend, BACKENDS)
        check_int("env.n_substeps", self.n_substeps, 1)
        check_float("env.episode_s", self.episode_s, 0.0, lo_open=True)
        start_z = body.START_HIP_HEIGHT
        check_float("env.fall_height", self.fall_height, hi=start_z, hi_open=True)
        # below the start's own thigh angle every episode would end at its first step
        start_thigh = max(abs(a) for a in body.REFERENCE_Q0[2:4])
        check_float("env.thigh_limit", self.thigh_limit, start_thigh, lo_open=True, allow_inf=True)
        check_float("env.init_noise", self.init_noise, 0.0, 1.0)
        check_float("env.init_noise_rate", self.init_noise_rate, 0.0, 10.0)
        if len(self.torque_limits) != 6:
            raise ValueError(f"env.torque_limits needs 6 entries, got {len(self.torque_limits)}")
        for k, lim in enumerate(self.torque_limits):
            check_float(f"env.torque_limits[{k}]", lim, 0.0, lo_open=True)
        check_float("env.blowup_velocity", self.blowup_velocity, 0.0, lo_open=True, allow_inf=True)
        # the body starts with its hip at start_z: a lower limit would flag every reset
        check_float("env.blowup_height", self.blowup_height, start_z, lo_open=True, allow_inf=True)

    @property
    def control_dt(self) -> float:
        """Seconds per RL step."""
        return self.n_substeps * self.physics.dt

    @property
    def max_steps(self) -> int:
        """RL steps in a full episode."""
        return int(math.ceil(self.episode_s / self.control_dt - 1e-9))


def body_fields(config) -> dict:
    """The :class:`BipedEnvConfig` fields of ``config`` (a virtual env's config too): the
    body env's settings of a run."""
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(BipedEnvConfig)}


def noise_free(config, **changes):
    """``config`` (a :class:`BipedEnvConfig` or a subclass) without reset noise, with
    ``changes`` (a search's candidate episodes: the training MDP, noise-free)."""
    return dataclasses.replace(config, init_noise=0.0, init_noise_rate=0.0, **changes)


def protocol_env(config, **changes):
    """``config`` as the walk test and the protocol's trials run it: no reset noise and
    the protocol's own fall rule (``fall_height`` at its default, no thigh limit), so a
    method trained under a stricter fall rule (PPO's posture rule) is judged as every
    other; ``changes`` on top."""
    return noise_free(config, fall_height=BipedEnvConfig.fall_height,
                      thigh_limit=BipedEnvConfig.thigh_limit, **changes)  # fmt: skip


def fallen(hip_height, theta, fall_height: float, thigh_limit: float = math.inf):
    """The env's fall rule on arrays (batched over leading dimensions): the hip below
    ``fall_height`` above the ground, or a thigh (``theta[..., :2]``, from vertical)
    beyond ``thigh_limit``."""
    fall = hip_height < fall_height
    if math.isfinite(thigh_limit):
        fall = fall | (np.abs(theta[..., :2]) > thigh_limit).any(-1)
    return fall


_FLAG_KEYS = ("fall", "nonfinite", "terminated", "truncated", "done")


def _bool_spec(shape):
    return Binary(n=1, shape=(*shape, 1), dtype=torch.bool)


def check_batch_size(batch_size) -> torch.Size:
    """``batch_size`` as a ``torch.Size``: ``()`` or ``(N,)`` with N >= 1.

    Raises:
        ValueError: any other shape, or N below 1 (0 or -1 would fail deep in torchrl or
            numpy).
    """
    try:
        size = torch.Size(batch_size)
    except TypeError:
        raise ValueError(f"batch_size must be () or (N,), got {batch_size!r}") from None
    if len(size) > 1 or (len(size) == 1 and size[0] < 1):
        raise ValueError(f"batch_size must be () or (N,) with N >= 1 sub-envs, got {tuple(size)}")
    return size


class TagaBipedEnv(EnvBase):
    """The biped body as a TorchRL env; see the module docstring for the MDP.

    Args:
        config: :class:`BipedEnvConfig`.
        batch_size: ``()`` for one env or ``(N,)`` for N sub-envs in this process.
        seed: optional seed of the env's generator.
        device: torch device of the tensordicts (physics always runs on the CPU).
        physics: a backend object implementing the physics seam for ``N`` sub-envs, in
            place of the one ``config.backend`` names (for a custom simulator).
    """

    batch_locked = True

    def __init__(self, config: BipedEnvConfig | None = None, batch_size=(), seed=None,
                 device="cpu", physics=None):  # fmt: skip
        self.config = config or BipedEnvConfig()
        batch_size = check_batch_size(batch_size)
        super().__init__(device=device, batch_size=batch_size)
        self.n_envs = int(np.prod(batch_size)) if len(batch_size) else 1
        c = self.config
        self.terrain = Terrain(c.terrain) if physics is None else physics.terrain
        self.physics = physics or make_physics(c.backend, self.n_envs, c.physics, self.terrain)
        if self.physics.n != self.n_envs:
            raise ValueError(f"the physics has {self.physics.n} sub-envs, the batch {self.n_envs}")
        self.physics.set_blowup_limits(c.blowup_velocity, c.blowup_height)
        self.set_perturbations([list(c.perturbations)] * self.n_envs)
        self._steps = np.zeros(self.n_envs, dtype=np.int64)
        self._dead = np.zeros(self.n_envs, dtype=bool)  # blown up, waiting for a reset
        self._rng = np.random.default_rng(seed)
        self._starts = None  # per sub-env (q, dq) in place of the reference start
        # done flags (fall, terminated, truncated, nonfinite) of the last step
        self._last_done = tuple(np.zeros(self.n_envs, dtype=bool) for _ in range(4))
        self._last_buf = None  # the float outputs of the last step (all finite)
        self._bounds = None  # (action spec, low, high) as arrays
        self._make_layout()
        self._make_specs()

    # ------------------------------------------------------------------ layout and specs
    def _make_layout(self) -> None:
        """One table (``body.BODY_OUTPUTS``, the reward's terms, a subclass's extras) gives
        the float buffer's columns: first those copied from the measurement matrix, then
        those the env computes; the extras after them."""
        sources = dict(body.BODY_SOURCES)
        if self.terrain.flat:
            sources.update(body.FLAT_SOURCES)
        rows = [(k, n, sources[k]) for k, n, _ in body.BODY_OUTPUTS]
        rows += [(term, 1, None) for term in self.config.reward.terms] + [("reward", 1, None)]
        copied = [r for r in rows if r[2] is not None]
        computed = [r for r in rows if r[2] is None]
        self._cols = np.array([c for r in copied for c in r[2]], dtype=np.int64)
        self._computed = [k for k, _, _ in computed]
        self._own = [(k, n) for k, n, _ in copied + computed]  # the body's and the reward's
        self._layout = self._own + self._extra_layout()
        self._keys = [k for k, _ in self._layout]
        self._sizes = [n for _, n in self._layout]
        self._width = sum(self._sizes)
        self._extra_col = len(self._cols) + sum(n for _, n, _ in computed)

    def _make_specs(self) -> None:
        bs = self.batch_size
        obs = {k: Unbounded(shape=(*bs, n)) for k, n in self._own if k != "reward"}
        obs["contact"] = Bounded(0.0, 1.0, shape=(*bs, 2))
        for flag in body.FLAGS:
            obs[flag] = _bool_spec(bs)
        self.observation_spec = Composite(**obs, **self._extra_specs(), shape=bs)
        self.action_spec = self._make_action_spec()
        self.reward_spec = Unbounded(shape=(*bs, 1))
        self.done_spec = Composite(
            done=_bool_spec(bs), terminated=_bool_spec(bs), truncated=_bool_spec(bs), shape=bs
        )

    def _make_action_spec(self):
        lim = torch.tensor(self.config.torque_limits, dtype=torch.float32)
        return Bounded(-lim.expand(*self.batch_size, 6), lim.expand(*self.batch_size, 6))

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ hooks
    def _interval_torques(self, action: np.ndarray, alive: np.ndarray):
        """The model torques of each physics step of the interval, ``(n_substeps, n, 6)``,
        and the sub-envs whose internal state blew up (None: none can). Here: the action,
        held (the virtual system integrates its CPG)."""
        return np.broadcast_to(action, (self.config.n_substeps, *action.shape)), None

    def set_perturbations(self, per_env: list[list[Perturbation]]) -> None:
        """Give each sub-env its own perturbations (in place of ``config.perturbations``,
        which every sub-env gets otherwise): one batched rollout can then try several
        pushes at once. Loads and drive changes act from the next interval due."""
        if len(per_env) != self.n_envs:
            raise ValueError(f"set_perturbations needs {self.n_envs} lists, got {len(per_env)}")
        self._perturbations = [list(ps) for ps in per_env]
        self._push = perturbations.push_schedule(self._perturbations)
        self._loads = perturbations.schedule(self._perturbations, "load")

    def set_start_states(self, per_env: list[tuple] | None) -> None:
        """Give each sub-env its own start state ``(q, dq)`` (six numbers each; e.g.
        :func:`cpgrl.envs.body.perturbed_start`) in place of the reference initial
        condition, from the next reset on (``env.init_noise`` still adds to it);
        None: the reference again."""
        if per_env is None:
            self._starts = None
            return
        if len(per_env) != self.n_envs:
            raise ValueError(f"set_start_states needs {self.n_envs} (q, dq) pairs, got {len(per_env)}")
        starts = np.asarray([[*q, *dq] for q, dq in per_env], dtype=np.float64)
        if starts.shape != (self.n_envs, 12) or not np.isfinite(starts).all():
            raise ValueError("each start state must be six finite q and six finite dq; got "
                             f"an array of shape {starts.shape}")  # fmt: skip
        self._starts = starts

    def _begin_interval_due(self, t0: np.ndarray, stepping: np.ndarray) -> None:
        """Perturbations that act from this interval on (a subclass adds its own)."""
        if self._loads is not None:
            times, values = self._loads
            hit = perturbations.due(times, t0, self.config.control_dt) & stepping[:, None]
            for i, j in zip(*np.nonzero(hit)):
                self.physics.set_hip_mass([i], body.HIP_MASS + values[i, j])

    def _reset_internal(self, idx: np.ndarray) -> None:
        """Reset the internal state of envs ``idx`` (the virtual system's CPG)."""

    def _extra_specs(self) -> dict:
        """Observation specs a subclass adds (the virtual system's CPG state)."""
        return {}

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
        return np.clip(a, *self._action_bounds())

    def _action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The action spec's bounds ``(low, high)``, float64 ``(n, A)`` (cached per spec)."""
        spec = self.action_spec
        if self._bounds is None or self._bounds[0] is not spec:
            low = spec.space.low.detach().cpu().double().numpy().reshape(self.n_envs, -1)
            high = spec.space.high.detach().cpu().double().numpy().reshape(self.n_envs, -1)
            self._bounds = (spec, low, high)
        return self._bounds[1], self._bounds[2]

    # ------------------------------------------------------------------ reset / step
    def _initial_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if self._starts is None:
            q, dq = np.array(body.REFERENCE_Q0), np.zeros(6)
        else:
            q, dq = self._starts[i, :6].copy(), self._starts[i, 6:].copy()
        if self.config.init_noise > 0:
            q[2:] += self._rng.normal(0.0, self.config.init_noise, size=4)
        if self.config.init_noise_rate > 0:
            dq[2:] += self._rng.normal(0.0, self.config.init_noise_rate, size=4)
        return q, dq

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = np.ones(self.n_envs, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.n_envs, -1).any(-1).cpu().numpy()
        idx = np.flatnonzero(mask)
        starts = [self._initial_state(int(i)) for i in idx]
        q = np.array([s[0] for s in starts]).reshape(len(idx), 6)
        dq = np.array([s[1] for s in starts]).reshape(len(idx), 6)
        if self._loads is not None:
            self.physics.set_hip_mass(idx, body.HIP_MASS)
        valid = self.physics.reset(idx, q, dq)
        if not valid.all():
            j = int(np.flatnonzero(~valid)[0])
            raise RuntimeError(
                f"env {int(idx[j])}: the start state is invalid (q = {np.round(q[j], 4).tolist()}, "
                f"dq = {np.round(dq[j], 4).tolist()}): non-finite, or beyond "
                "env.blowup_velocity / env.blowup_height"
            )
        self._steps[idx] = 0
        self._dead[idx] = False
        for flags in self._last_done:
            flags[idx] = False
        self._reset_internal(idx)
        zeros = np.zeros(self.n_envs)
        no = np.zeros(self.n_envs, dtype=bool)
        terms = {t: zeros for t in self.config.reward.terms}
        return self._as_tensordict(*self._pack_arrays(terms, zeros, no, no, no, reset=True),
                                   reset=True)  # fmt: skip

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_action(tensordict.get("action", None))
        stepping = ~self._dead
        partial = tensordict.get("_step", None)  # torchrl's partial steps
        if partial is not None:
            stepping &= partial.reshape(self.n_envs).cpu().numpy()
        return self._as_tensordict(*self._step_arrays(action, stepping))

    def _step_arrays(self, action: np.ndarray, stepping: np.ndarray, out=None):
        """One RL step of the sub-envs in ``stepping`` with the checked ``action``; returns
        the float and flag buffers of the outputs (``out``: where to write them)."""
        c = self.config
        self._begin_interval_due(self._steps * c.control_dt, stepping)
        torques, lost_inside = self._interval_torques(action, stepping)
        alive = stepping if lost_inside is None else stepping & ~lost_inside
        valid = self.physics.advance(torques, alive, self._push)
        blown = stepping & ~(alive & valid)
        for i in np.flatnonzero(blown):
            log.warning("env %d: simulator blow-up at t=%.4f s", i, self.physics.time[i])
        self._dead |= blown
        self._steps[stepping] += 1
        # --- the MDP, from the seam's named accessors
        ph = self.physics
        hip_height = ph.hip_height
        fall = fallen(hip_height, ph.theta, c.fall_height, c.thigh_limit) & ~blown
        lim = self._bounds[2][0]
        terms = rewards.terms(c.reward, hip_height, ph.foot_height, ph.hip_vel[:, 0], action,
                              lim, ~fall)  # fmt: skip
        terminated = fall | blown
        truncated = (self._steps >= c.max_steps) & ~terminated
        if not stepping.all():
            # a sub-env that was not stepped repeats its last output with no reward
            terms = {k: np.where(stepping, v, 0.0) for k, v in terms.items()}
            fall = np.where(stepping, fall, self._last_done[0])
            terminated = np.where(stepping, terminated, self._last_done[1])
            truncated = np.where(stepping, truncated, self._last_done[2])
            blown = np.where(stepping, blown, self._last_done[3])
        if blown.any():
            terms = {k: np.where(blown, 0.0, v) for k, v in terms.items()}
        self._last_done = (fall, terminated, truncated, blown)
        values = list(terms.values())
        reward = values[0]
        for v in values[1:]:
            reward = reward + v
        return self._pack_arrays(terms, reward, fall, blown, terminated, truncated, out=out)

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

    def _computed_columns(self, terms: dict, reward) -> np.ndarray:
        """``(n, e)`` float64: the outputs the env computes, in layout order."""
        values = {"time": self._steps * self.config.control_dt, "reward": reward, **terms}
        if not self.terrain.flat:
            values["hip_height"] = self.physics.hip_height
            fh = self.physics.foot_height
            values["foot_height"] = fh
        cols = [np.asarray(values[k], dtype=np.float64).reshape(self.n_envs, -1)
                for k in self._computed]  # fmt: skip
        return np.concatenate(cols, axis=1)

    def _pack_arrays(self, terms, reward, fall, blown, terminated, truncated=None, reset=False,
                     out=None):  # fmt: skip
        """The outputs as two buffers: every float entry in one float32 buffer ``(n,
        width)``, every flag in one bool buffer ``(n, 5)`` (``out``: a pair to fill)."""
        n = self.n_envs
        buf, flags = out if out is not None else (np.empty((n, self._width), dtype=np.float32),
                                                  np.empty((n, 5), dtype=bool))  # fmt: skip
        kernels.pack_outputs(self.physics.measurements, self._cols,
                             self._computed_columns(terms, reward), buf)  # fmt: skip
        self._fill_extra(buf, self._extra_col)
        flags[:, 0], flags[:, 1], flags[:, 2] = fall, blown, terminated
        flags[:, 3] = False if truncated is None else truncated
        self._flag_nonfinite(buf, flags, reset)
        np.logical_or(flags[:, 2], flags[:, 3], out=flags[:, 4])
        self._last_buf = buf
        return buf, flags

    def _as_tensordict(self, buf, flags, reset: bool = False, batch=None) -> TensorDict:
        """The output tensordict on the buffers: every entry a view (one conversion each,
        not one per key). ``batch``: the batch shape of ``buf`` without its last axis."""
        bs = self.batch_size if batch is None else torch.Size(batch)
        floats = torch.from_numpy(buf).view(*bs, self._width)
        bools = torch.from_numpy(flags).view(*bs, 5)
        if self.device != floats.device:
            floats, bools = floats.to(self.device), bools.to(self.device)
        data, nested = {}, {}
        for k, v in zip(self._keys, floats.split(self._sizes, -1)):
            if type(k) is tuple:
                nested.setdefault(k[0], {})[k[1]] = v
            else:
                data[k] = v
        data.update(zip(_FLAG_KEYS, bools.split(1, -1)))
        if reset:
            del data["reward"]
        for k, sub in nested.items():
            data[k] = TensorDict(sub, batch_size=bs, device=self.device)
        return TensorDict(data, batch_size=bs, device=self.device)

    # ------------------------------------------------------------------ fast rollout
    def fast_rollout(self, policy, max_steps: int, until: str = "any") -> TensorDict:
        """What ``self.rollout(max_steps, policy)`` returns (``until="any"``: stop at the
        first done; ``"all"``: ``break_when_any_done=False, break_when_all_done=True``,
        finished sub-envs frozen by partial steps), to the bit, for a
        ``TensorDictModule`` policy that reads float outputs of the env and writes
        ``"action"`` (the CPG actors): the per-step work is the env's own, but without a
        tensordict per step (torchrl's step machinery costs more than the native
        physics; ``docs/speed.md``). The output is built once from preallocated buffers.
        """
        from tensordict.nn import TensorDictModule

        if not isinstance(policy, TensorDictModule):
            raise TypeError("fast_rollout takes a TensorDictModule policy")
        col = dict(zip(self._keys, np.cumsum([0, *self._sizes[:-1]])))
        size = dict(zip(self._keys, self._sizes))
        missing = [k for k in policy.in_keys if k not in col]
        if missing:
            raise KeyError(
                f"fast_rollout: the policy reads {missing}, not float outputs of the env"
            )
        n, bs = self.n_envs, self.batch_size
        roots = np.empty((max_steps + 1, n, self._width), dtype=np.float32)
        root_flags = np.empty((max_steps + 1, n, 5), dtype=bool)
        nexts = np.empty((max_steps, n, self._width), dtype=np.float32)
        next_flags = np.empty((max_steps, n, 5), dtype=bool)
        first = self.reset()  # (the env's own reset: seeds, spec checks)
        roots[0] = self._last_buf
        root_flags[0] = np.concatenate([first[k].reshape(n, 1).numpy() for k in _FLAG_KEYS], 1)
        r_t, outs = torch.from_numpy(roots), {k: [] for k in policy.out_keys}
        done = np.zeros(n, dtype=bool)
        done_t = torch.zeros(n, dtype=torch.bool)
        steps = 0
        for t in range(max_steps):
            args = [
                r_t[t, :, col[k] : col[k] + size[k]].reshape(*bs, size[k]) for k in policy.in_keys
            ]
            res = policy.module(*args)
            res = res if isinstance(res, tuple) else (res,)
            for k, v in zip(policy.out_keys, res):
                if t and done.any():  # torchrl keeps a finished sub-env's last outputs
                    v = torch.where(
                        done_t.reshape(-1, *[1] * (v.dim() - 1)), outs[k][-1].reshape(v.shape), v
                    )
                outs[k].append(v)
            action = self._check_action(outs["action"][-1])
            self._step_arrays(action, ~self._dead & ~done, out=(nexts[t], next_flags[t]))
            if t and done.any():  # and repeats its last transition (torchrl's partial steps)
                nexts[t][done] = nexts[t - 1][done]
                next_flags[t][done] = next_flags[t - 1][done]
            steps = t + 1
            done |= next_flags[t, :, 4]
            done_t = torch.from_numpy(done.copy())
            # the next root: the step's outputs, but a finished sub-env's root stays put
            roots[t + 1] = np.where(done[:, None], roots[t], nexts[t])
            root_flags[t + 1] = np.where(done[:, None], root_flags[t], next_flags[t])
            if done.any() if until == "any" else done.all():
                break
        outs = {k: torch.stack(vals) for k, vals in outs.items()}
        return self._stack_rollout(roots[:steps], root_flags[:steps], nexts[:steps],
                                   next_flags[:steps], outs, steps)  # fmt: skip

    def _stack_rollout(self, roots, root_flags, nexts, next_flags, outs, steps) -> TensorDict:
        """The rollout tensordict ``(*batch, T)`` of the stacked buffers (as torchrl's);
        ``outs``: the policy's outputs, ``(T, *batch, ...)`` each."""
        bs = self.batch_size
        order = (1, 0, 2) if len(bs) else (0, 1, 2)
        shape = (*bs, steps) if len(bs) else (steps,)

        def td(floats, flags, reset):
            return self._as_tensordict(np.ascontiguousarray(floats.transpose(order)),
                                       np.ascontiguousarray(flags.transpose(order)),
                                       reset=reset, batch=shape)  # fmt: skip

        root = td(roots, root_flags, True)
        root["next"] = td(nexts, next_flags, False)
        for k, v in outs.items():
            root.set(k, v.movedim(0, len(bs)).contiguous() if len(bs) else v)
        return root

    # ------------------------------------------------------------------ misc
    def render(self, index: int = 0, **kwargs) -> np.ndarray:
        """RGB frame (H, W, 3) of sub-env ``index`` (the backend's renderer)."""
        return self.physics.render(index, **kwargs)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if getattr(self, "physics", None) is not None:
            self.physics.close()
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:
            super().close()
