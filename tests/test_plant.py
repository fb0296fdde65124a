"""The plant (sim.dynamics): RK4 accuracy, hover, ground contact, rotors, twin, sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sim.jit
from sim.disturbance import NONE, PAPER, Disturbance
from sim.dynamics import initial_state, plant_step, rk4_step, sense, state_derivative, wrap_pi
from sim.state import S, X
from sim.vehicle import Vehicle

V = Vehicle()
VP_ARR = V.to_array()
HOVER = V.hover_omega_rad_s
RIGID = slice(0, 12)

# open-loop rotor speeds: hover plus a different small sinusoid on each rotor
_AMP = (6.0, 4.0, 5.0, 3.0)
_OMEGA = (3.0, 4.0, 5.0, 2.5)
_PHASE = (0.0, 1.0, 2.0, 3.0)


def _rotors(t):
    return tuple(HOVER + a * math.sin(o * t + p) for a, o, p in zip(_AMP, _OMEGA, _PHASE))


T_END = 2.0


@pytest.fixture(scope="module")
def open_loop_flight():
    """(start state, DOP853 reference at T_END, disturbance array)."""
    dp = PAPER.to_array()
    x0 = initial_state(position_m=(0.0, 0.0, 5.0))
    sol = solve_ivp(
        lambda t, y: state_derivative(y, *_rotors(t), VP_ARR, dp, t),
        (0.0, T_END),
        x0[RIGID].copy(),
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
    )
    assert sol.success
    return x0, sol.y[:, -1], dp


def _rk4_flight(x0, dp, h):
    x = x0.copy()
    work = np.zeros(12)
    z_min = math.inf
    for k in range(round(T_END / h)):
        t = k * h
        rk4_step(x, t, h, _rotors(t), _rotors(t + 0.5 * h), _rotors(t + h), VP_ARR, dp, work)
        z_min = min(z_min, x[X.PZ])
    return x, z_min


def test_rk4_matches_dop853_reference(open_loop_flight):
    x0, ref, dp = open_loop_flight
    x, z_min = _rk4_flight(x0, dp, 1e-3)
    assert z_min > 1.0  # no ground anywhere near
    # all three attitude angles really moved
    assert min(abs(x[X.PHI]), abs(x[X.THETA]), abs(x[X.PSI])) > 0.05
    err = np.max(np.abs(x[RIGID] - ref))
    # measured about 6e-12 (the reference itself is good to a few 1e-12)
    assert err < 2e-11, err
    assert np.all(x[X.W1 :] == x0[X.W1 :])  # rk4_step leaves rotors and RNG alone


def test_rk4_error_is_fourth_order(open_loop_flight):
    """Halving h divides the error by about 16. At h = 1e-3 the RK4 error (a few 1e-12)
    is already at the reference's own accuracy, so the order is shown at larger h."""
    x0, ref, dp = open_loop_flight
    errors = [np.max(np.abs(_rk4_flight(x0, dp, h)[0][RIGID] - ref)) for h in (1e-2, 5e-3, 2.5e-3)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(13.0 < r < 19.0 for r in ratios), (errors, ratios)


def test_hover_is_an_equilibrium():
    x = initial_state(position_m=(1.0, -2.0, 3.0), attitude_rad=(0.0, 0.0, 0.7))
    w = V.hover_omega_rad_s
    assert 4.0 * V.thrust_coeff_n_s2 * w * w == pytest.approx(V.mass_kg * V.gravity_m_s2, rel=1e-14)
    xdot = np.array(state_derivative(x, w, w, w, w, VP_ARR, NONE.to_array(), 0.0))
    assert xdot.shape == (12,)
    assert np.max(np.abs(xdot)) < 1e-12, xdot
    # a little more thrust and it climbs
    xdot = state_derivative(x, w * 1.01, w * 1.01, w * 1.01, w * 1.01, VP_ARR, NONE.to_array(), 0.0)
    assert xdot[X.VZ] > 0.1


def _steps(x, vp, dp, w_cmd, n, h=1e-3, t0=0.0, check=None):
    work = np.zeros(12)
    cmd = np.array(w_cmd, dtype=float)
    for k in range(n):
        plant_step(x, t0 + k * h, h, cmd, vp, dp, work)
        if check is not None:
            check(x)
    return x


def _assert_resting(x):
    assert x[X.PZ] == 0.0
    assert x[X.PHI] == 0.0 and x[X.THETA] == 0.0
    for i in (X.DPHI, X.DTHETA, X.DPSI, X.VX, X.VY, X.VZ):
        assert x[i] == 0.0


def test_on_the_ground_below_hover_it_stays_put():
    x = initial_state(attitude_rad=(0.0, 0.0, 0.4), rotor_rad_s=0.9 * HOVER)
    w = 0.9 * HOVER
    _steps(x, VP_ARR, PAPER.to_array(), (w, w * 0.95, w, w * 0.97), 3000, check=_assert_resting)
    assert x[X.PSI] == 0.4
    assert x[X.PX] == 0.0 and x[X.PY] == 0.0


def test_dropped_vehicle_ends_resting_on_the_ground():
    x = initial_state(position_m=(0.3, 0.2, 0.5))
    trace = []
    _steps(x, VP_ARR, PAPER.to_array(), (0.0, 0.0, 0.0, 0.0), 1000, check=lambda s: trace.append(s[:12].copy()))
    z = [s[X.PZ] for s in trace]
    assert min(z) >= 0.0  # never below the ground
    assert z[100] > 0.0  # it did fall (a 0.5 m drop takes about 0.32 s)
    landed = next(k for k, v in enumerate(z) if v == 0.0)
    assert 300 <= landed <= 330
    # tumbling a little on the way down (the paper's 1.5 rad/s^2), level once down
    assert abs(trace[landed - 1][X.PHI]) > 1e-3
    for s in trace[landed:]:
        _assert_resting(s)
        assert s[X.PX] == trace[landed][X.PX] and s[X.PY] == trace[landed][X.PY]  # no sliding
    # the 0.01 m/s^2 horizontal disturbance moved it by under a millimetre
    assert abs(x[X.PX] - 0.3) < 1e-3 and abs(x[X.PY] - 0.2) < 1e-3


def test_above_hover_it_lifts_off():
    x = initial_state(rotor_rad_s=1.1 * HOVER)
    w = 1.1 * HOVER
    _steps(x, VP_ARR, PAPER.to_array(), (w, w, w, w), 500)
    # thrust 1.21 m g: about 0.21 g upwards, 0.26 m after 0.5 s
    assert x[X.PZ] == pytest.approx(0.5 * 0.21 * V.gravity_m_s2 * 0.5**2, rel=0.05)
    assert x[X.VZ] > 0.9


LIMITED = Vehicle().with_rotor_limits(1.8, 0.15)


def test_rotor_command_is_clipped_to_the_limits():
    vp = LIMITED.to_array()
    x = initial_state(position_m=(0.0, 0.0, 10.0), rotor_rad_s=HOVER)
    plant_step(x, 0.0, 1e-3, np.array([5000.0, math.nan, -50.0, 700.0]), vp, NONE.to_array(), np.zeros(12))
    assert x[X.W1] == LIMITED.omega_max_rad_s
    assert x[X.W2] == LIMITED.omega_min_rad_s
    assert x[X.W3] == LIMITED.omega_min_rad_s
    assert x[X.W4] == 700.0
    assert np.all(np.isfinite(x))
    # the rigid body saw the clipped speeds
    y = initial_state(position_m=(0.0, 0.0, 10.0))
    clipped = (LIMITED.omega_max_rad_s, LIMITED.omega_min_rad_s, LIMITED.omega_min_rad_s, 700.0)
    rk4_step(y, 0.0, 1e-3, clipped, clipped, clipped, vp, NONE.to_array(), np.zeros(12))
    np.testing.assert_array_equal(x[RIGID], y[RIGID])


def test_motor_lag_is_the_exact_exponential():
    tau, h = 0.04, 1e-3
    veh = Vehicle(motor_tau_s=tau, omega_min_rad_s=50.0, omega_max_rad_s=1200.0)
    vp = veh.to_array()
    w0 = np.array([300.0, 600.0, 900.0, 1000.0])
    cmd = np.array([700.0, 600.0, 5000.0, math.nan])
    target = np.array([700.0, 600.0, 1200.0, 50.0])  # clipped command
    x = initial_state(position_m=(0.0, 0.0, 10.0))
    x[X.W1 : X.W4 + 1] = w0
    y = x.copy()
    plant_step(x, 0.0, h, cmd, vp, NONE.to_array(), np.zeros(12))
    expected = target + (w0 - target) * math.exp(-h / tau)
    np.testing.assert_allclose(x[X.W1 : X.W4 + 1], expected, rtol=1e-13, atol=0.0)
    assert x[X.W2] == 600.0
    # and the RK4 stages saw the lagged speeds at t, t + h/2, t + h
    half = tuple(target + (w0 - target) * math.exp(-0.5 * h / tau))
    rk4_step(y, 0.0, h, tuple(w0), half, tuple(expected), vp, NONE.to_array(), np.zeros(12))
    np.testing.assert_allclose(x[RIGID], y[RIGID], rtol=1e-14, atol=1e-15)
    # many steps: the same exponential
    for k in range(1, 200):
        plant_step(x, k * h, h, cmd, vp, NONE.to_array(), np.zeros(12))
    np.testing.assert_allclose(x[X.W1 : X.W4 + 1], target + (w0 - target) * math.exp(-200 * h / tau), rtol=1e-11)


def test_plain_twin_equals_compiled_plant():
    twin = sim.jit.plain("sim.dynamics")
    assert twin.plant_step is not plant_step
    assert not hasattr(twin.plant_step, "py_func")  # really plain Python
    assert hasattr(plant_step, "py_func")  # really compiled
    rng = np.random.default_rng(7)
    veh = Vehicle(motor_tau_s=0.02, omega_min_rad_s=90.0, omega_max_rad_s=1150.0)
    vp = veh.to_array()
    for k in range(8):
        dist = (PAPER, Disturbance(kind="gusts", wind_m_s=(2.0, -1.0, 0.0), seed=k))[k % 2].to_array()
        x = initial_state(
            position_m=rng.uniform(-3.0, 3.0, 3) + np.array([0.0, 0.0, 5.0]) if k < 6 else (0.0, 0.0, 0.0),
            attitude_rad=rng.uniform(-0.5, 0.5, 3),
            velocity_m_s=rng.uniform(-2.0, 2.0, 3) if k < 6 else (0.0, 0.0, -0.1),
            rates_rad_s=rng.uniform(-2.0, 2.0, 3),
            rotor_rad_s=HOVER,
        )
        cmd = HOVER * rng.uniform(0.5, 1.9, 4)
        a, b = x.copy(), x.copy()
        t = float(rng.uniform(0.0, 10.0))
        for j in range(5):
            plant_step(a, t + j * 1e-3, 1e-3, cmd, vp, dist, np.zeros(12))
            twin.plant_step(b, t + j * 1e-3, 1e-3, cmd, vp, dist, np.zeros(12))
        assert not np.array_equal(a, x)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


NOISY = Vehicle(noise_pos_m=0.05, noise_vel_m_s=0.2, noise_att_rad=0.01, noise_rate_rad_s=0.03)
_SIGMA = np.array([0.01, 0.03, 0.01, 0.03, 0.01, 0.03, 0.05, 0.2, 0.05, 0.2, 0.05, 0.2])


def test_sense_noise_is_deterministic_for_a_given_generator_state():
    vp = NOISY.to_array()
    x = initial_state(position_m=(1.0, 2.0, 3.0), attitude_rad=(0.1, -0.1, 0.3), noise_seed=42)
    a, b = x.copy(), x.copy()
    sa, sb = np.zeros(12), np.zeros(12)
    sense(a, vp, sa)
    sense(b, vp, sb)
    np.testing.assert_array_equal(sa, sb)
    assert a[X.RNG] == b[X.RNG] != x[X.RNG]  # the generator advanced, the same way
    assert not np.array_equal(sa, x[RIGID])  # there is noise
    sense(a, vp, sb)
    assert not np.array_equal(sa, sb)  # the next draw differs
    other = initial_state(position_m=(1.0, 2.0, 3.0), attitude_rad=(0.1, -0.1, 0.3), noise_seed=43)
    so = np.zeros(12)
    sense(other, vp, so)
    assert not np.array_equal(sa, so)  # another seed, another sequence


def test_sense_noise_has_the_declared_std():
    vp = NOISY.to_array()
    x = initial_state(position_m=(1.0, 2.0, 3.0), attitude_rad=(0.1, -0.1, 0.3), noise_seed=3)
    truth = x[RIGID].copy()
    n = 20000
    draws = np.empty((n, 12))
    sample = np.zeros(12)
    for k in range(n):
        sense(x, vp, sample)
        draws[k] = sample
    dev = draws - truth
    std = dev.std(axis=0)
    # the standard error of a sample std is sigma / sqrt(2 n), 0.5% here
    np.testing.assert_allclose(std, _SIGMA, rtol=0.03)
    assert np.all(np.abs(dev.mean(axis=0)) < 4.0 * _SIGMA / math.sqrt(n))
    # different channels are not the same draw
    assert abs(np.corrcoef(dev[:, 0], dev[:, 6])[0, 1]) < 0.05


@pytest.mark.parametrize("psi", [0.3, 7.0, -7.0, math.pi, -math.pi, 3.0 * math.pi, -2.5 * math.pi, 100.0])
def test_sense_without_noise_is_the_state_with_psi_wrapped(psi):
    x = initial_state(
        position_m=(1.0, 2.0, 3.0),
        attitude_rad=(0.1, -0.2, psi),
        velocity_m_s=(0.4, 0.5, 0.6),
        rates_rad_s=(0.7, 0.8, 0.9),
        rotor_rad_s=500.0,
    )
    before = x.copy()
    sample = np.full(12, np.nan)
    sense(x, VP_ARR, sample)
    expected = x[RIGID].copy()
    assert -math.pi < sample[S.PSI] <= math.pi
    assert math.isclose(math.cos(sample[S.PSI]), math.cos(psi), abs_tol=1e-12)
    assert math.isclose(math.sin(sample[S.PSI]), math.sin(psi), abs_tol=1e-12)
    assert sample[S.PSI] == wrap_pi(psi)
    expected[X.PSI] = sample[S.PSI]
    np.testing.assert_array_equal(sample, expected)
    np.testing.assert_array_equal(x, before)  # the generator is not touched without noise
