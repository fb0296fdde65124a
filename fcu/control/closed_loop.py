"""Lock-step closed loop: the controller flying the in-process plant (compiled kernels).

Each 1 ms tick: the plant hands a sensor sample, the controller ticks once (attitude
at 1 kHz, position at POS_RATE_HZ), metrics accumulate, a log row may be written, and
the plant integrates one RK4 step under the rotor command. The batch form runs many
independent vehicles (their own airframe, disturbance, parameters) on all cores.
"""

from __future__ import annotations

import enum

import numpy as np
from numba import prange

from sim import dynamics, metrics
from sim.battery import drain as drain_battery
from sim.jit import dependency, jit_for, parallel_jit_for
from sim.state import N_R, N_RIGID, N_S, X

from . import controller, shaping
from .controller import CS

kernel = jit_for(globals())
parallel_kernel = parallel_jit_for(globals())
_dyn = dependency(globals(), dynamics)
_met = dependency(globals(), metrics)
_ctl = dependency(globals(), controller)
_shp = dependency(globals(), shaping)
sense = _dyn.sense
plant_step = _dyn.plant_step
accumulate = _met.accumulate
tick = _ctl.tick
shape_step = _shp.step

DT_S = 1e-3  # the attitude (and plant) step: 1 kHz


class L(enum.IntEnum):
    """Columns of the flight log (units in :data:`LOG_UNITS`)."""

    T = 0
    PHI = 1
    DPHI = 2
    THETA = 3
    DTHETA = 4
    PSI = 5
    DPSI = 6
    X = 7
    VX = 8
    Y = 9
    VY = 10
    Z = 11
    VZ = 12
    REF_X = 13
    REF_Y = 14
    REF_Z = 15
    REF_VX = 16
    REF_VY = 17
    REF_VZ = 18
    REF_AX = 19
    REF_AY = 20
    REF_AZ = 21
    REF_PSI = 22
    REF_DPSI = 23
    REF_DDPSI = 24
    PHI_D = 25
    THETA_D = 26
    PHI_C = 27
    THETA_C = 28
    PSI_D = 29
    U1 = 30
    U_PHI = 31
    U_THETA = 32
    U_PSI = 33
    U1_ACH = 34
    U_PHI_ACH = 35
    U_THETA_ACH = 36
    U_PSI_ACH = 37
    W1 = 38
    W2 = 39
    W3 = 40
    W4 = 41
    A1_PHI = 42
    A2_PHI = 43
    A3_PHI = 44
    A1_THETA = 45
    A2_THETA = 46
    A3_THETA = 47
    A1_PSI = 48
    A2_PSI = 49
    A3_PSI = 50
    STATUS = 51


N_L = len(L)
LOG_UNITS = {
    "T": "s", "PHI": "rad", "DPHI": "rad/s", "THETA": "rad", "DTHETA": "rad/s", "PSI": "rad",
    "DPSI": "rad/s", "X": "m", "VX": "m/s", "Y": "m", "VY": "m/s", "Z": "m", "VZ": "m/s",
    "REF_X": "m", "REF_Y": "m", "REF_Z": "m", "REF_VX": "m/s", "REF_VY": "m/s", "REF_VZ": "m/s",
    "REF_AX": "m/s2", "REF_AY": "m/s2", "REF_AZ": "m/s2", "REF_PSI": "rad", "REF_DPSI": "rad/s",
    "REF_DDPSI": "rad/s2", "PHI_D": "rad", "THETA_D": "rad", "PHI_C": "rad", "THETA_C": "rad",
    "PSI_D": "rad", "U1": "N", "U_PHI": "N m", "U_THETA": "N m", "U_PSI": "N m", "U1_ACH": "N",
    "U_PHI_ACH": "N m", "U_THETA_ACH": "N m", "U_PSI_ACH": "N m", "W1": "rad/s", "W2": "rad/s",
    "W3": "rad/s", "W4": "rad/s", "A1_PHI": "-", "A2_PHI": "-", "A3_PHI": "-", "A1_THETA": "-",
    "A2_THETA": "-", "A3_THETA": "-", "A1_PSI": "-", "A2_PSI": "-", "A3_PSI": "-", "STATUS": "bits",
}
_CS_A_HAT = int(CS.A_HAT)
_CS_W1 = int(CS.W1)
_L_REF = int(L.REF_X)
_L_A = int(L.A1_PHI)
_L_W = int(L.W1)


