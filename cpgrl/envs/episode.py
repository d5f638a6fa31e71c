"""The compiled episode path: a whole rollout of the virtual system in one compiled call.

:meth:`cpgrl.envs.virtual.VirtualBipedEnv.fast_rollout` runs an episode (or a batch of
them) step by step from Python: the policy is a torch module, the env's step a few
compiled calls and numpy. On the native backend that Python and torch work costs about
25 times the physics (``docs/speed.md``). This module runs the same episode in one numba
call, :func:`virtual_episode`: the CPG feedback actor (float32, as torch computes it),
its exploration (noise on u drawn beforehand by the exploration's own torch code, or
perturbed gains), the basic CPG (:func:`cpgrl.envs.kernels.cpg_interval`), the body
(:func:`cpgrl.envs.physics.native.advance_serial`), the perturbations, the reward, the
fall and blow-up checks and the output buffers (:func:`cpgrl.envs.kernels.pack_outputs`,
``pack_virtual``), in the order the env's step takes them. It fills the same buffers
``fast_rollout`` fills, so the trajectory tensordict is built by the same code and is
equal to the bit (``tests/test_episode.py``).

It applies when (:func:`plan`) the env runs the native backend with the paper's reward
and no thigh limit (``env.thigh_limit=inf``), and the policy is one of the CPG feedback
actors the library builds
(``make_actor_module`` of a :class:`~cpgrl.cpg.feedback.FeedbackActor` without ``W_act``
or of a :class:`~cpgrl.cpg.feedback.FeedbackPopulation`, or the learner's
``exploration_policy``); anything else (a custom policy, a learned ``W_act``, PyBullet)
takes the step-by-step path. ``env.rollout`` (``VirtualEnvConfig.rollout``) chooses
between the two; ``"compiled"``, the default, was chosen by ``benchmarks/bench.py``.

numba's disk cache keys a compiled function on its own source file only: after an edit
to a kernel it calls in another module (:mod:`cpgrl.envs.kernels`, the native physics,
:mod:`cpgrl.envs.physics.model`), delete the ``*.nbi`` / ``*.nbc`` files under
``cpgrl/envs/__pycache__`` or this kernel runs the old code (a fresh install has none).

One assumption about torch is checked, not derived: that it sums the eight products of
the structured feedback ``(s[..., None, :] * A).sum(-1)`` in order (it does, on this
CPU, at every batch size; ``tests/test_episode.py`` checks it first).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch
from numba import njit

from cpgrl.envs import kernels
from cpgrl.envs.physics.native import NativePhysics, advance_serial
from cpgrl.envs.terrain import ground_height

log = logging.getLogger(__name__)

# the rollout's output modes (what the policy's "action" is)
MEAN = 0  # the actor's feedback itself
NOISE = 1  # the feedback plus noise drawn beforehand
GAINS = 2  # the feedback with each row's perturbed gains

# the outputs the env computes (its ``_computed`` keys), as codes for the kernel
_CODES = {"time": 0, "hip_height": 1, "foot_height": 2, "reward_height": 3,
          "reward_speed": 4, "reward": 5}  # fmt: skip


@njit(cache=True)
def _feedback(roots, t, row, s_col, a, add_zero, out):
    """``Feed_j = sum_k s_k A[row, j, k]`` in float32 for the sensors ``s`` of
    ``roots[t, row]``, k in order (torch's sum of the materialized products), plus
    ``W_act y`` = +0 where the actor adds it."""
    for j in range(12):
        acc = roots[t, row, s_col] * a[row, j, 0]
        for k in range(1, 8):
            acc = acc + roots[t, row, s_col + k] * a[row, j, k]
        if add_zero:
            acc = acc + np.float32(0.0)
        out[j] = acc


@njit(cache=True)
def virtual_episode(roots, root_flags, nexts, next_flags, out_mean, out_action,
                    a_mean, a_exec, mode, add_zero, noise, s_col, low, high,
                    steps, dead, last_fall, last_term, last_trunc, last_blown,
                    u, v, u_prev, v_prev, tau_seq, u0, w, tau, tau_adapt, beta,
                    torque_matrix, rk4, dt, n_sub, cpg_limit,
                    q, dq, anchor, meas, applied, hip_mass, ptime, valid,
                    push_start, push_duration, push_force, pushing, params, inertial, xs, hs,
                    flat, load_times, load_values, drive_times, drive_values, base_hip_mass,
                    control_dt, fall_height, max_steps, height_w, speed_w, cols, codes,
                    extra_col, until_all, blow_time, nonfinite_at):  # fmt: skip
    """One rollout of every sub-env, as ``VirtualBipedEnv.fast_rollout`` steps it.

    ``roots[0]`` and ``root_flags[0]`` hold the reset's outputs; the kernel fills the
    rest of the buffers (``(T + 1, n, W)``, ``(T + 1, n, 5)``, ``(T, n, W)``,
    ``(T, n, 5)``) and the policy outputs ``out_mean``, ``out_action`` ``(T, n, 12)``,
    and advances the env's and the physics' state arrays in place. Returns ``(steps,
    bad_t, bad_row)``: the steps taken, and where an action was non-finite (-1: none;
    the env then raises as its step does)."""
    n = roots.shape[1]
    n_steps = out_action.shape[0]
    n_extra = 0
    for c in range(codes.shape[0]):
        n_extra += 2 if codes[c] == 2 else 1
    extra = np.empty((n, n_extra))
    act = np.empty((n, 12))
    mean = np.empty(12, dtype=np.float32)
    raw = np.empty(12, dtype=np.float32)
    done = np.zeros(n, dtype=np.bool_)
    stepping = np.empty(n, dtype=np.bool_)
    alive = np.empty(n, dtype=np.bool_)
    lost = np.empty(n, dtype=np.bool_)
    hip_h = np.empty(n)
    foot_h = np.empty((n, 2))
    term0 = np.empty(n)
    term1 = np.empty(n)
    blown = np.empty(n, dtype=np.bool_)
    span = n_sub * dt
    taken = 0
    for t in range(n_steps):
        any_done = False
        for i in range(n):
            any_done = any_done or done[i]
        # --- the policy, on the root of step t
        for i in range(n):
            _feedback(roots, t, i, s_col, a_mean, add_zero, mean)
            if mode == GAINS:
                _feedback(roots, t, i, s_col, a_exec, add_zero, raw)
            elif mode == NOISE:
                for j in range(12):
                    raw[j] = mean[j] + noise[t, i, j]
            else:
                for j in range(12):
                    raw[j] = mean[j]
            if t > 0 and done[i]:  # torchrl keeps a finished sub-env's last outputs
                for j in range(12):
                    out_mean[t, i, j] = out_mean[t - 1, i, j]
                    out_action[t, i, j] = out_action[t - 1, i, j]
            else:
                for j in range(12):
                    out_mean[t, i, j] = mean[j]
                    out_action[t, i, j] = raw[j]
        # --- the env's action check: finite, then clipped to the spec's bounds
        for i in range(n):
            for j in range(12):
                a = np.float64(out_action[t, i, j])
                if not np.isfinite(a):
                    return taken, t, i
                act[i, j] = min(max(a, low[i, j]), high[i, j])
        for i in range(n):
            stepping[i] = not dead[i] and not done[i]
        # --- perturbations due from this interval on (loads, then drive changes)
        for i in range(n):
            t0 = steps[i] * control_dt
            if not stepping[i]:
                continue
            for k in range(load_times.shape[1]):
                tk = load_times[i, k]
                if tk <= t0 + 1e-9 and tk > t0 - control_dt + 1e-9:
                    hip_mass[i] = base_hip_mass + load_values[i, k]
            for k in range(drive_times.shape[1]):
                tk = drive_times[i, k]
                if tk <= t0 + 1e-9 and tk > t0 - control_dt + 1e-9:
                    u0[i] = drive_values[i, k]
        # --- the CPG's interval (u held), its blow-up check
        u_prev[:] = u
        v_prev[:] = v
        kernels.cpg_interval(u, v, act, stepping, dt, n_sub, w, tau, tau_adapt, beta, u0,
                             torque_matrix, rk4, tau_seq)  # fmt: skip
        for i in range(n):
            ok = True
            for j in range(12):
                if not (abs(u[i, j]) < cpg_limit) or not (abs(v[i, j]) < cpg_limit):
                    ok = False
            lost[i] = not ok
            if lost[i]:
                for j in range(12):
                    u[i, j] = u_prev[i, j]
                    v[i, j] = v_prev[i, j]
            alive[i] = stepping[i] and not lost[i]
        # --- the body
        push_now = False
        if pushing:
            for i in range(n):
                for k in range(push_start.shape[1]):
                    if (push_start[i, k] < ptime[i] + span
                            and ptime[i] < push_start[i, k] + push_duration[i, k]):  # fmt: skip
                        push_now = True
        advance_serial(q, dq, anchor, meas, applied, hip_mass, ptime, alive, valid, tau_seq,
                       push_start, push_duration, push_force, push_now, params, inertial, xs,
                       hs, dt)  # fmt: skip
        for i in range(n):
            blown[i] = stepping[i] and not (alive[i] and valid[i])
            if blown[i]:
                blow_time[i] = ptime[i]
                dead[i] = True
            if stepping[i]:
                steps[i] += 1
        # --- the MDP
        for i in range(n):
            if flat:
                hip_h[i] = meas[i, 1]
                foot_h[i, 0] = meas[i, 13]
                foot_h[i, 1] = meas[i, 15]
            else:
                hip_h[i] = meas[i, 1] - ground_height(meas[i, 0], xs, hs)
                foot_h[i, 0] = meas[i, 13] - ground_height(meas[i, 12], xs, hs)
                foot_h[i, 1] = meas[i, 15] - ground_height(meas[i, 14], xs, hs)
        buf = nexts[t]
        flags = next_flags[t]
        for i in range(n):
            fall = hip_h[i] < fall_height and not blown[i]
            r0 = height_w * (hip_h[i] - 0.8 - min(foot_h[i, 0], foot_h[i, 1]))
            r1 = speed_w * min(max(meas[i, 6], -1.0), 1.0)
            term = fall or blown[i]
            trunc = steps[i] >= max_steps and not term
            b = blown[i]
            if not stepping[i]:  # not stepped: its last flags, no reward
                r0 = 0.0
                r1 = 0.0
                fall, term, trunc, b = last_fall[i], last_term[i], last_trunc[i], last_blown[i]
            if b:
                r0 = 0.0
                r1 = 0.0
            last_fall[i], last_term[i], last_trunc[i], last_blown[i] = fall, term, trunc, b
            term0[i] = r0
            term1[i] = r1
            flags[i, 0], flags[i, 1], flags[i, 2], flags[i, 3] = fall, b, term, trunc
            c = 0
            for k in range(codes.shape[0]):
                code = codes[k]
                if code == 0:
                    extra[i, c] = steps[i] * control_dt
                elif code == 1:
                    extra[i, c] = hip_h[i]
                elif code == 2:
                    extra[i, c] = foot_h[i, 0]
                    c += 1
                    extra[i, c] = foot_h[i, 1]
                elif code == 3:
                    extra[i, c] = r0
                elif code == 4:
                    extra[i, c] = r1
                else:
                    extra[i, c] = r0 + r1
                c += 1
        kernels.pack_outputs(meas, cols, extra, buf)
        kernels.pack_virtual(meas, u, v, applied, buf, extra_col)
        last = roots[0] if t == 0 else nexts[t - 1]  # the env's last outputs
        for i in range(n):
            finite = True
            for c in range(buf.shape[1]):
                if not np.isfinite(buf[i, c]):
                    finite = False
            if not finite:  # the env's last line of defence: a blow-up, its last outputs
                nonfinite_at[i] = t
                buf[i, :] = last[i, :]
                flags[i, 0], flags[i, 1], flags[i, 2], flags[i, 3] = False, True, True, False
                dead[i] = True
                last_fall[i], last_term[i], last_trunc[i], last_blown[i] = False, True, False, True
            flags[i, 4] = flags[i, 2] or flags[i, 3]
        # --- the rollout's bookkeeping (fast_rollout's)
        if t > 0 and any_done:
            for i in range(n):
                if done[i]:
                    nexts[t, i, :] = nexts[t - 1, i, :]
                    next_flags[t, i, :] = next_flags[t - 1, i, :]
        taken = t + 1
        n_done = 0
        for i in range(n):
            done[i] = done[i] or next_flags[t, i, 4]
            if done[i]:  # a finished sub-env's root stays put
                n_done += 1
                for c in range(roots.shape[2]):
                    roots[t + 1, i, c] = roots[t, i, c]
                for c in range(5):
                    root_flags[t + 1, i, c] = root_flags[t, i, c]
            else:
                for c in range(roots.shape[2]):
                    roots[t + 1, i, c] = nexts[t, i, c]
                for c in range(5):
                    root_flags[t + 1, i, c] = next_flags[t, i, c]
        if (n_done == n) if until_all else (n_done > 0):
            break
    return taken, -1, -1


@dataclass
class Plan:
    """What the kernel needs of a policy: the feedback matrices ``(n, 12, 8)`` float32 of
    its mean and (``mode == GAINS``) of each row's executed gains, whether it adds
    ``W_act y`` (all zeros), its output keys, the exploration noise to draw (``noise``:
    a :class:`~cpgrl.algos.cpg_ac.exploration.FlexorNoise`), and outputs constant over
    the episode (the gain noise ``delta``)."""

    a_mean: np.ndarray
    a_exec: np.ndarray
    mode: int
    add_zero: bool
    mean_key: str | None
    action_key: str
    noise: object | None = None
    constant: dict | None = None


def _rows(a: torch.Tensor, n: int) -> np.ndarray:
    a = a.detach().to(torch.float32).reshape(-1, 12, 8)
    if a.shape[0] == 1:
        a = a.expand(n, 12, 8)
    return np.ascontiguousarray(a.numpy())


def plan(env, policy) -> Plan | None:
    """The kernel's plan for ``policy`` on ``env``, or None where the compiled path does
    not apply (see the module docstring)."""
    from tensordict.nn import TensorDictModule

    from cpgrl.cpg import matsuoka
    from cpgrl.cpg.feedback import FeedbackActor, FeedbackPopulation

    c = env.config
    native = isinstance(env.physics, NativePhysics)
    if not native or c.reward.preset != "paper" or math.isfinite(c.thigh_limit):
        return None
    if type(policy) is not TensorDictModule or list(policy.in_keys) != ["sensors", ("cpg", "y")]:
        return None
    module, n, bs = policy.module, env.n_envs, env.batch_size
    out = list(policy.out_keys)

    def zero_w(actor) -> bool:
        return isinstance(actor, FeedbackActor) and not bool(actor.w_act.detach().any())

    if isinstance(module, FeedbackActor) and zero_w(module) and len(out) == 1:
        a = _rows(matsuoka.feedback_matrix(module.gains, module.basis), n)
        return Plan(a, a, MEAN, True, None, out[0])
    if isinstance(module, FeedbackPopulation) and len(out) == 1:
        p = module.gains.shape[0]
        if not (len(bs) == 1 and p in (1, n)):
            return None  # (a shape the env refuses: the step-by-step path says so)
        a = _rows(matsuoka.feedback_matrices(module.gains, module.basis), n)
        return Plan(a, a, MEAN, False, None, out[0])
    from cpgrl.algos.cpg_ac.exploration import _NoisyActor

    if not (isinstance(module, _NoisyActor) and zero_w(module.actor)):
        return None
    actor, noise = module.actor, module.noise
    a = _rows(matsuoka.feedback_matrix(actor.gains, actor.basis), n)
    if noise.kind == "gains" and out == ["action_mean", "action", "gain_noise"]:
        delta = noise.draw(bs)  # the rollout's first step draws and holds it
        a_exec = _rows(matsuoka.feedback_matrices(actor.gains + delta, actor.basis), n)
        return Plan(a, a_exec, GAINS, True, out[0], out[1], constant={out[2]: delta})
    if noise.kind == "action" and out == ["action_mean", "action"]:
        if noise.sigma <= 0:
            return Plan(a, a, MEAN, True, out[0], out[1])
        return Plan(a, a, NOISE, True, out[0], out[1], noise=noise)
    return None


def _draw(noise, shape, steps: int) -> np.ndarray:
    """``steps`` steps of the exploration's noise on u, drawn as its forward draws them."""
    if steps == 0:
        return np.zeros((0, *shape), dtype=np.float32)
    return noise.episode(shape, steps).numpy()


def rollout(env, p: Plan, max_steps: int, until: str):
    """Run the kernel for ``env`` (a native :class:`VirtualBipedEnv`) and the plan ``p``;
    returns what ``fast_rollout`` passes to ``_stack_rollout``."""
    n, bs, ph = env.n_envs, env.batch_size, env.physics
    c = env.config
    w_ = env._width
    keys = env._keys
    col = dict(zip(keys, np.cumsum([0, *env._sizes[:-1]])))
    roots = np.empty((max_steps + 1, n, w_), dtype=np.float32)
    root_flags = np.empty((max_steps + 1, n, 5), dtype=bool)
    nexts = np.empty((max_steps, n, w_), dtype=np.float32)
    next_flags = np.empty((max_steps, n, 5), dtype=bool)
    first = env.reset()  # (the env's own reset: seeds, spec checks)
    roots[0] = env._last_buf
    root_flags[0] = np.concatenate([first[k].reshape(n, 1).numpy() for k in
                                    ("fall", "nonfinite", "terminated", "truncated", "done")], 1)  # fmt: skip
    shape = (*bs, 12)
    noise = np.zeros((0, n, 12), dtype=np.float32)
    if p.noise is not None:  # drawn for every step; rewound to the steps taken below
        gen_state, z = p.noise.generator.get_state(), p.noise._z
        noise = _draw(p.noise, shape, max_steps).reshape(max_steps, n, 12)
    out_mean = np.empty((max_steps, n, 12), dtype=np.float32)
    out_action = np.empty((max_steps, n, 12), dtype=np.float32)
    low, high = env._action_bounds()
    w, tau, tau_adapt, beta = env._cpg_params
    push = env._push
    none = (np.zeros((n, 0)), np.zeros((n, 0)))
    loads = env._loads or none
    drives = env._drives or none
    codes = np.array([_CODES[k] for k in env._computed], dtype=np.int64)
    blow_time = np.full(n, np.nan)
    nonfinite_at = np.full(n, -1, dtype=np.int64)
    pushing = push is not None
    start, duration, force = ((push.start, push.duration, push.force) if pushing
                              else ph._no_push)  # fmt: skip
    from cpgrl.envs.body import HIP_MASS
    from cpgrl.envs.reference import TORQUE_MATRIX
    from cpgrl.envs.virtual import CPG_STATE_LIMIT

    fall, term, trunc, blown = env._last_done
    steps, bad_t, bad_row = virtual_episode(
        roots, root_flags, nexts, next_flags, out_mean, out_action,
        p.a_mean, p.a_exec, p.mode, p.add_zero, noise, int(col["sensors"]), low, high,
        env._steps, env._dead, fall, term, trunc, blown,
        env._u, env._v, env._uv_prev[0], env._uv_prev[1], env._tau_seq, env._u0, w, tau,
        tau_adapt, beta, TORQUE_MATRIX, env.cpg_config.integrator == "rk4", c.physics.dt,
        c.n_substeps, CPG_STATE_LIMIT,
        ph._q, ph._dq, ph._anchor, ph.measurements, ph.applied, ph.hip_mass, ph.time, ph._valid,
        start, duration, force, pushing, ph._params, ph._inertial, ph.terrain.xs, ph.terrain.hs,
        env.terrain.flat, loads[0], loads[1], drives[0], drives[1], HIP_MASS, c.control_dt,
        c.fall_height, c.max_steps, c.reward.height_weight, c.reward.speed_weight, env._cols,
        codes, env._extra_col, until == "all", blow_time, nonfinite_at,
    )  # fmt: skip
    if p.noise is not None and steps < max_steps:
        # the step-by-step path draws only for the steps it takes: leave the generator there
        p.noise.generator.set_state(gen_state)
        p.noise._z = z
        _draw(p.noise, shape, steps)
    for i in np.flatnonzero(np.isfinite(blow_time)):
        log.warning("env %d: simulator blow-up at t=%.4f s", i, blow_time[i])
    for i in np.flatnonzero(nonfinite_at >= 0):
        log.warning("envs %s: non-finite outputs, ended as a blow-up", [int(i)])
    if bad_t >= 0:  # the env's message
        a = out_action[bad_t].astype(np.float64)
        bad = np.argwhere(~np.isfinite(a))[:4].tolist()
        raise ValueError(f"'action' has non-finite entries at (env, index) {bad}")
    if steps:
        env._last_buf = nexts[steps - 1]
    outs = {}
    if p.mean_key is not None:
        outs[p.mean_key] = torch.from_numpy(out_mean[:steps].reshape(steps, *shape))
    outs[p.action_key] = torch.from_numpy(out_action[:steps].reshape(steps, *shape))
    for k, v in (p.constant or {}).items():
        outs[k] = v.expand(steps, *v.shape)
    return roots[:steps], root_flags[:steps], nexts[:steps], next_flags[:steps], outs, steps
