"""The four laws the paper compares its BSMC-ANFTSMC with: backstepping (BS, refs [9, 30,
31]), integral sliding mode (ISMC, [28, 29]), second-order sliding mode (2-SMC, [26]) and
global fast terminal sliding mode (GFTSMC, [27]); ``CTL_TYPE`` 2 to 5.

Each is one scalar law, applied per axis in both loops behind one signature. For an axis
with the model ``y'' = f + u`` (u an acceleration; the attitude's ``f`` is the drift of
eq 12, the position's is 0 as in the paper's BSMC) and the errors ``e = y_d - y``,
``e' = y_d' - y'``, a law returns the acceleration demand ``u`` and the rate of its one
state; the controller integrates the state where the demand was delivered (the position
loop where the tilt limit did not cut it, the attitude loop on the axes the mixer
delivered: the anti-windup freeze the ANFTSMC's adaptation has) and resets it at arming
and on the ground. The attitude loop multiplies ``u`` by the controller's inertia to get
the torque; the position loop adds g on z and hands ``(u_x, u_y, u_z + g)`` to the shared
safety layer and decoupling (eqs 15-17). docs/controller.md derives each law and says
which choices are ours.

Gains come per group of axes, ``XY`` (x and y), ``Z``, ``RP`` (roll and pitch) and
``YAW``, under a prefix per law (``BS_``, ``ISM_``, ``SM2_``, ``GFT_``): the offsets
within a group are those of :data:`fcu.control.params.LAW_FIELDS`.
"""

from __future__ import annotations

from sim.jit import jit_for

from .params import LAW_BASES, P

kernel = jit_for(globals())

#: ``CTL_TYPE`` of each law here (the controller's table holds the names)
CTL_BS = 2
CTL_ISMC = 3
CTL_2SMC = 4
CTL_GFTSMC = 5

_BS_XY, _BS_Z, _BS_RP, _BS_YAW = LAW_BASES["BS"]
_ISM_XY, _ISM_Z, _ISM_RP, _ISM_YAW = LAW_BASES["ISM"]
_SM2_XY, _SM2_Z, _SM2_RP, _SM2_YAW = LAW_BASES["SM2"]
_GFT_XY, _GFT_Z, _GFT_RP, _GFT_YAW = LAW_BASES["GFT"]


@kernel
def sat(x):
    """The unit saturation: x within [-1, 1], the sign outside."""
    return min(max(x, -1.0), 1.0)


@kernel
def sig(x, power):
    """sig(x)^power = |x|^power sign(x)."""
    m = abs(x) ** power
    return m if x >= 0.0 else -m


@kernel
def backstepping(e, e_dot, ref_acc, drift, chi, c1, c2, lam):
    """Backstepping, with the integral term of Bouabdallah and Siegwart [31] (``lam`` 0:
    the plain form of [30]). z1 = e, z2 = e' + c1 e + lam chi, chi' = e:

        u = y_d'' - f + (1 - c1^2 + lam) e + (c1 + c2) z2 - c1 lam chi

    makes V = (z1^2 + lam chi^2 + z2^2) / 2 decrease as -c1 z1^2 - c2 z2^2."""
    z2 = e_dot + c1 * e + lam * chi
    u = ref_acc - drift + (1.0 - c1 * c1 + lam) * e + (c1 + c2) * z2 - c1 * lam * chi
    return u, e


@kernel
def integral_sliding(e, e_dot, ref_acc, drift, chi, lam, eta, k, phi):
    """Integral sliding mode: the surface s = e' + 2 lam e + lam^2 chi (chi' = e) and the
    reaching law s' = -eta s - k sat(s / phi), the sign smoothed in a boundary layer phi:

        u = y_d'' - f + 2 lam e' + lam^2 e + eta s + k sat(s / phi)"""
    s = e_dot + 2.0 * lam * e + lam * lam * chi
    u = ref_acc - drift + 2.0 * lam * e_dot + lam * lam * e + eta * s + k * sat(s / phi)
    return u, e


@kernel
def second_order_sliding(e, e_dot, ref_acc, drift, u, c, lam, k1, k2, phi):
    """Second-order sliding mode: the control is a state whose derivative switches, so the
    control itself is continuous. With s = e' + c e and, from the model,
    s' = y_d'' - f - u + c e' and e'' = y_d'' - f - u, the second surface
    sigma = s' + lam s is driven by

        u' = c e'' + lam s' + k1 sigma + k2 sat(sigma / phi)

    so that sigma' = -k1 sigma - k2 sat(sigma / phi) + (y_d''' - f'), the last term left
    to the switching gain. Returns the control (the state) and its rate."""
    s = e_dot + c * e
    e_ddot = ref_acc - drift - u
    s_dot = e_ddot + c * e_dot
    sigma = s_dot + lam * s
    return u, c * e_ddot + lam * s_dot + k1 * sigma + k2 * sat(sigma / phi)


@kernel
def global_fast_terminal(e, e_dot, ref_acc, drift, alpha, beta, phi, gamma, power, e_min):
    """Global fast terminal sliding mode: the surface s = e' + alpha e + beta sig(e)^r
    (r = p/q < 1) and the reaching law s' = -phi s - gamma sig(s)^r:

        u = y_d'' - f + alpha e' + beta r |e|^(r-1) e' + phi s + gamma sig(s)^r

    |e|^(r-1) grows without bound as e goes to 0 while e' does not (the terminal
    surface's singularity), so |e| is taken at least ``e_min`` in that factor."""
    s = e_dot + alpha * e + beta * sig(e, power)
    slope = power * max(abs(e), e_min) ** (power - 1.0)
    u = ref_acc - drift + alpha * e_dot + beta * slope * e_dot + phi * s + gamma * sig(s, power)
    return u, 0.0


@kernel
def law_axis(ctl, cp, base, e, e_dot, ref_acc, drift, state):
    """The table: law ``ctl`` on one axis whose gains start at ``cp[base]``; the
    acceleration demand and the rate of the axis' state."""
    if ctl == CTL_BS:
        return backstepping(e, e_dot, ref_acc, drift, state, cp[base], cp[base + 1], cp[base + 2])
    if ctl == CTL_ISMC:
        return integral_sliding(e, e_dot, ref_acc, drift, state, cp[base], cp[base + 1], cp[base + 2],
                                cp[base + 3])
    if ctl == CTL_2SMC:
        return second_order_sliding(e, e_dot, ref_acc, drift, state, cp[base], cp[base + 1], cp[base + 2],
                                    cp[base + 3], cp[base + 4])
    return global_fast_terminal(e, e_dot, ref_acc, drift, cp[base], cp[base + 1], cp[base + 2], cp[base + 3],
                                cp[P.GFT_P] / cp[P.GFT_Q], cp[P.GFT_E_MIN])


@kernel
def group_bases(ctl):
    """Where the gains of law ``ctl`` start in the parameter array: XY, Z, RP, YAW."""
    if ctl == CTL_BS:
        return _BS_XY, _BS_Z, _BS_RP, _BS_YAW
    if ctl == CTL_ISMC:
        return _ISM_XY, _ISM_Z, _ISM_RP, _ISM_YAW
    if ctl == CTL_2SMC:
        return _SM2_XY, _SM2_Z, _SM2_RP, _SM2_YAW
    return _GFT_XY, _GFT_Z, _GFT_RP, _GFT_YAW


__all__ = ["CTL_2SMC", "CTL_BS", "CTL_GFTSMC", "CTL_ISMC", "backstepping", "global_fast_terminal", "group_bases",
           "integral_sliding", "law_axis", "sat", "second_order_sliding", "sig"]