@kernel
def _log_row(row, t, x, ref, cs, status):
    row[L.T] = t
    for i in range(N_RIGID):
        row[1 + i] = x[i]
    for i in range(N_R):
        row[_L_REF + i] = ref[i]
    row[L.PHI_D] = cs[CS.PHI_D]
    row[L.THETA_D] = cs[CS.THETA_D]
    row[L.PHI_C] = cs[CS.CF_PHI]
    row[L.THETA_C] = cs[CS.CF_THETA]
    row[L.PSI_D] = cs[CS.PSI_D]
    row[L.U1] = cs[CS.U1]
    row[L.U_PHI] = cs[CS.U_PHI]
    row[L.U_THETA] = cs[CS.U_THETA]
    row[L.U_PSI] = cs[CS.U_PSI]
    row[L.U1_ACH] = cs[CS.U1_ACH]
    row[L.U_PHI_ACH] = cs[CS.U_PHI_ACH]
    row[L.U_THETA_ACH] = cs[CS.U_THETA_ACH]
    row[L.U_PSI_ACH] = cs[CS.U_PSI_ACH]
    for i in range(4):
        row[_L_W + i] = cs[_CS_W1 + i]
    for i in range(9):
        row[_L_A + i] = cs[_CS_A_HAT + i]
    row[L.STATUS] = status


@kernel
def fly(x, vp, dp, cp, cs, refs, dt, metrics, log, log_every, status_seen):
    """Fly ``len(refs)`` ticks from plant state ``x`` and armed controller state ``cs``.

    ``log`` gets a row every ``log_every`` ticks (it may have zero rows);
    ``status_seen`` collects the OR of every status the controller returned.
    """
    sample = np.empty(N_S)
    w = np.zeros(4)
    work = np.empty(N_RIGID)
    n_log = log.shape[0]
    seen = 0
    for k in range(refs.shape[0]):
        t = k * dt
        sense(x, vp, sample)
        status = tick(cp, cs, sample, refs[k], dt, w)
        seen |= status
        accumulate(metrics, x, refs[k], w, vp, t, dt)
        if k % log_every == 0:
            j = k // log_every
            if j < n_log:
                _log_row(log[j], t, x, refs[k], cs, status)
        plant_step(x, t, dt, w, vp, dp, work)
    status_seen[0] = seen


@parallel_kernel
def fly_batch(xs, vps, dps, cps, css, refs, dt, metrics, status_seen):
    """:func:`fly` for every row of the per-vehicle arrays, vehicles spread over cores."""
    n = xs.shape[0]
    empty_log = np.empty((0, N_L))
    for i in prange(n):
        fly(xs[i], vps[i], dps[i], cps[i], css[i], refs, dt, metrics[i], empty_log, 1, status_seen[i])


@kernel
def fly_target(x, vp, dp, cp, cs, sh, target, lim, t0, dt, n, ref, last_v, status_seen, bat, book_s):
    """Fly ``n`` ticks from time t0 towards a target through the reference shaper
    (:mod:`fcu.control.shaping`): per tick, shape, sense, control, step the plant.

    ``ref`` receives the last reference row, ``last_v`` the velocity before the last
    plant step; ``status_seen`` the OR of the controller's and the shaper's status bits.
    ``book_s`` >= 0: the chunk ends a commander slot, and the battery ``bat``
    (:mod:`sim.battery`) is drained that long at the rotor speeds the chunk ends with.
    """
    _fly_target_in(x, vp, dp, cp, cs, sh, target, lim, t0, dt, n, ref, last_v, status_seen, bat, book_s,
                   np.empty(N_S), np.zeros(4), np.empty(N_RIGID))


@kernel
def _fly_target_in(x, vp, dp, cp, cs, sh, target, lim, t0, dt, n, ref, last_v, status_seen, bat, book_s, sample, w,
                   work):
    """:func:`fly_target` with its scratch arrays given (the sample, the rotor command, the
    integrator's work space): a fleet allocates them once for all its vehicles."""
    w[:] = 0.0
    seen = 0
    shaped = 0
    for k in range(n):
        t = t0 + k * dt
        shaped |= shape_step(sh, target, lim, dt, ref)
        sense(x, vp, sample)
        seen |= tick(cp, cs, sample, ref, dt, w)
        last_v[0] = x[X.VX]
        last_v[1] = x[X.VY]
        last_v[2] = x[X.VZ]
        plant_step(x, t, dt, w, vp, dp, work)
    status_seen[0] = seen
    status_seen[1] = shaped
    if book_s >= 0.0:
        drain_battery(bat, x[X.W1], x[X.W2], x[X.W3], x[X.W4], book_s)


@kernel
def fly_targets(xs, vps, dps, cps, css, shs, targets, lims, t0, dt, n, refs, last_vs, statuses, bats, books_s):
    """:func:`fly_target` for every row of the per-vehicle arrays, one after the other on
    one core (a fleet served in one process: one compiled call per step for all of it,
    each vehicle flying exactly as it would alone); ``books_s`` each vehicle's ``book_s``."""
    sample = np.empty(N_S)
    w = np.zeros(4)
    work = np.empty(N_RIGID)
    for i in range(xs.shape[0]):
        _fly_target_in(xs[i], vps[i], dps[i], cps[i], css[i], shs[i], targets[i], lims[i], t0, dt, n, refs[i],
                       last_vs[i], statuses[i], bats[i], books_s[i], sample, w, work)


__all__ = ["DT_S", "LOG_UNITS", "N_L", "L", "X", "fly", "fly_batch", "fly_target", "fly_targets"]
