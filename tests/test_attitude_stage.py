"""Attitude stage (fcu.control.attitude): varpi (eqs 31-36), axis_torque (eq 49), adapt (eq 52)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcu.control import attitude
from fcu.control.attitude import adapt, branch_coefficients


def varpi(e, e_dot, pq, rho):
    """Eqs 31 and 36 with eqs 33-34's constants, as the controller computes them."""
    return attitude.varpi(e, e_dot, pq, rho, *branch_coefficients(pq, rho))


def axis_torque(e, e_dot, ref_acc, drift, inertia, alpha, beta, pq, rho, nu, a1, a2, a3):
    """Eq 49 with eqs 33-34's constants, as the controller computes them."""
    return attitude.axis_torque(e, e_dot, ref_acc, drift, inertia, alpha, beta, pq, rho,
                                *branch_coefficients(pq, rho), nu, a1, a2, a3)

#: (p, q, rho): Table 2's values first, then other odd p < q and thresholds
CASES = [(3, 5, 0.05), (1, 3, 0.05), (3, 7, 0.1), (5, 7, 0.01), (7, 9, 0.3), (1, 5, 0.5), (5, 9, 1e-3)]


@pytest.mark.parametrize(("p", "q", "rho"), CASES)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_varpi_and_its_slope_are_continuous_at_rho(p, q, rho, sign):
    pq = p / q
    inside = sign * rho * (1.0 - 1e-9)
    outside = sign * rho * (1.0 + 1e-9)
    v_in, slope_in = varpi(inside, 1.0, pq, rho)
    v_out, slope_out = varpi(outside, 1.0, pq, rho)
    # the two points lie 2e-9 rho apart: the value moves by about 2e-9 pq rho^pq, the
    # slope by about 2e-9 rho^(pq-1); a jump of either would be of order rho^pq, rho^(pq-1)
    assert abs(v_out - v_in) <= 1e-8 * rho**pq
    assert abs(slope_out - slope_in) <= 1e-7 * rho ** (pq - 1.0)
    # and both equal the terminal branch sig(e)^(p/q) there
    assert v_in == pytest.approx(sign * rho**pq, rel=1e-8)
    assert slope_in == pytest.approx(pq * rho ** (pq - 1.0), rel=1e-7)


@pytest.mark.parametrize(("p", "q", "rho"), CASES)
def test_varpi_branches_match_eq31(p, q, rho):
    pq = p / q
    l1 = (2.0 - pq) * rho ** (pq - 1.0)
    l2 = (pq - 1.0) * rho ** (pq - 2.0)
    for e in (0.3 * rho, -0.7 * rho, 0.0):
        assert varpi(e, 0.0, pq, rho)[0] == pytest.approx(l1 * e + l2 * e * abs(e), rel=1e-12, abs=1e-300)
    for e in (1.5 * rho, -4.0 * rho):
        assert varpi(e, 0.0, pq, rho)[0] == pytest.approx(math.copysign(abs(e) ** pq, e), rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-3.0, 3.0, allow_nan=False),
    st.floats(-10.0, 10.0, allow_nan=False),
    st.sampled_from(CASES),
)
def test_varpi_is_odd(e, e_dot, case):
    p, q, rho = case
    pq = p / q
    v, dv = varpi(e, e_dot, pq, rho)
    v_neg, dv_neg = varpi(-e, -e_dot, pq, rho)
    assert v_neg == -v
    assert dv_neg == -dv  # d/dt varpi(-e(t)) = -d/dt varpi(e(t))
    assert varpi(-e, e_dot, pq, rho)[1] == dv  # the slope is even


@pytest.mark.parametrize(("p", "q", "rho"), CASES)
@pytest.mark.parametrize("frac", [0.2, 0.6, -0.9, 1.7, -3.0, 25.0])
@pytest.mark.parametrize("e_dot", [0.8, -2.5])
def test_varpi_derivative_matches_finite_difference(p, q, rho, frac, e_dot):
    """The second value of varpi is d/dt varpi(e(t)) along e(t) = e0 + e_dot t."""
    pq = p / q
    e0 = frac * rho
    dt = 1e-6 * rho / abs(e_dot)
    ahead = varpi(e0 + e_dot * dt, e_dot, pq, rho)[0]
    behind = varpi(e0 - e_dot * dt, e_dot, pq, rho)[0]
    fd = (ahead - behind) / (2.0 * dt)
    got = varpi(e0, e_dot, pq, rho)[1]
    assert got == pytest.approx(fd, rel=1e-6)
    assert got != 0.0


adapt_inputs = st.tuples(
    st.floats(-5.0, 80.0),  # a1, a2, a3 (a negative start is projected back to 0)
    st.floats(-5.0, 80.0),
    st.floats(-5.0, 80.0),
    st.floats(-2.0, 2.0),  # e
    st.floats(-20.0, 20.0),  # e_dot
    st.floats(-50.0, 50.0),  # sigma
    st.floats(0.0, 100.0),  # Gamma 1..3
    st.floats(0.0, 100.0),
    st.floats(0.0, 100.0),
    st.floats(0.0, 0.01),  # dt
    st.floats(0.0, 60.0),  # maxima
    st.floats(0.0, 60.0),
    st.floats(0.0, 60.0),
)


