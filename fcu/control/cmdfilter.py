"""Command filter: a second-order low-pass on phi_d and theta_d (the paper is silent).

The attitude law (eqs 49-51) needs phi_d', phi_d'', theta_d', theta_d'', which the paper
never defines; taking them as zero costs much x/y accuracy. The filter

    c'' = wn^2 (u - c) - 2 zeta wn c'

(wn = 20 rad/s, zeta = 0.7 by default, started at the measured attitude) gives a
command c with exact first and second derivatives for the attitude loop to track.
It is stepped by semi-implicit Euler at the attitude rate (stable for wn dt < 2).
"""

from __future__ import annotations

from sim.jit import jit_for

kernel = jit_for(globals())


@kernel
def filter_step(c, c_dot, u, wn, zeta, dt):
    """One step towards input ``u``; returns the new (c, c', c'')."""
    acc = wn * wn * (u - c) - 2.0 * zeta * wn * c_dot
    c_dot = c_dot + dt * acc
    c = c + dt * c_dot
    acc = wn * wn * (u - c) - 2.0 * zeta * wn * c_dot
    return c, c_dot, acc
