"""The spline segment of NAV_SPLINE_WAYPOINT (fcu.vehicle.spline) on its own: the curve's
ends and tangents, the speed law along it (cruise, the bend's limit, stopping, the end
speed handed to a following spline) and joining it from where the vehicle is."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fcu.vehicle.spline import Spline, end_tangents

CRUISE, ACC, JERK = 5.0, 3.0, 4.0


def segment(origin, destination, previous=None, next_point=None, next_is_spline=False, end_speed=None):
    start, end = end_tangents(origin, destination, previous, next_point, next_is_spline)
    speed = (CRUISE if next_point is not None else 0.0) if end_speed is None else end_speed
    return Spline(origin, destination, start, end, CRUISE, ACC, JERK, speed)


def fly(curve, dt=0.02, t_max=60.0):
    """The target sampled every ``dt`` until the curve is done: rows t, x, y, z, vx, vy, vz, speed."""
    rows, t = [], 0.0
    curve.continue_from(0.0, curve.speed_m_s, curve.accel_along_m_s2)
    while t < t_max:
        p, v, _ = curve.target(t)
        rows.append((t, *p, *v, curve.speed_m_s))
        if curve.done:
            break
        t += dt
    return np.array(rows)


def test_the_curve_runs_from_origin_to_destination_along_the_chosen_tangents():
    o, d, n = (0.0, 0.0, 5.0), (20.0, -20.0, 5.0), (0.0, -40.0, 5.0)
    curve = segment(o, d, next_point=n, next_is_spline=True)
    assert curve.point(0.0) == pytest.approx(o) and curve.point(1.0) == pytest.approx(d)
    chord = math.dist(o, d)
    # start: along the chord (no spline before); end: towards the next point from the origin (Catmull-Rom)
    assert curve.derivative(0.0) == pytest.approx((20.0, -20.0, 0.0))
    assert curve.derivative(1.0) == pytest.approx((0.0, -chord, 0.0))
    # a straight next leg: the end tangent points along it
    straight = segment(o, d, next_point=(40.0, -20.0, 5.0))
    assert straight.derivative(1.0) == pytest.approx((chord, 0.0, 0.0))
    # continuing a spline: its tangent at the origin is the previous one's
    after = segment(d, n, previous=(0.0, -1.0, 0.0))
    assert after.derivative(0.0) == pytest.approx((0.0, -math.dist(d, n), 0.0))
    # the arc length exceeds the chord (it bends) and is the sum of the tabulated steps
    u = np.linspace(0.0, 1.0, 2001)
    fine = sum(math.dist(curve.point(a), curve.point(b)) for a, b in itertools.pairwise(u))
    assert chord < curve.length_m == pytest.approx(fine, rel=1e-3)


def test_the_target_stops_at_the_destination_within_the_limits():
    curve = segment((0.0, 0.0, 5.0), (30.0, 10.0, 8.0))
    rows = fly(curve)
    assert curve.done and rows[-1, 1:4] == pytest.approx((30.0, 10.0, 8.0), abs=1e-6)
    assert rows[-1, 7] == 0.0  # at rest there
    speed = rows[:, 7]
    accel = np.diff(speed) / np.diff(rows[:, 0])
    assert speed.max() <= CRUISE + 1e-3 and speed.max() > CRUISE - 0.05  # a 32 m leg reaches the cruise speed
    assert np.abs(accel).max() <= ACC + 1e-6
    # the velocity given as feed-forward is the path's own derivative
    v_num = np.gradient(rows[:, 1:4], rows[:, 0], axis=0)
    assert np.abs(v_num[5:-5] - rows[5:-5, 4:7]).max() < 0.1


def test_a_tight_bend_caps_the_speed_and_a_flown_through_end_keeps_it():
    # a hairpin: 10 m chord, next point back beside the origin
    tight = segment((0.0, 0.0, 5.0), (10.0, 0.0, 5.0), previous=(0.0, 1.0, 0.0), next_point=(0.0, 3.0, 5.0),
                    next_is_spline=True, end_speed=2.0)
    kappa = max(tight.curvature(u) for u in np.linspace(0.0, 1.0, 65))
    assert tight.top_speed_m_s == pytest.approx(min(CRUISE, math.sqrt(ACC / kappa)))
    assert tight.top_speed_m_s < CRUISE
    tight.continue_from(0.0, 0.0, 0.0)
    rows = fly(tight)
    assert rows[:, 7].max() <= tight.top_speed_m_s + 1e-3
    assert not tight.stop_at_end and 0.0 < rows[-1, 7] <= 2.0 + 0.2  # passes the end at the next one's speed


def test_joining_starts_at_the_nearest_point_at_the_vehicles_speed_along():
    curve = segment((0.0, 0.0, 5.0), (20.0, 0.0, 5.0), next_point=(40.0, 0.0, 5.0))
    curve.join(0.0, (7.3, 0.4, 5.0), (3.0, 2.0, 0.0))
    assert curve.s_m == pytest.approx(7.3, abs=0.01)  # a straight curve: the projection
    assert curve.speed_m_s == pytest.approx(3.0, abs=0.01)
    curve.join(0.0, (7.3, 0.4, 5.0), (-3.0, 0.0, 0.0))  # moving backwards: from rest
    assert curve.speed_m_s == 0.0
