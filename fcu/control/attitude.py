"""Attitude stage: adaptive nonsingular fast terminal sliding-mode control (eqs 30-52).

Per axis h in {phi, theta, psi}, with e = h_d - h and e' = h_d' - h' (eq 21):

    sigma  = e' + alpha e + beta varpi(e)                                (eq 30)
    varpi  = sig(e)^(p/q)              if |e| > rho                      (eq 31)
           = l1 e + l2 sig(e)^2        if |e| <= rho
    l1 = (2 - p/q) rho^(p/q - 1),  l2 = (p/q - 1) rho^(p/q - 2)           (eqs 33-34)
    U_h = J_h [h_d'' - f_h + alpha e' + beta varpi'(e) + nu sigma
               + xi_hat tanh(sigma)]                                     (eqs 49-51)
    xi_hat = a1 + a2 |e| + a3 |e'|^2,   a1' = G1|sigma|,  a2' = G2|e||sigma|,
    a3' = G3 |e'|^2 |sigma|                                              (eq 52)

where f_h is the drift of eq 12 (:func:`sim.dynamics.euler_drift`, fed the controller's
nominal airframe). Choices where the text is ambiguous: the term printed
``beta w~_h(e_h)`` in eqs 38, 41-43, 49-51 is ``beta varpi'(e)`` of eq 36; the branch is
``|e| > rho`` versus ``|e| <= rho`` (the ``s_bar = 0`` case has measure zero), and l1, l2
make varpi and its slope continuous there; eq 52's dot over xi is a typo, xi_hat is
algebraic and only the a_hat are integrated (explicit Euler at the attitude rate).

The adaptive law only ever grows its gains; by default each a_hat is projected onto
[0, A*_MAX] (``ATT_BOUNDED``); adaptation is frozen on an axis whose torque the mixer
could not deliver (anti-windup) and while landed or disarmed (the controller decides).
"""

from __future__ import annotations

import math

from sim.jit import jit_for

kernel = jit_for(globals())


@kernel
def branch_coefficients(p_over_q, rho):
    """Eqs 33-34: l1 and l2 of varpi's branch inside |e| <= rho (constants of the gains,
    which the controller keeps between ticks)."""
    rho_pq = rho**p_over_q
    return (2.0 - p_over_q) * rho_pq / rho, (p_over_q - 1.0) * rho_pq / (rho * rho)


@kernel
def varpi(e, e_dot, p_over_q, rho, l1, l2):
    """Eqs 31 and 36: the switching function and its time derivative (``l1``, ``l2`` from
    :func:`branch_coefficients`)."""
    ae = abs(e)
    if ae > rho:
        mag = ae**p_over_q
        value = mag if e >= 0.0 else -mag
        slope = p_over_q * mag / ae  # p/q |e|^(p/q - 1)
    else:
        value = l1 * e + l2 * e * ae
        slope = l1 + 2.0 * l2 * ae
    return value, slope * e_dot


@kernel
def axis_torque(e, e_dot, ref_acc, drift, inertia, alpha, beta, p_over_q, rho, l1, l2, nu, a1, a2, a3):
    """Eqs 30, 49-51 for one axis: the torque (N m) and the sliding variable sigma."""
    w, w_dot = varpi(e, e_dot, p_over_q, rho, l1, l2)
    sigma = e_dot + alpha * e + beta * w
    xi_hat = a1 + a2 * abs(e) + a3 * e_dot * e_dot
    torque = inertia * (
        ref_acc - drift + alpha * e_dot + beta * w_dot + nu * sigma + xi_hat * math.tanh(sigma)
    )
    return torque, sigma


@kernel
def adapt(a1, a2, a3, e, e_dot, sigma, g1, g2, g3, dt, bounded, a1_max, a2_max, a3_max):
    """Eq 52, one explicit Euler step; with ``bounded`` each gain is projected to [0, max]."""
    s = abs(sigma)
    a1 += dt * g1 * s
    a2 += dt * g2 * abs(e) * s
    a3 += dt * g3 * e_dot * e_dot * s
    if bounded:
        a1 = min(max(a1, 0.0), a1_max)
        a2 = min(max(a2, 0.0), a2_max)
        a3 = min(max(a3, 0.0), a3_max)
    return a1, a2, a3
