"""The virtual system of the CPG-actor-critic: the basic CPG and the body as one env.

Sato, Nakamura & Ishii (2002) section 3: the neuron input is split into the fixed
``I^fix = W^fix y + I^bias`` (the *basic CPG*, inside this env) and the actor's ``u``
(this env's action). The env's state is ``(nu, x)``: the CPG's ``(u, v)`` and the body; so
the actor is a memoryless policy on a fully observed MDP.

MDP, on top of :class:`~cpgrl.envs.biped_env.TagaBipedEnv` (same body keys, reward and
episode end):

* **Action** ``"action"``, ``(*batch, 12)``: the input ``u_i`` added to each neuron
  (the actor's output, e.g. Taga's feedback ``Feed(S; a)``), held over the control
  interval, clamped to ``[-action_limit, action_limit]``.
* **Extra observation**: ``("cpg", "u")``, ``("cpg", "v")``, ``("cpg", "y")`` (12 each: the
  neurons' inner, adaptation and output states), ``"sensors"`` (Taga's S, 8), and
  ``"torques"`` (6, the model torques applied during the last physics step, ankles
  after stance gating).
* Inside a control interval body and CPG are integrated together at the physics step:
  the torques come from the CPG outputs ``y`` of the current state, then the CPG takes one
  step (explicit Euler or RK4) with the held action. The CPG starts at ``u = v = 0``.
  Since the held action is all the CPG sees, its whole interval is integrated first
  (:func:`cpgrl.envs.kernels.cpg_interval`) and the body then steps through the torques.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from torchrl.data import Bounded, Composite, Unbounded

from cpgrl.cpg import matsuoka
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs import episode, kernels, perturbations
from cpgrl.envs.biped_env import BipedEnvConfig, TagaBipedEnv, check_batch_size
from cpgrl.envs.reference import TORQUE_MATRIX
from cpgrl.validation import check_choice, check_float

# A neuron state beyond this magnitude is a blow-up of the CPG's integration (Taga's gait
# keeps |u| below about 10; the action is bounded by ``action_limit``).
CPG_STATE_LIMIT = 1e6


@dataclass
class VirtualEnvConfig(BipedEnvConfig):
    """:class:`BipedEnvConfig` with the virtual system's defaults.

    Args:
        n_substeps: 30 physics steps of 1 ms: the largest control interval (u held) at
            which Taga's gains still give the reference gait at u0 = 5.0, 5.5 and 6.0
            (35 ms falls at u0 = 6.0, 40 ms at 5.5; ``docs/physics.md``).
        action_limit: bound on each entry of the action ``u`` (Taga's feedback peaks at
            about 14 in the reference gait).
        rollout: how :meth:`VirtualBipedEnv.fast_rollout` runs an episode: ``"compiled"``
            (one compiled call per rollout, :mod:`cpgrl.envs.episode`, where it applies:
            the native backend, the paper's reward and a CPG feedback actor without
            ``W_act``; the step-by-step path otherwise) or ``"stepwise"`` (always the
            step-by-step path, the reference). The same trajectories to the bit; the
            default by ``benchmarks/bench.py`` (docs/speed.md).
    """

    n_substeps: int = 30
    action_limit: float = 50.0
    rollout: str = "compiled"

    def __post_init__(self):
        super().__post_init__()
        check_float("env.action_limit", self.action_limit, 0.0, lo_open=True)
        check_choice("env.rollout", self.rollout, ("compiled", "stepwise"))


class VirtualBipedEnv(TagaBipedEnv):
    """Basic CPG + the body; the action is the actor's input ``u`` to the 12 neurons.

    Args:
        config: :class:`VirtualEnvConfig`.
        cpg: :class:`~cpgrl.cpg.network.CPGConfig` of the basic CPG (Taga's by default);
            the env is where it is given (``env.cpg_config``), for every later use.
        batch_size, seed, device, physics: as for :class:`TagaBipedEnv`.
    """

    def __init__(self, config: VirtualEnvConfig | None = None, cpg: CPGConfig | None = None,
                 batch_size=(), seed=None, device="cpu", physics=None):  # fmt: skip
        config = config or VirtualEnvConfig()
        self.cpg_config = cpg or CPGConfig()
        self.cpg_config.check_step(config.physics.dt)
        batch_size = check_batch_size(batch_size)
        n = int(np.prod(batch_size)) if len(batch_size) else 1
        w, tau, tau_adapt, beta, u0 = self.cpg_config.arrays()
        self._cpg_params = (w, tau, tau_adapt, beta)
        self._u0 = np.full(n, u0)  # the tonic drive of each sub-env (a perturbation moves it)
        self._u = np.zeros((n, matsuoka.N_NEURONS))
        self._v = np.zeros((n, matsuoka.N_NEURONS))
        self._tau_seq = np.zeros((config.n_substeps, n, 6))
        self._uv_prev = (np.zeros_like(self._u), np.zeros_like(self._v))
        super().__init__(config, batch_size=batch_size, seed=seed, device=device, physics=physics)

    def _make_action_spec(self):
        lim = float(self.config.action_limit)
        return Bounded(-lim, lim, shape=(*self.batch_size, matsuoka.N_NEURONS))

    def _extra_specs(self) -> dict:
        bs = self.batch_size
        cpg = Composite(
            u=Unbounded(shape=(*bs, 12)), v=Unbounded(shape=(*bs, 12)),
            y=Unbounded(shape=(*bs, 12)), shape=bs,
        )  # fmt: skip
        return {
            "cpg": cpg,
            "sensors": Unbounded(shape=(*bs, 8)),
            "torques": Unbounded(shape=(*bs, 6)),
        }

    def set_perturbations(self, per_env) -> None:
        super().set_perturbations(per_env)
        self._drives = perturbations.schedule(self._perturbations, "u0")

    def _begin_interval_due(self, t0, stepping):
        super()._begin_interval_due(t0, stepping)
        if self._drives is not None:
            times, values = self._drives
            hit = perturbations.due(times, t0, self.config.control_dt) & stepping[:, None]
            for i, j in zip(*np.nonzero(hit)):
                self._u0[i] = values[i, j]

    def _interval_torques(self, action, alive):
        # The CPG does not see the body inside an interval (u is held), so its whole
        # interval is integrated at once: the torques of every physics step.
        np.copyto(self._uv_prev[0], self._u)
        np.copyto(self._uv_prev[1], self._v)
        kernels.cpg_interval(
            self._u, self._v, action, alive, self.config.physics.dt, self.config.n_substeps,
            *self._cpg_params, self._u0, TORQUE_MATRIX, self.cpg_config.integrator == "rk4",
            self._tau_seq,
        )  # fmt: skip
        lost = ~(
            (np.abs(self._u) < CPG_STATE_LIMIT).all(1) & (np.abs(self._v) < CPG_STATE_LIMIT).all(1)
        )
        if lost.any():  # a CPG blow-up: keep its last finite state for the outputs
            self._u[lost] = self._uv_prev[0][lost]
            self._v[lost] = self._uv_prev[1][lost]
        return self._tau_seq, lost

    def fast_rollout(self, policy, max_steps: int, until: str = "any"):
        """:meth:`TagaBipedEnv.fast_rollout`, in one compiled call where
        ``env.rollout="compiled"`` and the case allows (:func:`cpgrl.envs.episode.plan`);
        ``self.last_rollout`` says which path ran."""
        check_choice("fast_rollout's until", until, ("any", "all"))
        plan = episode.plan(self, policy) if self.config.rollout == "compiled" else None
        self.last_rollout = "stepwise" if plan is None else "compiled"
        if plan is None:
            return super().fast_rollout(policy, max_steps, until)
        return self._stack_rollout(*episode.rollout(self, plan, max_steps, until))

    def _reset_internal(self, idx):
        self._u[idx] = 0.0
        self._v[idx] = 0.0
        self._u0[idx] = self.cpg_config.u0  # (a change due at t = 0 acts at the first step)

    def _extra_layout(self) -> list:
        return [(("cpg", "u"), 12), (("cpg", "v"), 12), (("cpg", "y"), 12), ("sensors", 8),
                ("torques", 6)]  # fmt: skip

    def _fill_extra(self, buf, col):
        kernels.pack_virtual(self.physics.measurements, self._u, self._v, self.physics.applied,
                             buf, col)  # fmt: skip
