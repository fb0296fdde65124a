"""The overshoot measure (sim.metrics): how far past the reference a vehicle goes after the
start and after each reference step, accumulated in the kernel, on series whose overshoot
is known, and compiled against plain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import metrics
from sim.jit import plain
from sim.state import N_R, N_X, R, X
from sim.vehicle import PAPER_VEHICLE

DT = 1e-3


def _score(t, ref_z, z, ref_psi=None, psi=None, module=metrics):
    n = len(t)
    xs = np.zeros((n, N_X))
    refs = np.zeros((n, N_R))
    xs[:, X.PZ] = z
    refs[:, R.Z] = ref_z
    if ref_psi is not None:
        refs[:, R.PSI] = ref_psi
        xs[:, X.PSI] = psi
    ws = np.full((n, 4), 600.0)
    m = metrics.new_metrics()
    module.accumulate_series(m, xs, refs, ws, PAPER_VEHICLE.to_array(), 0.0, DT)
    return metrics.summary(m)["overshoot"]


def test_a_step_answered_past_the_reference_overshoots_by_as_much():
    t = np.arange(0.0, 4.0, DT)
    ref = np.where(t < 1.0, 0.0, 1.0)
    # still until the step; then 1 - exp(-3 s) cos(...) with a peak 0.2 above: a damped response
    s = np.clip(t - 1.0, 0.0, None)
    z = np.where(t < 1.0, 0.0, 1.0 - np.exp(-2.0 * s) * np.cos(6.0 * s))
    peak = float(np.max(z - 1.0))
    assert 0.1 < peak < 0.6
    got = _score(t, ref, z)
    assert got["z"] == pytest.approx(peak, abs=1e-12)
    # an approach that never crosses overshoots nothing; the axes not moved neither
    calm = _score(t, ref, np.where(t < 1.0, 0.0, 1.0 - np.exp(-3.0 * s)))
    assert calm == {"x": 0.0, "y": 0.0, "z": 0.0, "psi": 0.0}


def test_each_step_rearms_and_the_largest_counts():
    t = np.arange(0.0, 6.0, DT)
    ref = np.where(t < 1.0, 0.0, np.where(t < 3.0, 1.0, 0.0))
    # moving at 5 m/s (a vehicle does not jump): 0.1 past going up, 0.3 past coming down
    z = np.interp(t, [0.0, 1.0, 1.22, 3.0, 3.28, 6.0], [0.0, 0.0, 1.1, 1.1, -0.3, -0.3])
    assert _score(t, ref, z)["z"] == pytest.approx(0.3, abs=1e-9)
    only_up = np.interp(t, [0.0, 1.0, 1.22, 3.0, 3.2, 6.0], [0.0, 0.0, 1.1, 1.1, 0.1, 0.1])
    assert _score(t, ref, only_up)["z"] == pytest.approx(0.1, abs=1e-9)
    # a step smaller than OS_STEP (5 cm) does not re-arm: the vehicle's rise to 1.1 m stays above
    # the first step's side, 0.07 m past the new reference
    ref_small = np.where(t < 1.0, 0.0, np.where(t < 3.0, 1.0, 1.03))
    z_small = np.interp(t, [0.0, 1.0, 1.2, 3.0, 3.1, 6.0], [0.0, 0.0, 1.0, 1.0, 1.1, 1.1])
    assert _score(t, ref_small, z_small)["z"] == pytest.approx(0.07, abs=1e-9)


def test_a_yaw_step_across_pi_is_seen_as_the_short_turn():
    t = np.arange(0.0, 3.0, DT)
    ref = np.where(t < 1.0, 3.0, -3.0)  # 0.28 rad the short way, through pi
    # turns at 2 rad/s through pi, ends 0.1 past (-2.9 unwrapped)
    end = 2 * np.pi - 2.9
    unwrapped = np.interp(t, [0.0, 1.0, 1.19, 3.0], [3.0, 3.0, end, end])
    psi = (unwrapped + np.pi) % (2 * np.pi) - np.pi
    got = _score(t, np.zeros_like(t), np.zeros_like(t), ref, psi)
    assert got["psi"] == pytest.approx(0.1, abs=1e-9)


def test_compiled_equals_plain():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.0, DT)
    ref = np.where(t < 0.7, 0.2, 1.4)
    z = ref + 0.3 * rng.standard_normal(len(t))
    psi_ref = np.where(t < 1.1, 0.0, 0.5)
    psi = psi_ref + 0.1 * rng.standard_normal(len(t))
    fast = _score(t, ref, z, psi_ref, psi)
    slow = _score(t, ref, z, psi_ref, psi, module=plain("sim.metrics"))
    assert fast == slow and fast["z"] > 0.5 and math.isfinite(fast["psi"])
