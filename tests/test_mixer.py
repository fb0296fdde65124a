"""Mixer (fcu.control.mixer): the inverse of eq 9 and the desaturation order."""

from __future__ import annotations

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st

from fcu.control.mixer import inverse, mix
from sim.dynamics import wrench_from_squares
from sim.vehicle import Vehicle

V = Vehicle()
B = V.thrust_coeff_n_s2
D = V.drag_coeff_n_m_s2
L = V.arm_m
HOVER = V.hover_omega_rad_s  # about 648 rad/s
LIMITED = V.with_rotor_limits(1.8, 0.15)
W_MIN = LIMITED.omega_min_rad_s
W_MAX = LIMITED.omega_max_rad_s
S_MIN = W_MIN * W_MIN
S_MAX = W_MAX * W_MAX
RP = 1.0 / (2.0 * B * L)  # omega^2 per N m of roll or pitch torque

thrust = st.floats(0.0, 30.0, allow_nan=False)
torque = st.floats(-1.0, 1.0, allow_nan=False)
yaw_torque = st.floats(-0.3, 0.3, allow_nan=False)


def _close(got, want, rel=1e-9, abs_tol=1e-12):
    return math.isclose(got, want, rel_tol=rel, abs_tol=abs_tol)


def test_limits_are_the_intended_multiples_of_hover():
    assert 640.0 < HOVER < 656.0
    assert math.isclose(W_MIN, 0.15 * HOVER, rel_tol=1e-6)
    assert math.isclose(W_MAX, 1.8 * HOVER, rel_tol=1e-6)


@settings(max_examples=400, deadline=None)
@given(thrust, torque, torque, yaw_torque)
def test_inverse_then_eq9_returns_the_wrench(u1, u_phi, u_theta, u_psi):
    s = inverse(u1, u_phi, u_theta, u_psi, B, D, L)
    back = wrench_from_squares(*s, B, D, L)
    for got, want in zip(back, (u1, u_phi, u_theta, u_psi)):
        assert _close(got, want), (back, (u1, u_phi, u_theta, u_psi))


@settings(max_examples=400, deadline=None)
@given(st.tuples(*[st.floats(1.0, 2.5e6, allow_nan=False)] * 4))
# A wrench every rotor can deliver, with no limits at all: rotor 2 needs its yaw share
# to stay at s2 >= 0 (roll/pitch alone would put it at a negative omega^2).
@example((1.0e5, 1.0e5, 1.0e5, 1.0e6))
def test_mix_without_limits_returns_a_feasible_wrench_unchanged(squares):
    """Any wrench whose inverse has all s_i >= 0 is delivered as commanded.

    The wrench is generated as the forward map (eq 9) of non-negative squared speeds,
    which is exactly the set of wrenches with a non-negative inverse.
    """
    wrench = wrench_from_squares(*squares, B, D, L)
    assert min(inverse(*wrench, B, D, L)) >= -1e-3  # the premise (rounding aside)
    out = mix(*wrench, B, D, L, 0.0, math.inf)
    achieved = (out.u1_n, out.u_phi_nm, out.u_theta_nm, out.u_psi_nm)
    for got, want in zip(achieved, wrench):
        assert _close(got, want, abs_tol=1e-9), (achieved, wrench)
    assert out.yaw_scale == 1.0
    assert out.rp_scale == 1.0
    assert not out.collective_shifted
    for w, s in zip(out[:4], squares):
        assert math.isclose(w * w, s, rel_tol=1e-9, abs_tol=1e-3)


def test_mix_with_limits_returns_a_feasible_wrench_unchanged():
    """The same with the rotor limits on: every s_i of the inverse lies inside
    [s_min, s_max], so nothing needs to be cut or shifted."""
    squares = (S_MIN * 1.1, S_MIN * 1.1, S_MIN * 1.1, S_MIN * 1.1 + 0.8e6)
    assert max(squares) < S_MAX
    wrench = wrench_from_squares(*squares, B, D, L)
    out = mix(*wrench, B, D, L, W_MIN, W_MAX)
    achieved = (out.u1_n, out.u_phi_nm, out.u_theta_nm, out.u_psi_nm)
    for got, want in zip(achieved, wrench):
        assert _close(got, want, abs_tol=1e-9), (achieved, wrench)
    assert not out.collective_shifted
    assert out.yaw_scale == 1.0


