"""The spec's reference trajectory (``tests/data/taga_reference_runR_3s.csv``) and the
model's torque table, for comparing a simulation against the exact model."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cpgrl.envs.body import REFERENCE_Q0

# Torque table (spec docs/spec/taga_biped.md section 2): (T^I, T^E) per joint, flexor then extensor.
TORQUE_GAINS = (
    (15.0, 85.0),
    (15.0, 85.0),
    (15.0, 15.0),
    (15.0, 15.0),
    (100.0, 75.0),
    (100.0, 75.0),
)
# Neuron pair (flexor, extensor), zero-based, driving each of Tr1..Tr6.
TORQUE_NEURONS = ((0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11))


def _torque_matrix() -> np.ndarray:
    m = np.zeros((12, 6))
    for k, ((ti, te), (f, e)) in enumerate(zip(TORQUE_GAINS, TORQUE_NEURONS)):
        m[f, k], m[e, k] = -ti, te
    return m


TORQUE_MATRIX = _torque_matrix()  # (12, 6): Tr = y @ TORQUE_MATRIX


def torques_from_outputs(y):
    """Model torques ``(Tr1..Tr6)`` from neuron outputs ``y`` (``(..., 12)``, y = max(0, u)).

    ``Tr_k = T^E y_ext - T^I y_flex``, ankle torques before stance gating. Numpy arrays
    only (use ``y @ torch.as_tensor(TORQUE_MATRIX)`` for tensors).
    """
    return y @ TORQUE_MATRIX


def load_reference(path: str | Path) -> dict[str, np.ndarray]:
    """Read the reference CSV into arrays by column name, angles converted to the
    cpgrl theta convention (from vertical): ``theta = th - pi/2``.

    Raises:
        FileNotFoundError: with the path, if the file is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"reference trajectory not found: {path}")
    data = np.genfromtxt(path, delimiter=",", names=True)
    out = {name: np.asarray(data[name], dtype=float) for name in data.dtype.names}
    for name in ("th_thigh_r", "th_thigh_l", "th_shank_r", "th_shank_l"):
        out[name.replace("th_", "theta_", 1)] = out[name] - math.pi / 2
    out["u"] = np.stack([out[f"u{i}"] for i in range(1, 13)], axis=-1)
    out["v"] = np.stack([out[f"v{i}"] for i in range(1, 13)], axis=-1)
    out["contact"] = np.stack([out["contact_r"], out["contact_l"]], axis=-1)
    return out


def max_deviation(
    t, values: dict[str, np.ndarray], ref: dict[str, np.ndarray], until_s: float
) -> dict:
    """Maximum absolute deviation from the reference of each named trajectory in
    ``values`` (sampled at times ``t``; the reference is interpolated) over ``[0, until_s]``."""
    t = np.asarray(t, dtype=float)
    keep = t <= until_s + 1e-9
    return {
        name: float(np.max(np.abs(np.asarray(v)[keep] - np.interp(t[keep], ref["t"], ref[name]))))
        for name, v in values.items()
    }


Q_NAMES = ("hip_x", "hip_z", "theta_thigh_r", "theta_thigh_l", "theta_shank_r", "theta_shank_l")


def replay_open_loop(ref: dict, config, until_s: float, backend: str = "bullet") -> dict:
    """Replay the reference run's joint torques open loop on a fresh body of the physics
    seam (``backend``): the torque table on the CSV's u, ankles gated by the CSV's
    contacts (so the body's own contact gating is off), interpolated to the physics step.

    Returns:
        the maximum deviation of each generalized coordinate (``Q_NAMES``) over
        ``[0, until_s]``.
    """
    from cpgrl.envs.physics import make_physics
    from cpgrl.envs.terrain import Terrain

    phys = make_physics(backend, 1, config, Terrain(), gate_ankle=False)
    phys.reset(np.array([0]), np.array([REFERENCE_Q0]), np.zeros((1, 6)))
    tau_ref = torques_from_outputs(np.maximum(ref["u"], 0.0))
    tau_ref[:, 4:] *= ref["contact"]
    active = np.ones(1, dtype=bool)
    ts, qs = [], []
    for k in range(int(round(until_s / config.dt)) + 1):
        t = k * config.dt
        ts.append(t)
        qs.append(phys.q[0].copy())
        tau = np.array([[[np.interp(t, ref["t"], tau_ref[:, j]) for j in range(6)]]])
        phys.advance(tau, active)
    phys.close()
    qs = np.array(qs)
    return max_deviation(ts, {n: qs[:, i] for i, n in enumerate(Q_NAMES)}, ref, until_s)
