"""The reference trajectory's reader and the torque table against the spec and the CSV."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from cpgrl.envs.reference import TORQUE_MATRIX, max_deviation, torques_from_outputs

DATA = __import__("pathlib").Path(__file__).parent / "data"


def test_reader_converts_th_to_theta(reference):
    with open(DATA / "taga_reference_runR_3s.csv", newline="") as f:
        first = next(csv.DictReader(f))
    assert reference["theta_thigh_r"][0] == pytest.approx(float(first["th_thigh_r"]) - math.pi / 2)
    assert reference["u"].shape == (len(reference["t"]), 12)
    assert reference["contact"].shape == (len(reference["t"]), 2)
    # spec section 5: the right leg straight at th = 0.45 pi, i.e. theta = -0.05 pi
    assert reference["theta_shank_r"][0] == pytest.approx(-0.05 * math.pi, abs=1e-7)  # CSV digits


def test_torque_table_is_the_specs():
    """Tr1 = 85 y2 - 15 y1, Tr3 = 15 y6 - 15 y5, Tr5 = 75 y10 - 100 y9 (spec section 2)."""
    y = np.zeros(12)
    y[[0, 1, 4, 5, 8, 9]] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    tr = torques_from_outputs(y)
    assert tr[0] == 85 * 2 - 15 * 1 and tr[2] == 15 * 4 - 15 * 3 and tr[4] == 75 * 6 - 100 * 5
    assert tr[1] == tr[3] == tr[5] == 0.0
    assert np.count_nonzero(TORQUE_MATRIX) == 12


def test_max_deviation_of_a_known_offset(reference):
    t = np.linspace(0, 0.5, 101)
    shifted = np.interp(t, reference["t"], reference["hip_x"]) + 0.003 * t
    dev = max_deviation(t, {"hip_x": shifted}, reference, until_s=0.25)
    assert dev["hip_x"] == pytest.approx(0.003 * 0.25, rel=1e-9)
