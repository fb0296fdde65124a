"""groundstation.trajectory: scenario references in NED, waypoint files, generated shapes, resolve()."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation import trajectory as tr
from groundstation.trajectory import Trajectory, TrajectoryError
from sim import scenarios
from sim.state import R

H = 1e-5  # central-difference step, s
FAST = settings(deadline=None, max_examples=60)


def _check_derivatives(traj: Trajectory, n: int = 4001) -> None:
    """Velocity = d position / dt, acceleration = d velocity / dt and yaw rate = d yaw / dt (central differences).

    Tight at random times (a central difference straddling a knot, where the jerk jumps,
    is off by about H * jump / 4); on a regular grid that hits the knots, loose enough for
    that but far too tight for a jump in velocity or acceleration (which would be off by
    half the jump).
    """
    rng = np.random.default_rng(7)
    random_times = np.sort(rng.uniform(H, traj.duration_s - H, n))
    for t, atol in ((random_times, 1e-7), (np.linspace(H, traj.duration_s - H, n), 1e-5)):
        mid, plus, minus = traj.sample(t), traj.sample(t + H), traj.sample(t - H)
        dp = (plus.position_ned_m - minus.position_ned_m) / (2.0 * H)
        dv = (plus.velocity_ned_m_s - minus.velocity_ned_m_s) / (2.0 * H)
        dyaw = (plus.yaw_rad - minus.yaw_rad) / (2.0 * H)
        np.testing.assert_allclose(mid.velocity_ned_m_s, dp, rtol=0, atol=atol)
        np.testing.assert_allclose(mid.acceleration_ned_m_s2, dv, rtol=0, atol=atol)
        np.testing.assert_allclose(mid.yaw_rate_rad_s, dyaw, rtol=0, atol=atol)


def _check_rest_at_ends(traj: Trajectory, start: np.ndarray, acceleration: bool = True) -> None:
    """Starts at ``start`` and is at rest at both ends (velocity, yaw rate and, where asked, acceleration)."""
    eps = 1e-9
    first = traj.sample(0.0)
    np.testing.assert_allclose(first.position_ned_m[0], start, atol=1e-12)
    # just inside both ends, where nothing is held: the motion itself is at rest
    ends = traj.sample(np.array([eps, traj.duration_s - eps]))
    np.testing.assert_allclose(ends.velocity_ned_m_s, 0.0, atol=1e-6)
    if acceleration:
        np.testing.assert_allclose(ends.acceleration_ned_m_s2, 0.0, atol=1e-6)
    np.testing.assert_allclose(ends.yaw_rate_rad_s, 0.0, atol=1e-6)
    # and the hold after the end continues from the last point
    after = traj.sample(np.array([traj.duration_s, traj.duration_s + 5.0]))
    np.testing.assert_allclose(after.position_ned_m, ends.position_ned_m[[1, 1]], atol=1e-8)
    assert np.all(after.velocity_ned_m_s == 0.0) and np.all(after.acceleration_ned_m_s2 == 0.0)


# ---------------------------------------------------------------- scenarios


def test_from_scenario_paper_test2_matches_the_reference_converted_by_hand() -> None:
    scenario = scenarios.get("paper-test2")
    traj = tr.from_scenario(scenario)
    assert traj.name == "paper-test2" and traj.duration_s == scenario.duration_s
    t = np.array([0.0, 5.0, 14.0, 20.0, 30.0, 40.0, 50.0, 59.5])
    rows = scenario.reference.sample(t)
    x0, y0, z0 = scenario.initial_position_m
    s = traj.sample(t)
    np.testing.assert_allclose(s.position_ned_m[:, 0], rows[:, R.X] - x0, atol=1e-12)
    np.testing.assert_allclose(s.position_ned_m[:, 1], -(rows[:, R.Y] - y0), atol=1e-12)
    np.testing.assert_allclose(s.position_ned_m[:, 2], -(rows[:, R.Z] - z0), atol=1e-12)
    np.testing.assert_allclose(s.velocity_ned_m_s, rows[:, [R.VX, R.VY, R.VZ]] * [1, -1, -1], atol=1e-12)
    np.testing.assert_allclose(s.acceleration_ned_m_s2, rows[:, [R.AX, R.AY, R.AZ]] * [1, -1, -1], atol=1e-12)
    np.testing.assert_allclose(s.yaw_rad, -rows[:, R.PSI], atol=1e-12)
    np.testing.assert_allclose(s.yaw_rate_rad_s, -rows[:, R.DPSI], atol=1e-12)


def test_from_scenario_paper_test2_at_t5_from_the_papers_equations() -> None:
    # eqs 72-74 for t <= 15 s: x = 0.25 cos(w t), y = 0.25 sin(w t), z = 0.4 + 0.04 t, w = 2 pi / 15;
    # spawn (-0.2, -0.2, 0)
    w = 2.0 * math.pi / 15.0
    n, e, d, vn, ve, vd, an, ae, ad, yaw, yaw_rate = tr.from_scenario(scenarios.get("paper-test2")).sample(5.0).at(0)
    ph = w * 5.0
    assert n == pytest.approx(0.25 * math.cos(ph) + 0.2, abs=1e-12)
    assert e == pytest.approx(-(0.25 * math.sin(ph) + 0.2), abs=1e-12)
    assert d == pytest.approx(-(0.4 + 0.04 * 5.0), abs=1e-12)
    assert (vn, ve, vd) == pytest.approx((-0.25 * w * math.sin(ph), -0.25 * w * math.cos(ph), -0.04), abs=1e-12)
    assert (an, ae, ad) == pytest.approx((-0.25 * w * w * math.cos(ph), 0.25 * w * w * math.sin(ph), 0.0), abs=1e-12)
    assert ve > 0.0 and ae > 0.0  # y' < 0 and y'' < 0 at t = 5 s: the east components flip sign
    assert (yaw, yaw_rate) == (0.0, 0.0)
    # psi_d = 0.5 rad (counter-clockwise) for 15 < t <= 35 s is yaw -0.5 rad in NED (clockwise positive)
    assert tr.from_scenario(scenarios.get("paper-test2")).sample(20.0).yaw_rad[0] == pytest.approx(-0.5)


def test_from_scenario_yaw_stays_continuous() -> None:
    s = tr.from_scenario(scenarios.get("yaw")).sample(np.array([10.0, 20.0, 30.0]))
    np.testing.assert_allclose(s.yaw_rad, [-math.pi / 2, -math.pi, math.radians(170.0)])  # no wrapping here


def test_sample_holds_before_zero_and_after_the_end() -> None:
    traj = tr.from_scenario(scenarios.get("paper-test2"))
    s = traj.sample(np.array([-1.0, 0.0, 60.0, 70.0]))
    np.testing.assert_allclose(s.position_ned_m[0], s.position_ned_m[1])
    np.testing.assert_allclose(s.position_ned_m[3], s.position_ned_m[2])
    assert np.all(s.velocity_ned_m_s[[0, 2, 3]] == 0.0) and np.all(s.acceleration_ned_m_s2[[0, 2, 3]] == 0.0)
    assert np.any(s.velocity_ned_m_s[1] != 0.0)  # at t = 0 the reference itself moves (y = 0.25 sin(w t))
    np.testing.assert_array_equal(s.t_s, [-1.0, 0.0, 60.0, 70.0])


def test_samples_at_returns_plain_floats() -> None:
    row = tr.shape("circle").sample(np.array([0.0, 12.0])).at(1)
    assert len(row) == 11 and all(type(v) is float for v in row)


# ---------------------------------------------------------------- shapes


@pytest.mark.parametrize("name", list(tr.SHAPES))
def test_shape_derivatives_are_exact_and_it_starts_and_ends_at_rest(name: str) -> None:
    traj = tr.shape(name)
    assert traj.name == name
    _check_derivatives(traj)
    _check_rest_at_ends(traj, np.zeros(3))


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("circle", {"face_along": True, "laps": 2.0}),
        ("helix", {"face_along": True, "climb_m": -0.5, "altitude_m": 2.0}),
        ("circle", {"altitude_m": 0.0, "ramp_s": 20.0}),  # no climb, no cruise
        ("square", {"altitude_m": 0.0, "side_m": 1.0}),
        ("figure-eight", {"laps": 0.5}),
    ],
)
def test_shape_options_keep_the_derivatives_exact(name: str, options: dict[str, object]) -> None:
    traj = tr.shape(name, **options)
    _check_derivatives(traj)
    _check_rest_at_ends(traj, np.zeros(3))


def test_square_flies_the_edges_at_altitude_with_the_given_peak_speed() -> None:
    side, alt, speed = 2.0, 1.5, 0.5
    traj = tr.square(side_m=side, altitude_m=alt, speed_m_s=speed)
    s = traj.sample(np.linspace(0.0, traj.duration_s, 40001))
    p = s.position_ned_m
    at_alt = np.isclose(p[:, 2], -alt, atol=1e-12)
    on_edge = np.isclose(p[:, 0], 0.0) | np.isclose(p[:, 0], side)
    on_edge |= np.isclose(p[:, 1], 0.0) | np.isclose(p[:, 1], side)
    assert np.all(on_edge[at_alt])
    assert np.all((p[:, :2] >= -1e-12) & (p[:, :2] <= side + 1e-12))
    for corner in ((side, 0.0), (side, side), (0.0, side)):
        assert np.min(np.hypot(p[:, 0] - corner[0], p[:, 1] - corner[1])) < 1e-6
    horizontal = np.hypot(s.velocity_ned_m_s[:, 0], s.velocity_ned_m_s[:, 1])
    assert horizontal.max() == pytest.approx(speed, rel=1e-6)
    # goes north first (clockwise seen from above)
    mid_first_side = traj.sample(np.array([1.875 * alt / 0.5 + 0.5 * 1.875 * side / speed]))
    assert mid_first_side.velocity_ned_m_s[0, 0] == pytest.approx(speed) and mid_first_side.position_ned_m[0, 1] == 0.0


def test_circle_keeps_its_radius_and_face_along_follows_the_velocity() -> None:
    radius, alt = 1.5, 2.0
    traj = tr.circle(radius_m=radius, altitude_m=alt, period_s=10.0, laps=1.5, face_along=True)
    t = np.linspace(0.0, traj.duration_s, 5001)
    s = traj.sample(t)
    at_alt = np.isclose(s.position_ned_m[:, 2], -alt, atol=1e-12)
    distance = np.hypot(s.position_ned_m[:, 0], s.position_ned_m[:, 1] - radius)  # centre radius_m east of the start
    np.testing.assert_allclose(distance[at_alt], radius, atol=1e-12)
    speed = np.hypot(s.velocity_ned_m_s[:, 0], s.velocity_ned_m_s[:, 1])
    moving = speed > 1e-3
    heading = np.arctan2(s.velocity_ned_m_s[moving, 1], s.velocity_ned_m_s[moving, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (s.yaw_rad[moving] - heading))), 0.0, atol=1e-9)
    assert s.yaw_rad[-1] == pytest.approx(2.0 * math.pi * 1.5)  # continuous, not wrapped
    assert speed.max() == pytest.approx(radius * 2.0 * math.pi / 10.0, rel=1e-9)  # cruise at 2 pi / period


def test_circle_turns_clockwise_seen_from_above() -> None:
    traj = tr.circle(radius_m=1.0, altitude_m=0.0, period_s=8.0)
    s = traj.sample(np.array([4.0]))  # ramp 4 s: a quarter of the way in
    assert s.position_ned_m[0, 0] > 0.0 and s.position_ned_m[0, 1] > 0.0  # north-east of the start, centre is east
    cross = s.position_ned_m[0, 0] * s.velocity_ned_m_s[0, 1] - s.position_ned_m[0, 1] * s.velocity_ned_m_s[0, 0]
    assert cross > 0.0  # n ve - e vn > 0 about the start


def test_figure_eight_is_a_lemniscate_of_gerono() -> None:
    size = 3.0
    traj = tr.figure_eight(size_m=size, altitude_m=1.0, period_s=12.0)
    p = traj.sample(np.linspace(0.0, traj.duration_s, 3001)).position_ned_m
    a = size / 2.0
    n, e = p[:, 0], p[:, 1]
    np.testing.assert_allclose(a * a * e * e, n * n * (a * a - n * n), atol=1e-12)  # Gerono: a^2 y^2 = x^2 (a^2 - x^2)
    assert n.max() == pytest.approx(a, abs=1e-3) and n.min() == pytest.approx(-a, abs=1e-3)
    assert e.max() == pytest.approx(a / 2.0, abs=1e-3)


def test_helix_climbs_by_climb_m() -> None:
    traj = tr.helix(radius_m=1.0, climb_m=2.0, altitude_m=1.0, period_s=10.0, turns=3.0)
    end = traj.sample(traj.duration_s)
    np.testing.assert_allclose(end.position_ned_m[0], [0.0, 0.0, -3.0], atol=1e-12)
    s = traj.sample(np.linspace(0.0, traj.duration_s, 2001))
    assert np.all(np.diff(s.position_ned_m[:, 2]) <= 1e-15)  # only ever up


def test_shape_errors() -> None:
    with pytest.raises(TrajectoryError, match=r"unknown shape 'spiral'; known: square, circle, figure-eight, helix"):
        tr.shape("spiral")
    with pytest.raises(TrajectoryError, match=r"radius_m must be finite and > 0, got -1"):
        tr.shape("circle", radius_m=-1.0)
    with pytest.raises(TrajectoryError, match=r"period_s must be finite and > 0, got nan"):
        tr.shape("helix", period_s=float("nan"))
    with pytest.raises(TrajectoryError, match=r"speed_m_s must be finite and > 0, got 0"):
        tr.shape("square", speed_m_s=0)
    with pytest.raises(TrajectoryError, match=r"side_m must be a number"):
        tr.shape("square", side_m="big")
    with pytest.raises(TrajectoryError, match=r"altitude_m must be finite and >= 0"):
        tr.shape("circle", altitude_m=-1.0)
    with pytest.raises(TrajectoryError, match=r"shape 'figure-eight' has no option 'face_along'"):
        tr.shape("figure-eight", face_along=True)
    with pytest.raises(TrajectoryError, match=r"ramp_s must be at most"):
        tr.shape("circle", ramp_s=30.0)
    with pytest.raises(TrajectoryError, match=r"below the origin"):
        tr.shape("helix", altitude_m=1.0, climb_m=-2.0)


# ---------------------------------------------------------------- waypoints


def test_cubic_waypoints_derivatives_rest_and_interpolation() -> None:
    t = [0.0, 2.0, 5.0, 6.0, 10.0]
    p = [[0, 0, 0], [1, 0, -1], [1, 2, -1.5], [0, 2, -1], [0, 0, -1]]
    yaw = np.radians([0.0, 90.0, 170.0, -170.0, 0.0])
    traj = tr.waypoints(t, p, yaw)
    _check_derivatives(traj)
    _check_rest_at_ends(traj, np.zeros(3), acceleration=False)  # a clamped cubic fixes only the end velocities
    s = traj.sample(np.array(t))
    np.testing.assert_allclose(s.position_ned_m, p, atol=1e-12)
    np.testing.assert_allclose(s.yaw_rad, np.radians([0.0, 90.0, 170.0, 190.0, 360.0]), atol=1e-12)  # short way


def test_quintic_waypoints_start_and_end_at_rest_in_acceleration_too() -> None:
    t = [0.0, 2.0, 5.0, 6.0, 10.0]
    p = [[0, 0, 0], [1, 0, -1], [1, 2, -1.5], [0, 2, -1], [0, 0, -1]]
    traj = tr.waypoints(t, p, np.radians([0.0, 90.0, 170.0, -170.0, 0.0]), interpolation="quintic")
    _check_derivatives(traj)
    _check_rest_at_ends(traj, np.zeros(3), acceleration=True)
    np.testing.assert_allclose(traj.sample(np.array(t)).position_ned_m, p, atol=1e-9)
    cubic = tr.waypoints(t, p, interpolation="cubic")
    assert np.abs(cubic.sample(np.array([1e-6])).acceleration_ned_m_s2).max() > 0.1  # what quintic removes


def test_linear_waypoints_velocity_is_the_segment_slope_and_yaw_goes_the_short_way() -> None:
    t = [0.0, 4.0, 6.0]
    p = [[0.0, 0.0, 0.0], [2.0, -4.0, -1.0], [2.0, -4.0, -3.0]]
    traj = tr.waypoints(t, p, np.radians([170.0, -170.0, -170.0]), interpolation="linear")
    s = traj.sample(np.array([1.0, 2.0, 3.9, 4.5, 5.9]))
    np.testing.assert_allclose(s.velocity_ned_m_s[:3], [[0.5, -1.0, -0.25]] * 3)
    np.testing.assert_allclose(s.velocity_ned_m_s[3:], [[0.0, 0.0, -1.0]] * 2)
    np.testing.assert_allclose(s.acceleration_ned_m_s2, 0.0)
    np.testing.assert_allclose(s.position_ned_m[1], [1.0, -2.0, -0.5])
    # 170 -> -170 deg is +20 deg through 180, not -340 deg through 0
    np.testing.assert_allclose(s.yaw_rate_rad_s[:3], math.radians(20.0) / 4.0)
    assert s.yaw_rad[1] == pytest.approx(math.pi)  # halfway: 180 deg
    assert np.all(np.cos(traj.sample(np.linspace(0.0, 4.0, 101)).yaw_rad) < -0.9)  # never near north


def test_waypoints_hold_the_first_until_t0() -> None:
    traj = tr.waypoints([2.0, 5.0], [[1.0, 2.0, -1.0], [3.0, 2.0, -1.0]])
    assert traj.duration_s == 5.0
    s = traj.sample(np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(s.position_ned_m, [[1.0, 2.0, -1.0]] * 3)
    np.testing.assert_allclose(s.velocity_ned_m_s, 0.0, atol=1e-15)
    assert traj.sample(3.5).velocity_ned_m_s[0, 0] > 0.0


@FAST
@given(
    st.lists(st.floats(0.05, 10.0), min_size=1, max_size=8).flatmap(
        lambda gaps: st.tuples(
            st.just(gaps),
            st.floats(0.0, 5.0),
            st.lists(
                st.tuples(*[st.floats(-100.0, 100.0)] * 3), min_size=len(gaps) + 1, max_size=len(gaps) + 1
            ),
            st.lists(st.floats(-360.0, 360.0), min_size=len(gaps) + 1, max_size=len(gaps) + 1),
        )
    )
)
@pytest.mark.parametrize("interpolation", ["cubic", "quintic"])
def test_splines_pass_through_every_waypoint_and_hold_the_last(interpolation, case) -> None:
    gaps, t0, points, yaw_deg = case
    t = t0 + np.concatenate(([0.0], np.cumsum(gaps)))
    if np.any(np.diff(t) <= 0.0):  # rounding of t0 + tiny gaps
        return
    p = np.array(points)
    traj = tr.waypoints(t, p, np.radians(yaw_deg), interpolation=interpolation)
    s = traj.sample(t)
    np.testing.assert_allclose(s.position_ned_m, p, rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.angle(np.exp(1j * (s.yaw_rad - np.radians(yaw_deg)))), 0.0, atol=1e-9)
    assert np.all(np.abs(np.diff(s.yaw_rad)) <= math.pi + 1e-12)
    after = traj.sample(np.array([t[-1] + 0.1, t[-1] + 100.0]))
    np.testing.assert_allclose(after.position_ned_m, [p[-1], p[-1]], rtol=0, atol=1e-9)
    assert np.all(after.velocity_ned_m_s == 0.0) and np.all(after.acceleration_ned_m_s2 == 0.0)


# ---------------------------------------------------------------- files


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


HEAD = "t_s,north_m,east_m,down_m\n"
CSV_OK = """# a route
t_s, north_m, east_m, down_m, yaw_deg