@settings(max_examples=300, deadline=None)
@given(adapt_inputs)
def test_bounded_adaptation_stays_in_its_box(args):
    a1, a2, a3, e, e_dot, sigma, g1, g2, g3, dt, m1, m2, m3 = args
    out = adapt(a1, a2, a3, e, e_dot, sigma, g1, g2, g3, dt, True, m1, m2, m3)
    for a, a0, m, inc in zip(
        out,
        (a1, a2, a3),
        (m1, m2, m3),
        (dt * g1 * abs(sigma), dt * g2 * abs(e) * abs(sigma), dt * g3 * e_dot**2 * abs(sigma)),
    ):
        assert 0.0 <= a <= m
        # the projection of the unbounded step onto [0, max]
        assert a == pytest.approx(min(max(a0 + inc, 0.0), m), rel=1e-12, abs=1e-12)


def test_bounded_adaptation_saturates_at_the_maxima_over_many_steps():
    a = (0.0, 0.0, 0.0)
    for _ in range(5000):
        a = adapt(*a, 0.5, -3.0, 4.0, 100.0, 100.0, 100.0, 1e-3, True, 20.0, 50.0, 50.0)
        assert all(0.0 <= v <= m for v, m in zip(a, (20.0, 50.0, 50.0)))
    assert a == (20.0, 50.0, 50.0)


@settings(max_examples=300, deadline=None)
@given(adapt_inputs)
def test_unbounded_adaptation_follows_eq52(args):
    a1, a2, a3, e, e_dot, sigma, g1, g2, g3, dt, m1, m2, m3 = args
    out = adapt(a1, a2, a3, e, e_dot, sigma, g1, g2, g3, dt, False, m1, m2, m3)
    # eq 52: a1' = G1 |sigma|, a2' = G2 |e| |sigma|, a3' = G3 |e'|^2 |sigma| (one Euler step)
    expected = (
        a1 + dt * g1 * abs(sigma),
        a2 + dt * g2 * abs(e) * abs(sigma),
        a3 + dt * g3 * abs(e_dot) ** 2 * abs(sigma),
    )
    for got, want, start in zip(out, expected, (a1, a2, a3)):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert got >= start  # the law only grows


def test_unbounded_adaptation_ignores_the_maxima():
    out = adapt(20.0, 50.0, 50.0, 0.5, 2.0, 3.0, 0.1, 0.1, 1e-5, 1e-3, False, 20.0, 50.0, 50.0)
    assert out[0] == pytest.approx(20.0 + 1e-3 * 0.1 * 3.0, rel=1e-15)
    assert out[1] == pytest.approx(50.0 + 1e-3 * 0.1 * 0.5 * 3.0, rel=1e-15)
    assert out[2] == pytest.approx(50.0 + 1e-3 * 1e-5 * 4.0 * 3.0, rel=1e-15)
    assert all(got > m for got, m in zip(out, (20.0, 50.0, 50.0)))


# Table 2, roll axis
ALPHA, BETA, PQ, RHO, NU = 20.222, 3.9755, 3.0 / 5.0, 0.05, 3.0
JX = 0.00485


@pytest.mark.parametrize(
    ("e", "e_dot"),
    [(0.1, -0.2), (-0.3, 0.7), (0.02, 0.4), (-0.01, -1.3), (0.0, 0.25)],
)
def test_axis_torque_is_eq49(e, e_dot):
    ref_acc, drift = 0.5, -0.3
    a1, a2, a3 = 1.2, 2.5, 0.7
    # eq 31 / 36 written out
    if abs(e) > RHO:
        w = math.copysign(abs(e) ** 0.6, e)
        w_dot = 0.6 * abs(e) ** -0.4 * e_dot
    else:
        l1 = 1.4 * RHO**-0.4
        l2 = -0.4 * RHO**-1.4
        w = l1 * e + l2 * e * abs(e)
        w_dot = (l1 + 2.0 * l2 * abs(e)) * e_dot
    sigma = e_dot + ALPHA * e + BETA * w  # eq 30
    xi_hat = a1 + a2 * abs(e) + a3 * e_dot**2
    torque = JX * (ref_acc - drift + ALPHA * e_dot + BETA * w_dot + NU * sigma + xi_hat * math.tanh(sigma))

    got_torque, got_sigma = axis_torque(e, e_dot, ref_acc, drift, JX, ALPHA, BETA, PQ, RHO, NU, a1, a2, a3)
    assert got_sigma == pytest.approx(sigma, rel=1e-12, abs=1e-15)
    assert got_torque == pytest.approx(torque, rel=1e-12)


def test_axis_torque_hand_value():
    """One case worked by hand: e = 0, e' = 0, so sigma = 0 and only J (h_d'' - f) remains;
    then e = 0.2 (terminal branch) with all adaptive gains zero."""
    torque, sigma = axis_torque(0.0, 0.0, 2.0, 0.5, 0.01, ALPHA, BETA, PQ, RHO, NU, 1.0, 1.0, 1.0)
    assert sigma == 0.0
    assert torque == pytest.approx(0.01 * 1.5, rel=1e-15)
    # e = 0.2, e' = 0: varpi = 0.2^0.6 = 0.380731..., sigma = 20.222*0.2 + 3.9755*0.380731
    torque, sigma = axis_torque(0.2, 0.0, 0.0, 0.0, 1.0, ALPHA, BETA, PQ, RHO, NU, 0.0, 0.0, 0.0)
    assert sigma == pytest.approx(4.0444 + 3.9755 * 0.38073078774317, rel=1e-9)
    assert torque == pytest.approx(NU * sigma, rel=1e-12)
