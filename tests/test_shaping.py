"""Reference shaping (fcu.control.shaping): limits, minimum time, straight paths, yaw, pass-through,
invalid targets, and the compiled kernels against their plain-Python twin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.control import shaping
from fcu.control.shaping import LIM, N_SH, SH, TG, Status, default_limits, make_target
from sim.jit import plain
from sim.state import N_R, R

DT = 1e-3
LIMITS = default_limits()
V_XY = LIMITS[LIM.CRUISE_XY]
A_XY = LIMITS[LIM.ACC_XY]
JERK = LIMITS[LIM.JERK]
YAW_RATE = LIMITS[LIM.YAW_RATE]
YAW_ACC = LIMITS[LIM.YAW_ACC]
YAW_JERK = LIMITS[LIM.YAW_JERK]


def _fly(targets, n, state=None, lim=LIMITS, dt=DT, module=shaping):
    """Drive the kernel ``n`` ticks; ``targets`` is one target or a function of the tick.
    Returns the rows (n x N_R) and the set of status values seen."""
    state = module.new_state() if state is None else state
    out = np.zeros(N_R)
    rows = np.empty((n, N_R))
    seen = set()
    for k in range(n):
        tg = targets(k) if callable(targets) else targets
        seen.add(int(module.step(state, tg, lim, dt, out)))
        rows[k] = out
    return rows, seen


def _arrival(rows, cols, goal, tol=1e-6):
    """Time (s) after which the reference stays within ``tol`` of ``goal`` at rest."""
    err = np.abs(rows[:, cols] - goal).max(axis=1)
    rates = [R.DPSI if c == R.PSI else c + 3 for c in cols]
    still = np.abs(rows[:, rates]).max(axis=1)
    moving = np.nonzero((err > tol) | (still > tol))[0]
    return (moving[-1] + 2) * DT if moving.size else DT


def _min_time(d, v, a, j):
    """Rest-to-rest minimum time over distance d with speed v, acceleration a, jerk j
    (the textbook seven-phase S-curve, independent of the kernel's law)."""

    def accel_time(vp):  # time to go from 0 to vp (and the distance covered)
        t = vp / a + a / j if vp * j >= a * a else 2.0 * math.sqrt(vp / j)
        return t, 0.5 * vp * t

    t_acc, d_acc = accel_time(v)
    if 2.0 * d_acc <= d:
        return 2.0 * t_acc + (d - 2.0 * d_acc) / v
    # no cruise: the peak speed vp covers d in the two ramps
    vp = (-a / j + math.sqrt((a / j) ** 2 + 4.0 * d / a)) * a / 2.0  # d = vp (vp/a + a/j)
    if vp * j < a * a:
        vp = (0.5 * d) ** (2.0 / 3.0) * j ** (1.0 / 3.0)  # d = 2 vp sqrt(vp/j)
    return 2.0 * accel_time(vp)[0]


def _jerk(rows, col):
    return np.diff(rows[:, col]) / DT


# --- position steps ----------------------------------------------------------------------


@pytest.mark.parametrize("tilt_deg", [45.0, 10.0])
def test_10m_step_is_flown_in_about_the_minimum_time_within_the_limits(tilt_deg):
    lim = default_limits(TILT=math.radians(tilt_deg))
    a_max = min(A_XY, 9.81 * math.tan(math.radians(tilt_deg)))  # 3 m/s^2, or 1.73 at 10 deg
    rows, _ = _fly(make_target(pos=(10.0, 0.0, 0.0), yaw=0.0), 9000, lim=lim)
    t_min = _min_time(10.0, V_XY, a_max, JERK)
    t = _arrival(rows, [R.X, R.Y, R.Z], np.array([10.0, 0.0, 0.0]))
    assert t_min - 2 * DT <= t <= t_min + 0.005 * t_min, (t, t_min)
    speed = np.hypot(rows[:, R.VX], rows[:, R.VY])
    acc = np.hypot(rows[:, R.AX], rows[:, R.AY])
    jerk = np.hypot(_jerk(rows, R.AX), _jerk(rows, R.AY))
    assert speed.max() <= V_XY + 1e-9
    assert acc.max() <= a_max * (1.0 + 1e-12)
    assert acc.max() >= 0.999 * a_max  # the limit is used, not just respected
    assert jerk.max() <= JERK * (1.0 + 1e-9)
    assert rows[:, R.X].max() - 10.0 < 0.05  # the brief's bound ...
    assert rows[:, R.X].max() - 10.0 < 1e-6  # ... and what the law achieves
    # it ends at the target, at rest, exactly
    assert np.abs(rows[-1, [R.X, R.Y, R.Z]] - [10.0, 0.0, 0.0]).max() < 1e-12
    assert np.abs(rows[-1, [R.VX, R.VY, R.AX, R.AY]]).max() < 1e-12


def test_long_step_cruises_at_the_cruise_speed():
    rows, _ = _fly(make_target(pos=(0.0, 30.0, 0.0), yaw=0.0), 9000)
    t_min = _min_time(30.0, V_XY, A_XY, JERK)  # reaches 5 m/s and cruises
    t = _arrival(rows, [R.X, R.Y, R.Z], np.array([0.0, 30.0, 0.0]))
    assert t_min - 2 * DT <= t <= t_min + 0.005 * t_min, (t, t_min)
    assert V_XY - 1e-9 <= rows[:, R.VY].max() <= V_XY + 1e-6


def test_diagonal_step_flies_the_straight_line():
    start = np.array([1.0, 2.0, 3.0])
    goal = np.array([7.0, -6.0, 3.0])
    state = shaping.new_state(*start)
    rows, _ = _fly(make_target(pos=tuple(goal), yaw=0.0), 8000, state=state)
    u = (goal - start)[:2] / np.linalg.norm((goal - start)[:2])
    rel = rows[:, :2] - start[:2]
    cross = rel[:, 0] * u[1] - rel[:, 1] * u[0]
    along = rel @ u
    assert np.abs(cross).max() < 0.01  # the brief's bound; measured ~1e-12
    assert np.abs(cross).max() < 1e-9
    assert along.min() > -1e-12 and along.max() < 10.0 + 1e-6  # no step back, no overshoot
    assert np.hypot(rows[:, R.VX], rows[:, R.VY]).max() <= V_XY + 1e-9
    assert np.hypot(rows[:, R.AX], rows[:, R.AY]).max() <= A_XY * (1.0 + 1e-12)
    assert np.abs(rows[:, R.Z] - 3.0).max() < 1e-12
    assert np.abs(rows[-1, :3] - goal).max() < 1e-12


def test_a_target_turned_90_deg_at_cruise_speed_is_flown_at_full_speed_after_the_turn():
    """A mission corner: cruising north, the target becomes 60 m west. The shares of the
    limits fixed at the turn (cross-track braking took almost all) are planned again once
    the turn is done, so the new leg is flown at the cruise speed, not at a crawl."""
    state = shaping.new_state()
    north = make_target(pos=(300.0, 0.0, 0.0), yaw=0.0)
    rows, _ = _fly(north, 25_000, state=state)  # at cruise
    assert rows[-1, R.VX] == pytest.approx(V_XY, abs=1e-6)
    x0 = rows[-1, R.X]
    west = make_target(pos=(x0, 60.0, 0.0), yaw=0.0)
    rows, _ = _fly(west, 25_000, state=state)
    speed = np.hypot(rows[:, R.VX], rows[:, R.VY])
    assert speed.max() <= V_XY * 1.01
    far = rows[:, R.Y] > 30.0
    assert far.any() and speed[far].max() > V_XY - 0.01  # cruising west
    t_done = _arrival(rows, [R.X, R.Y], np.array([x0, 60.0]))
    assert t_done < 20.0  # (it took minutes when the along-track channel kept its small share)
    accel = np.hypot(rows[:, R.AX], rows[:, R.AY])
    assert accel.max() <= A_XY * 1.01 and np.abs(_jerk(rows, R.AY)).max() <= JERK * 1.05


def test_climb_and_descent_respect_their_own_limits():
    v_up, v_dn = LIMITS[LIM.VEL_UP], LIMITS[LIM.VEL_DN]
    a_up, a_dn = LIMITS[LIM.ACC_UP], LIMITS[LIM.ACC_DN]
    up, _ = _fly(make_target(pos=(0.0, 0.0, 10.0), yaw=0.0), 8000)
    state = shaping.new_state(z=10.0)
    down, _ = _fly(make_target(pos=(0.0, 0.0, 0.0), yaw=0.0), 12000, state=state)
    assert v_up - 1e-6 <= up[:, R.VZ].max() <= v_up + 1e-6  # climbs at 3 m/s
    assert -v_dn - 1e-6 <= down[:, R.VZ].min() <= -v_dn + 1e-6  # descends at 1.5 m/s
    assert up[:, R.VZ].min() >= -1e-6 and down[:, R.VZ].max() <= 1e-6
    for rows in (up, down):
        assert rows[:, R.AZ].max() <= a_up * (1.0 + 1e-12)
        assert rows[:, R.AZ].min() >= -a_dn * (1.0 + 1e-12)
        assert np.abs(_jerk(rows, R.AZ)).max() <= JERK * (1.0 + 1e-9)
    assert up[:, R.Z].max() - 10.0 < 1e-6 and down[:, R.Z].min() > -1e-6
    # both take about their minimum time; the descent is the slower one
    t_up = _arrival(up, [R.Z], np.array([10.0]))
    t_dn = _arrival(down, [R.Z], np.array([0.0]))
    assert t_up == pytest.approx(_min_time(10.0, v_up, min(a_up, a_dn), JERK), rel=0.01)
    assert t_dn > t_up + 2.0
    assert abs(up[-1, R.Z] - 10.0) < 1e-12 and abs(down[-1, R.Z]) < 1e-12


# --- derivatives, velocity mode, yaw -------------------------------------------------------


def _mixed_targets(rng, n_segments, nan_every=0):
    """A list of (ticks, target) with position, velocity, mixed and hold targets."""
    plan = []
    for i in range(n_segments):
        kind = i % 4
        if kind == 0:
            tg = make_target(pos=tuple(rng.uniform(-8.0, 8.0, 3)), yaw=rng.uniform(-4.0, 4.0))
        elif kind == 1:
            tg = make_target(vel=tuple(rng.uniform(-6.0, 6.0, 3)), yaw_rate=rng.uniform(-1.5, 1.5))
        elif kind == 2:  # horizontal position, vertical velocity
            tg = make_target(pos=tuple(rng.uniform(-8.0, 8.0, 3)), yaw_rate=rng.uniform(-1.0, 1.0))
            tg[TG.POS_Z] = 0.0
            tg[TG.VEL_Z] = 1.0
            tg[TG.VZ] = rng.uniform(-2.0, 2.0)
        else:
            tg = make_target(yaw=rng.uniform(-4.0, 4.0))  # no position, no velocity: brake, hold
        plan.append((int(rng.integers(200, 2500)), tg))
    return plan


def _schedule(plan):
    ticks = np.cumsum([n for n, _ in plan])

    def target(k):
        return plan[min(int(np.searchsorted(ticks, k, side="right")), len(plan) - 1)][1]

    return target, int(ticks[-1])


def test_velocity_and_acceleration_are_the_derivatives_of_the_output():
    target, n = _schedule(_mixed_targets(np.random.default_rng(3), 16))
    rows, _ = _fly(target, n)
    # constant jerk j over a tick: (p1 - p0)/h - (v0 + v1)/2 = j h^2 / 12 exactly
    for p, v, a, jmax in ((R.X, R.VX, R.AX, JERK), (R.Y, R.VY, R.AY, JERK), (R.Z, R.VZ, R.AZ, JERK),
                          (R.PSI, R.DPSI, R.DDPSI, YAW_JERK)):
        dp = np.diff(rows[:, p]) / DT
        v_mid = 0.5 * (rows[1:, v] + rows[:-1, v])
        assert np.abs(dp - v_mid).max() <= jmax * DT * DT / 12.0 * 1.001 + 1e-10
        dv = np.diff(rows[:, v]) / DT
        a_mid = 0.5 * (rows[1:, a] + rows[:-1, a])
        assert np.abs(dv - a_mid).max() <= 1e-9
        assert np.abs(np.diff(rows[:, a])).max() <= jmax * DT * (1.0 + 1e-9)  # continuous acceleration


def test_velocity_mode_tracks_the_commanded_velocity_from_the_current_reference():
    state = shaping.new_state(2.0, -1.0, 5.0)
    rows, _ = _fly(make_target(vel=(3.0, 4.0, -1.0), yaw_rate=0.0), 4000, state=state)
    np.testing.assert_allclose(rows[0, :3], [2.0, -1.0, 5.0], atol=1e-6)  # starts where it was
    k = int(2.5 / DT)  # |dv| = 5 m/s at 3 m/s^2, jerk 4 m/s^3: about 2.4 s
    np.testing.assert_allclose(rows[k:, R.VX : R.VZ + 1], np.tile([3.0, 4.0, -1.0], (len(rows) - k, 1)), atol=1e-12)
    assert np.abs(rows[k:, R.AX : R.AZ + 1]).max() < 1e-12
    # the position integrates the velocity
    np.testing.assert_allclose(rows[-1, :3] - rows[k, :3], (len(rows) - 1 - k) * DT * np.array([3.0, 4.0, -1.0]),
                               atol=1e-9)
    assert np.hypot(rows[:, R.AX], rows[:, R.AY]).max() <= A_XY * (1.0 + 1e-12)
    assert np.hypot(rows[:, R.VX], rows[:, R.VY]).max() <= V_XY + 1e-6
    # a velocity beyond the limits is clipped to them (cruise 5 m/s, climb 3 m/s)
    rows, _ = _fly(make_target(vel=(6.0, 8.0, 10.0)), 6000)
    np.testing.assert_allclose(rows[-1, R.VX : R.VZ + 1], [3.0, 4.0, 3.0], atol=1e-12)


def test_yaw_takes_the_short_way_round():
    state = shaping.new_state(psi=math.radians(179.0))
    rows, _ = _fly(make_target(pos=(0.0, 0.0, 0.0), yaw=math.radians(-179.0)), 2000, state=state)
    psi = np.degrees(rows[:, R.PSI])
    assert psi[-1] == pytest.approx(181.0, abs=1e-9)  # +2 deg, output unwrapped
    assert psi.min() >= 179.0 - 1e-9 and psi.max() <= 181.0 + 1e-6
    assert rows[:, R.DPSI].min() >= -1e-6  # (the last ticks' dead-beat: -6e-7 rad/s)


def test_a_180_deg_yaw_respects_the_yaw_rate_and_acceleration_limits():
    rows, _ = _fly(make_target(pos=(0.0, 0.0, 0.0), yaw=math.pi), 7000)
    assert rows[-1, R.PSI] == pytest.approx(math.pi, abs=1e-12)
    assert np.abs(rows[:, R.DPSI]).max() <= YAW_RATE + 1e-9
    assert np.abs(rows[:, R.DPSI]).max() >= YAW_RATE - 1e-9  # cruises at 45 deg/s
    assert np.abs(rows[:, R.DDPSI]).max() <= YAW_ACC * (1.0 + 1e-12)
    assert np.abs(_jerk(rows, R.DDPSI)).max() <= YAW_JERK * (1.0 + 1e-9)
    t = _arrival(rows, [R.PSI], np.array([math.pi]), tol=1e-9)
    assert t == pytest.approx(_min_time(math.pi, YAW_RATE, YAW_ACC, YAW_JERK), abs=3 * DT)  # 5.0 s
    assert rows[:, R.PSI].max() - math.pi < 1e-6


def test_yaw_rate_target_is_integrated_and_clipped():
    rows, _ = _fly(make_target(vel=(0.0, 0.0, 0.0), yaw_rate=0.3), 3000)
    k = 2000
    assert np.abs(rows[k:, R.DPSI] - 0.3).max() < 1e-12
    assert rows[-1, R.PSI] - rows[k, R.PSI] == pytest.approx((len(rows) - 1 - k) * DT * 0.3, abs=1e-12)
    rows, _ = _fly(make_target(yaw_rate=-5.0), 4000)
    assert rows[-1, R.DPSI] == pytest.approx(-YAW_RATE, abs=1e-12)


# --- pass-through, invalid targets, reset ------------------------------------------------


def test_shaping_off_passes_the_target_through_exactly():
    lim = default_limits(SHAPING=0.0)
    rng = np.random.default_rng(11)
    state = shaping.new_state()
    out = np.zeros(N_R)
    for _ in range(50):
        tg = make_target(pos=tuple(rng.normal(0, 30, 3)), vel=tuple(rng.normal(0, 9, 3)),
                         acc=tuple(rng.normal(0, 20, 3)), yaw=rng.normal(0, 9),
                         yaw_rate=rng.normal(0, 9), yaw_acc=rng.normal(0, 9))
        status = shaping.step(state, tg, lim, DT, out)
        assert status == Status.PASS_THROUGH
        assert np.array_equal(out, tg[TG.X : TG.DDPSI + 1])  # R and TG list the same quantities
    assert [m.name for m in TG if m >= TG.X] == [m.name for m in R]
    # a velocity-only target: the position integrates it
    before = out.copy()
    shaping.step(state, make_target(vel=(1.0, 2.0, 3.0), yaw_rate=0.5), lim, DT, out)
    np.testing.assert_allclose(out[:3], before[:3] + DT * np.array([1.0, 2.0, 3.0]), rtol=0, atol=1e-12)
    assert out[R.PSI] == pytest.approx(before[R.PSI] + 0.5 * DT, abs=1e-12)


def test_switching_shaping_on_continues_from_the_last_row():
    state = shaping.new_state()
    tg = make_target(pos=(1.0, 1.0, 1.0), vel=(2.0, 0.0, 0.0), yaw=0.5)
    rows_off, _ = _fly(tg, 5, state=state, lim=default_limits(SHAPING=0.0))
    rows_on, _ = _fly(make_target(pos=(5.0, 1.0, 1.0), yaw=0.5), 5000, state=state)
    assert np.abs(rows_on[0, :3] - rows_off[-1, :3]).max() < 2.0 * 2 * DT  # no jump: it moves on at 2 m/s
    assert np.abs(rows_on[0, R.VX] - 2.0) < A_XY * DT
    np.testing.assert_allclose(rows_on[-1, :3], [5.0, 1.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_invalid_target_values_never_reach_the_output(bad):
    rng = np.random.default_rng(5)
    plan = _mixed_targets(rng, 8)
    target, n = _schedule(plan)
    corrupt_ticks = (set(rng.integers(1, n, 400).tolist()) | set(range(3000, 3400))) - {0}

    def corrupted(k):
        tg = target(k)
        if k in corrupt_ticks:
            tg = tg.copy()
            tg[int(rng.integers(0, len(TG)))] = bad
        return tg

    def held(k):  # the same flight with every bad tick replaced by the last good target
        while k in corrupt_ticks and k > 0:
            k -= 1
        return target(k)

    rows, seen = _fly(corrupted, n)
    ref, _ = _fly(held, n)
    assert np.isfinite(rows).all()
    assert any(s & Status.HELD for s in seen)
    np.testing.assert_array_equal(rows, ref)


def test_invalid_limits_and_dt_never_reach_the_output():
    state = shaping.new_state()
    out = np.zeros(N_R)
    tg = make_target(pos=(3.0, 4.0, 5.0), yaw=1.0)
    for bad in (math.nan, math.inf, 0.0, -1.0):
        lim = np.full(len(LIM), bad)
        lim[LIM.SHAPING] = 1.0
        for _ in range(100):
            shaping.step(state, tg, lim, DT, out)
            assert np.isfinite(out).all()
    before = state.copy()
    for dt in (math.nan, 0.0, -DT):
        assert shaping.step(state, tg, LIMITS, dt, out) & Status.NO_STEP
    np.testing.assert_array_equal(state[: N_R], before[: N_R])
    # absurd but finite targets: no overflow into the output either
    for huge in (1e300, -1e300):
        tg = make_target(pos=(huge, -huge, huge), vel=(huge, huge, huge), yaw=huge)
        for _ in range(100):
            shaping.step(state, tg, LIMITS, DT, out)
            assert np.isfinite(out).all()


def test_reset_starts_at_the_vehicle_and_holds_until_a_target_comes():
    state = np.full(N_SH, 7.0)
    shaping.reset(state, 1.0, 2.0, 3.0, 4.0, 0.0, -1.0, 0.25)
    assert state[SH.X] == 1.0 and state[SH.VX] == 4.0 and state[SH.PSI] == 0.25 and state[SH.AX] == 0.0
    nan_target = np.full(len(TG), math.nan)
    rows, seen = _fly(nan_target, 4000, state=state)
    assert seen == {int(Status.HELD)}
    # it brakes from 4 m/s (and 1 m/s down) within the limits and stops, no target ever given
    assert np.abs(rows[-1, [R.VX, R.VY, R.VZ, R.AX, R.AY, R.AZ, R.DPSI, R.DDPSI]]).max() < 1e-12
    assert rows[0, R.X] > 1.0 and rows[-1, R.X] > 1.0 + 4.0**2 / (2 * A_XY)
    assert np.abs(rows[:, R.AX]).max() <= A_XY * (1.0 + 1e-12)
    assert rows[-1, R.Z] < 3.0 and rows[-1, R.PSI] == 0.25
    # a bad vehicle state cannot poison the shaper either
    shaping.reset(state, math.nan, 1.0, math.inf, 0.0, -math.inf, 0.0, math.nan)
    assert np.isfinite(state).all() and state[SH.X] == 0.0 and state[SH.Y] == 1.0


def test_random_targets_keep_every_limit():
    """Targets changed mid-flight (position, velocity, mixed, hold), from one to the next."""
    target, n = _schedule(_mixed_targets(np.random.default_rng(17), 60))
    rows, _ = _fly(target, n)
    assert np.isfinite(rows).all()
    acc = np.hypot(rows[:, R.AX], rows[:, R.AY])
    jerk = np.hypot(_jerk(rows, R.AX), _jerk(rows, R.AY))
    assert acc.max() <= A_XY * (1.0 + 1e-9)
    assert jerk.max() <= JERK * (1.0 + 1e-9)
    # the speed split between the along- and cross-track channels can pass the cruise speed
    # by a little when a target changes while accelerating sideways near it (documented)
    assert np.hypot(rows[:, R.VX], rows[:, R.VY]).max() <= V_XY * 1.01
    assert LIMITS[LIM.VEL_UP] + 1e-6 >= rows[:, R.VZ].max() and rows[:, R.VZ].min() >= -LIMITS[LIM.VEL_DN] - 1e-6
    assert LIMITS[LIM.ACC_UP] * (1 + 1e-12) >= rows[:, R.AZ].max()
    assert rows[:, R.AZ].min() >= -LIMITS[LIM.ACC_DN] * (1 + 1e-12)
    assert np.abs(rows[:, R.DPSI]).max() <= YAW_RATE + 1e-6
    assert np.abs(rows[:, R.DDPSI]).max() <= YAW_ACC * (1.0 + 1e-12)


# --- one source, two forms -----------------------------------------------------------------


def test_compiled_equals_plain_twin():
    twin = plain("fcu.control.shaping")
    rng = np.random.default_rng(23)
    plan = _mixed_targets(rng, 6)
    bad = plan[2][1].copy()
    bad[TG.X] = math.nan
    plan.insert(3, (50, bad))
    target, n = _schedule(plan)
    n = min(n, 6000)
    lim_on = default_limits()
    lim_off = default_limits(SHAPING=0.0)

    def lim(k):
        return lim_off if 1000 <= k < 1010 else lim_on

    def fly(module):
        state = module.new_state(1.0, -2.0, 3.0, 0.5)
        out = np.zeros(N_R)
        rows = np.empty((n, N_R))
        for k in range(n):
            module.step(state, target(k), lim(k), DT, out)
            rows[k] = out
        return rows, state

    fast, fast_state = fly(shaping)
    slow, slow_state = fly(twin)
    assert np.abs(fast - slow).max() <= 1e-12
    assert np.abs(fast_state - slow_state).max() <= 1e-12
    assert np.ptp(fast[:, R.X]) > 1.0 and np.ptp(fast[:, R.PSI]) > 0.5  # it did fly