@settings(max_examples=600, deadline=None)
# thrust up to 16 N (the limits allow about 15.9 N): roughly 10% of the draws have a
# roll/pitch demand that does not fit, 30% fit with the commanded collective
@given(st.floats(0.0, 16.0, allow_nan=False), torque, torque, yaw_torque)
def test_desaturation_order(u1, u_phi, u_theta, u_psi):
    out = mix(u1, u_phi, u_theta, u_psi, B, D, L, W_MIN, W_MAX)
    speeds = out[:4]
    for w in speeds:
        assert W_MIN * (1.0 - 1e-12) <= w <= W_MAX * (1.0 + 1e-12), speeds
    squares = [w * w for w in speeds]
    room = S_MAX - S_MIN
    tol_s = 1e-9 * S_MAX  # omega^2 rounding

    # roll/pitch part of the inverse, computed here independently of the mixer
    r = (-u_theta * RP, u_phi * RP, u_theta * RP, -u_phi * RP)
    spread = max(r) - min(r)
    c = u1 / (4.0 * B)
    rp_fits = spread <= room * (1.0 - 1e-9)
    rp_does_not_fit = spread > room * (1.0 + 1e-9)
    collective_fits = c + min(r) >= S_MIN + tol_s and c + max(r) <= S_MAX - tol_s

    if rp_fits:
        assert out.rp_scale == 1.0
        assert _close(out.u_phi_nm, u_phi, abs_tol=1e-9)
        assert _close(out.u_theta_nm, u_theta, abs_tol=1e-9)
        if out.collective_shifted:
            # only as far as needed: to the nearest collective roll/pitch leave room for
            c_expected = min(max(c, S_MIN - min(r)), S_MAX - max(r))
            assert _close(out.u1_n, 4.0 * B * c_expected, rel=1e-9, abs_tol=1e-9)
        else:
            assert _close(out.u1_n, u1, abs_tol=1e-9)
        if collective_fits:
            assert not out.collective_shifted
            assert _close(out.u1_n, u1, abs_tol=1e-9)
        # yaw: cut, never reversed or amplified, and cut only when a rotor hits a limit
        assert 0.0 <= out.yaw_scale <= 1.0
        assert math.copysign(1.0, u_psi) * out.u_psi_nm >= -1e-12  # same sign (or zero)
        assert abs(out.u_psi_nm) <= abs(u_psi) * (1.0 + 1e-9) + 1e-12
        if out.yaw_scale < 1.0:
            at_limit = [s <= S_MIN + tol_s or s >= S_MAX - tol_s for s in squares]
            assert any(at_limit), (squares, S_MIN, S_MAX)
    elif rp_does_not_fit:
        assert out.yaw_scale == 0.0
        assert 0.0 < out.rp_scale < 1.0
        assert math.isclose(out.rp_scale, room / spread, rel_tol=1e-9)
        # direction kept: achieved (U_phi, U_theta) = rp_scale * commanded
        assert _close(out.u_phi_nm, out.rp_scale * u_phi, abs_tol=1e-9)
        assert _close(out.u_theta_nm, out.rp_scale * u_theta, abs_tol=1e-9)
        cross = out.u_phi_nm * u_theta - out.u_theta_nm * u_phi
        assert abs(cross) <= 1e-9
        assert out.u_phi_nm * u_phi + out.u_theta_nm * u_theta > 0.0
        assert abs(out.u_psi_nm) <= 1e-9
        # roll/pitch use the whole range, no more
        assert math.isclose(min(squares), S_MIN, rel_tol=1e-9, abs_tol=tol_s)
        assert math.isclose(max(squares), S_MAX, rel_tol=1e-9, abs_tol=tol_s)


def test_yaw_is_cut_before_thrust():
    u1 = V.mass_kg * V.gravity_m_s2  # hover thrust, about 4.9 N
    u_phi, u_theta, u_psi = 0.05, -0.03, 0.3  # 0.3 N m of yaw is far beyond the limits
    s_free = inverse(u1, u_phi, u_theta, u_psi, B, D, L)
    assert min(s_free) < S_MIN or max(s_free) > S_MAX  # it really saturates
    out = mix(u1, u_phi, u_theta, u_psi, B, D, L, W_MIN, W_MAX)
    assert not out.collective_shifted
    assert out.rp_scale == 1.0
    assert math.isclose(out.u1_n, u1, rel_tol=1e-12)
    assert math.isclose(out.u_phi_nm, u_phi, rel_tol=1e-9)
    assert math.isclose(out.u_theta_nm, u_theta, rel_tol=1e-9)
    assert 0.0 < out.yaw_scale < 1.0
    assert 0.0 < out.u_psi_nm < u_psi
    assert math.isclose(out.u_psi_nm, out.yaw_scale * u_psi, rel_tol=1e-9)
    for w in out[:4]:
        assert W_MIN * (1.0 - 1e-12) <= w <= W_MAX * (1.0 + 1e-12)