0, 0, 0, 0, 0
2, 1, 0, -1, 90
# turn
4, 1, 1, -1, 180
"""


def test_load_csv(tmp_path: Path) -> None:
    traj = tr.load(_write(tmp_path, "route.csv", CSV_OK))
    assert traj.name == "route" and traj.duration_s == 4.0 and traj.interpolation == "cubic"
    s = traj.sample(np.array([0.0, 2.0, 4.0]))
    np.testing.assert_allclose(s.position_ned_m, [[0, 0, 0], [1, 0, -1], [1, 1, -1]], atol=1e-12)
    np.testing.assert_allclose(s.yaw_rad, np.radians([0.0, 90.0, 180.0]), atol=1e-12)
    _check_derivatives(traj)
    linear = tr.load(tmp_path / "route.csv", interpolation="linear")
    assert linear.sample(1.0).velocity_ned_m_s[0] == pytest.approx([0.5, 0.0, -0.5])


def test_load_csv_yaw_column_is_optional_and_columns_may_come_in_any_order(tmp_path: Path) -> None:
    traj = tr.load(_write(tmp_path, "r.csv", "down_m,t_s,east_m,north_m\n-1,0,0,0\n-2,3,1,2\n"))
    s = traj.sample(np.array([0.0, 3.0]))
    np.testing.assert_allclose(s.position_ned_m, [[0, 0, -1], [2, 1, -2]], atol=1e-12)
    np.testing.assert_array_equal(s.yaw_rad, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (HEAD + "0,0,0,0\n# c\n1,0,abc,0\n", r"route\.csv line 4, field east_m: not a number: 'abc'"),
        ("t_s,north_m,down_m\n0,0,0\n1,0,0\n", r"route\.csv line 1: missing required column 'east_m'; "
                                                r"header found: t_s, north_m, down_m"),
        ("t_s,north_m,east_m,down_m,speed\n", r"route\.csv line 1, field 'speed': unknown column"),
        ("\n# x\nt_s,north_m,east_m,down_m\n0,0,0,0\n1,0,0\n", r"route\.csv line 5: expected 4 fields .* found 3"),
        ("t_s,north_m,east_m,down_m\n0,0,0,0\n1,0,inf,0\n", r"route\.csv line 3, field east_m: not finite: inf"),
        ("t_s,north_m,east_m,down_m\n0,0,0,0\n2,0,0,0\n2,1,0,0\n",
         r"route\.csv line 4, field t_s: time 2\.0 s is not after 2\.0 s \(line 3\)"),
        ("t_s,north_m,east_m,down_m\n0,0,0,0\n", r"route\.csv: needs at least 2 waypoints, found 1"),
        (HEAD + "-1,0,0,0\n1,0,0,0\n", r"route\.csv line 2, field t_s: the first time must be >= 0"),
        ("t_s,north_m,east_m,down_m,t_s\n", r"route\.csv line 1, field t_s: column given twice"),
        ("# only a comment\n", r"route\.csv: no header row"),
        ("t_s,north_m,east_m,down_m,yaw_deg\n0,0,0,0,\n1,0,0,0,0\n", r"route\.csv line 2, field yaw_deg: not a number"),
    ],
)
def test_load_csv_errors_name_the_line_and_field(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, "route.csv", text)
    with pytest.raises(TrajectoryError, match=message):
        tr.load(path)


def _json(tmp_path: Path, doc: object) -> Path:
    return _write(tmp_path, "route.json", json.dumps(doc))


def _wp(t: float, n: float = 0.0, **extra: object) -> dict[str, object]:
    return {"t_s": t, "north_m": n, "east_m": 0.0, "down_m": -1.0, **extra}


def test_load_json(tmp_path: Path) -> None:
    doc = {"name": "hop", "interpolation": "linear", "waypoints": [_wp(0.0), _wp(2.0, 1.0, yaw_deg=90), _wp(4.0, 1.0)]}
    traj = tr.load(_json(tmp_path, doc), interpolation="cubic")  # the file's choice wins
    assert traj.name == "hop" and traj.interpolation == "linear" and traj.duration_s == 4.0
    s = traj.sample(np.array([1.0, 3.0]))
    np.testing.assert_allclose(s.velocity_ned_m_s, [[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(s.yaw_rate_rad_s, [math.radians(45.0), -math.radians(45.0)])
    cubic = tr.load(_json(tmp_path, {"waypoints": [_wp(0.0), _wp(3.0, 2.0), _wp(5.0, 1.0)]}))
    assert cubic.name == "route" and cubic.interpolation == "cubic"
    _check_derivatives(cubic)
    _check_rest_at_ends(cubic, np.array([0.0, 0.0, -1.0]), acceleration=False)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"waypoints": [_wp(0.0), {**_wp(1.0), "east_m": "abc"}]},
         r"route\.json waypoints\[1\], field east_m: not a number: 'abc'"),
        ({"waypoints": [_wp(0.0), {"t_s": 1.0, "north_m": 0, "east_m": 0}]},
         r"route\.json waypoints\[1\], field down_m: missing"),
        ({"waypoints": [_wp(0.0), _wp(1.0, speed=2)]}, r"route\.json waypoints\[1\], field 'speed': unknown field"),
        ({"waypoints": [_wp(0.0), _wp(2.0), _wp(1.0)]},
         r"route\.json waypoints\[2\], field t_s: time 1\.0 s is not after 2\.0 s \(waypoints\[1\]\)"),
        ({"waypoints": [_wp(0.0), _wp(1.0, yaw_deg=True)]}, r"waypoints\[1\], field yaw_deg: not a number: True"),
        ({"waypoints": [_wp(0.0)]}, r"route\.json: needs at least 2 waypoints, found 1"),
        ({"waypoints": [_wp(0.0), _wp(1.0)], "interpolation": "spline"},
         r"route\.json, field interpolation: unknown interpolation 'spline'; known: cubic, quintic, linear"),
        ({"waypoints": [_wp(0.0), 3]}, r"route\.json waypoints\[1\]: must be an object"),
        ({"points": []}, r"route\.json: unknown field 'points'"),
        ([1, 2], r"route\.json: the top level must be an object"),
    ],
)
def test_load_json_errors_name_the_index_and_field(tmp_path: Path, doc: object, message: str) -> None:
    with pytest.raises(TrajectoryError, match=message):
        tr.load(_json(tmp_path, doc))


def test_load_json_non_finite_and_syntax_errors(tmp_path: Path) -> None:
    path = _write(tmp_path, "route.json", '{"waypoints": [{"t_s": 0, "north_m": 0, "east_m": 0, "down_m": 0},\n'
                                          '{"t_s": 1, "north_m": NaN, "east_m": 0, "down_m": 0}]}')  # fmt: skip
    with pytest.raises(TrajectoryError, match=r"route\.json waypoints\[1\], field north_m: not finite: nan"):
        tr.load(path)
    with pytest.raises(TrajectoryError, match=r"route\.json line 2, column \d+: not valid JSON"):
        tr.load(_write(tmp_path, "route.json", '{"waypoints": [\n,]}'))


def test_load_rejects_other_suffixes_and_bad_interpolation(tmp_path: Path) -> None:
    suffix_error = r"route\.txt: unknown waypoint file type '\.txt'; accepted: \.csv, \.json$"
    with pytest.raises(TrajectoryError, match=suffix_error):
        tr.load(_write(tmp_path, "route.txt", CSV_OK))
    with pytest.raises(TrajectoryError, match=r"unknown interpolation 'quadratic'; known: cubic, quintic, linear"):
        tr.load(_write(tmp_path, "route.csv", CSV_OK), interpolation="quadratic")
    with pytest.raises(TrajectoryError, match=r"missing\.csv: file not found"):
        tr.load(tmp_path / "missing.csv")


# ---------------------------------------------------------------- resolve


def test_resolve_scenario_shape_and_file(tmp_path: Path) -> None:
    scenario = tr.resolve("paper-test2")
    assert scenario.name == "paper-test2" and scenario.duration_s == 60.0
    np.testing.assert_allclose(scenario.sample(0.0).position_ned_m[0], [0.45, -0.2, -0.4])  # (0.25, 0, 0.4) - spawn
    circle = tr.resolve("circle")
    assert circle.name == "circle" and circle.duration_s == pytest.approx(tr.circle().duration_s)
    path = _write(tmp_path, "route.csv", CSV_OK)
    assert tr.resolve(str(path)).duration_s == 4.0


def test_resolve_unknown_lists_the_names() -> None:
    with pytest.raises(TrajectoryError) as info:
        tr.resolve("nowhere.csv")
    message = str(info.value)
    for name in (*scenarios.SCENARIOS, *tr.SHAPES):
        assert name in message
    assert "no file 'nowhere.csv' was found" in message
