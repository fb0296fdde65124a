"""Reference shaping: a target becomes a smooth, limited reference row every tick (PX4-like).

A target (position and/or velocity setpoint, yaw or yaw rate; layout :class:`TG`) is
turned, once per tick, into a reference row (layout :class:`sim.state.R`) that the
controller can fly: a 10 m position step or a 180 deg yaw command becomes a jerk-limited
S-curve, so the stiff BSMC/ANFTSMC never sees a large error. The shaper's own state is
laid out by :class:`SH`, the limits by :class:`LIM`.

The law: "brake in time", per 1-D channel, in discrete time
-----------------------------------------------------------
Every channel is a triple integrator: jerk j (constant over the tick) drives the
acceleration a, the velocity v and the position p, integrated exactly,

    p += v h + a h^2/2 + j h^3/6,   v += a h + j h^2/2,   a += j h        (h = dt)

so the reference's velocity and acceleration are the true time derivatives of its
position (a piecewise cubic), as the controller's feed-forward needs. Each tick the jerk
is the *largest jerk towards the goal that keeps the goal reachable without overshoot*:
with the goal ahead (the channel is mirrored when it is behind), j is the largest value in
[-J, J] for which the state after the tick satisfies

* a <= A_fwd (and a >= -A_bwd as a hard floor),
* v + a|a|/(2J) <= V_fwd (the speed it would reach when the acceleration is ramped to zero
  at full jerk: the cruise speed is reached with a = 0, never passed), and
* for a position goal: the distance of the fastest jerk-limited stop from that state
  (ramp, hold, ramp of the acceleration; :func:`stop_distance`) fits in the distance
  left. This constraint is solved by a bracketed false-position (Illinois) search.

This greedy choice is the bang-bang time-optimal S-curve (jerk phases, constant-
acceleration phases, cruise, and the braking curve ridden exactly), so a rest-to-rest
move takes the minimum time the limits allow, up to a tick. When the goal can be
reached exactly in three ticks (two for a velocity goal) within the jerk and
acceleration limits, the dead-beat jerk that does so is used instead: the reference ends
*at* the target with zero velocity and acceleration, with no bang-bang chatter.

Channels
--------
* Horizontal position: one 2-D problem, so the path is a straight line. When the target
  (or the mode) changes, a frame is fixed: u points from the reference to the target,
  n = u rotated by +90 deg. The along-track and cross-track components are two
  channels of the law above, with the limits shared as (w_al V, w_al A, w_al J) and
  (w_cr V, w_cr A, w_cr J), (w_al, w_cr) a unit vector proportional to the path each
  channel still has to fly (|r - D| + |D|, D its stop distance), raised where needed so
  that each channel's current velocity and acceleration lie inside its share. Each tick
  a channel's speed is further held to what the other one leaves of V (sqrt(V^2 - v^2),
  with v the other's speed now or when its acceleration is ramped out). A move from rest
  has w_cr = 0: it is exactly straight and uses the full limits; |a| <= A and
  |jerk| <= J always hold as vector norms. When the cross-track channel has come to
  rest at its goal (a target that changed while the reference moved across it, as at a
  mission's corner), the frame is planned again from there, so the along-track channel
  gets the whole of the limits back rather than the share it had during the turn.
* Horizontal velocity: the same in velocity space (u along the velocity change); the
  target is clipped to the cruise speed.
* Vertical: one channel with its own, asymmetric limits (up and down).
* Yaw: one channel on the unwrapped yaw; a yaw target is approached the short way
  round (the error is wrapped into (-pi, pi]); a yaw-rate target is a velocity goal.
  The output yaw is continuous (unwrapped); its rate and acceleration are consistent.
* Position flag set: the channel flies to the position and stops there (the target's
  velocity and acceleration are then feed-forward for the unshaped case only). Velocity
  flag only: the reference velocity goes to the (clipped) target velocity and the
  position integrates it from the current reference. Neither: velocity goal zero (brake,
  then hold where it stopped). Same for yaw / yaw rate.

Limits (layout :class:`LIM`, SI units) and the PX4 parameter each one mirrors
-----------------------------------------------------------------------------
===========  ===================  ============  =============================================
entry        PX4 parameter        default       meaning
===========  ===================  ============  =============================================
CRUISE_XY    MPC_XY_CRUISE        5 m/s         horizontal speed (vector norm); also caps
                                                horizontal velocity targets
VEL_UP       MPC_Z_VEL_MAX_UP     3 m/s         climb speed
VEL_DN       MPC_Z_VEL_MAX_DN     1.5 m/s       descent speed
ACC_XY       MPC_ACC_HOR          3 m/s^2       horizontal acceleration (vector norm),
                                                further capped at g tan(TILT)
ACC_UP       MPC_ACC_UP_MAX       4 m/s^2       upward acceleration
ACC_DN       MPC_ACC_DOWN_MAX     3 m/s^2       downward acceleration
JERK         MPC_JERK_AUTO        4 m/s^3       jerk, horizontal (vector norm) and vertical
TILT         MPC_TILTMAX_AIR      45 deg        tilt limit, in rad: horizontal acceleration
                                                <= g tan(TILT), g = 9.81 m/s^2
YAW_RATE     MPC_YAWRAUTO_MAX     45 deg/s      yaw rate, in rad/s; also caps yaw-rate
                                                targets
YAW_ACC      MPC_YAWRAUTO_ACC     60 deg/s^2    yaw acceleration, in rad/s^2
YAW_JERK     (none)               240 deg/s^3   yaw jerk, in rad/s^3 (ddpsi stays continuous)
SHAPING      (none)               1             0: the target passes through unshaped
===========  ===================  ============  =============================================

Limits are clipped to [1e-9, 1e6] (NaN gives 1e-9: the channel then barely moves); the
tilt to (0, 89] deg.

Shaping off (``LIM.SHAPING == 0``): the row is the target itself: position, velocity,
acceleration feed-forward, yaw, yaw rate and yaw acceleration as given (the paper's
scenarios). A position (yaw) not flagged is integrated from the given velocity (yaw
rate); a velocity (yaw rate) not flagged is zero. The shaper state follows the row, so
switching shaping on later continues smoothly from the last row.

Invalid targets: if any entry of the target is NaN or infinite, the whole target is
ignored and the last valid one is kept (the previous target behaviour is held; the
returned status has ``HELD``). After :func:`reset` the held target is "velocity zero,
yaw rate zero": brake to a stop and hold there. A non-positive or NaN ``dt`` leaves the
reference as it is and writes it out (``NO_STEP``); a step that would overflow (absurd
finite targets such as 1e300 m) keeps the reference too (``NUMERIC``). NaN and inf
therefore never reach the output.

Known limits of the scheme: a position target that moves every tick is chased, not
tracked (each tick plans a stop at the current target; a 1.5 m/s circle of 3 m radius is
followed about 1 m behind): stream such references with shaping off, or as velocity
targets. When a horizontal target changes while the reference accelerates sideways near
the cruise speed, the split into two channels can let |v| pass the cruise speed by up to
about 1 % for a moment. The very last ticks of an approach (the dead-beat) may pass the
goal by about J dt^3 in position and J dt^2 in rate (4e-9 m and 4e-6 m/s at 1 kHz).
"""

from __future__ import annotations

import enum
import math

import numpy as np

from sim import dynamics
from sim.jit import dependency, jit_for
from sim.state import N_R, R

kernel = jit_for(globals())
_dyn = dependency(globals(), dynamics)
wrap_pi = _dyn.wrap_pi


class TG(enum.IntEnum):
    """Target array. Flags: nonzero = used. World north-west-up, SI units."""

    POS_XY = 0  # flag: fly to (X, Y)
    POS_Z = 1  # flag: fly to Z
    VEL_XY = 2  # flag: horizontal velocity (VX, VY) (used when POS_XY is not)
    VEL_Z = 3  # flag: vertical velocity VZ (used when POS_Z is not)
    YAW = 4  # flag: turn to PSI
    YAW_RATE = 5  # flag: yaw rate DPSI (used when YAW is not)
    X = 6  # position, m
    Y = 7
    Z = 8
    VX = 9  # velocity, m/s
    VY = 10
    VZ = 11
    AX = 12  # acceleration feed-forward, m/s^2 (passed through when shaping is off)
    AY = 13
    AZ = 14
    PSI = 15  # yaw, rad (any range)
    DPSI = 16  # yaw rate, rad/s
    DDPSI = 17  # yaw acceleration feed-forward, rad/s^2 (passed through when shaping is off)


N_TG = len(TG)


class LIM(enum.IntEnum):
    """Limits array (see the table in the module docstring)."""

    CRUISE_XY = 0  # m/s
    VEL_UP = 1  # m/s
    VEL_DN = 2  # m/s (a positive number)
    ACC_XY = 3  # m/s^2
    ACC_UP = 4  # m/s^2
    ACC_DN = 5  # m/s^2 (a positive number)
    JERK = 6  # m/s^3
    TILT = 7  # rad
    YAW_RATE = 8  # rad/s
    YAW_ACC = 9  # rad/s^2
    YAW_JERK = 10  # rad/s^3
    SHAPING = 11  # flag


N_LIM = len(LIM)


#: Shaper state array: the first twelve entries are the reference itself, laid out as
#: :class:`sim.state.R` (psi unwrapped); then the horizontal frame: UX, UY the along-track
#: unit vector, W_AL, W_CR the shares of the horizontal limits of the along- and
#: cross-track channels (W_AL^2 + W_CR^2 = 1), F_MODE what the frame was made for (0
#: nothing: replan, 1 position, 2 velocity), F_X, F_Y the horizontal target it was made
#: for; TAU the time since the target last changed (s); TRACK which channels tracked a
#: moving target last tick (1 horizontal, 2 vertical); from HELD on, the last valid target
#: (N_TG entries).
SH = enum.IntEnum(  # type: ignore[misc]
    "SH",
    [(m.name, int(m)) for m in R]
    + [(name, N_R + k)
       for k, name in enumerate(("UX", "UY", "W_AL", "W_CR", "F_MODE", "F_X", "F_Y", "TAU", "TRACK", "HELD"))],
)


N_SH = int(SH["HELD"]) + N_TG


class Status(enum.IntFlag):
    """Bits returned by :func:`step`."""

    HELD = 1  # the target was invalid (NaN/inf); the last valid one was used
    PASS_THROUGH = 2  # shaping off: the row is the target
    NO_STEP = 4  # dt was not positive: nothing moved
    NUMERIC = 8  # the step overflowed (absurd target values): the reference was kept


G_M_S2 = 9.81  # gravity for the tilt limit
_TINY = 1e-9  # floor of every limit
_HUGE = 1e6  # ceiling of every limit
_W_MIN = 1e-9  # a limit share below this is no share
_SETTLED = 1e-6  # m, m/s, m/s^2: a channel this close to its goal and to rest is done
_ILLINOIS_ITER = 60
_ST_HELD = int(Status.HELD)
_ST_PASS = int(Status.PASS_THROUGH)
_ST_NOSTEP = int(Status.NO_STEP)
_ST_NUMERIC = int(Status.NUMERIC)
_HELD = int(SH["HELD"])
_TRACK = int(SH["TRACK"])
_N_REF = N_R
_MODE_NONE = 0.0
_MODE_POS = 1.0
_MODE_VEL = 2.0
# target entries (module-level ints: no IntEnum arithmetic in the kernels)
_T_POS_XY = int(TG.POS_XY)
_T_POS_Z = int(TG.POS_Z)
_T_VEL_XY = int(TG.VEL_XY)
_T_VEL_Z = int(TG.VEL_Z)
_T_YAW = int(TG.YAW)
_T_YAW_RATE = int(TG.YAW_RATE)
_T_X = int(TG.X)
_T_Y = int(TG.Y)
_T_Z = int(TG.Z)
_T_VX = int(TG.VX)
_T_VY = int(TG.VY)
_T_VZ = int(TG.VZ)
_T_AX = int(TG.AX)
_T_AY = int(TG.AY)
_T_AZ = int(TG.AZ)
_T_PSI = int(TG.PSI)
_T_DPSI = int(TG.DPSI)
_T_DDPSI = int(TG.DDPSI)


# --- one channel -----------------------------------------------------------------------


@kernel
def _floor(x):
    """``x`` clipped to [1e-9, 1e6]; NaN gives 1e-9."""
    if x > _HUGE:
        return _HUGE
    return x if x > _TINY else _TINY


@kernel
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@kernel
def _ramp(v, a, j, t):
    """Constant jerk ``j`` for ``t`` s from (v, a): (displacement, velocity, acceleration)."""
    return v * t + 0.5 * a * t * t + j * t * t * t / 6.0, v + a * t + 0.5 * j * t * t, a + j * t


@kernel
def _stop_decel(v, a, lim, jerk):
    """Displacement of the fastest stop (v, a) -> (0, 0) of a state that must brake
    (``v + a|a|/(2 jerk) >= 0``), braking acceleration down to ``-lim``.

    Ramp the acceleration to a peak a_p <= 0, hold it, ramp it back to zero.
    """
    if a < -lim:
        a_p = -lim
    else:
        a_p = -math.sqrt(max(0.5 * a * a + jerk * v, 0.0))
        if a_p < -lim:
            a_p = -lim
    j1 = -jerk if a_p < a else jerk
    t1 = abs(a_p - a) / jerk
    d1, v1, _a1 = _ramp(v, a, j1, t1)
    t3 = -a_p / jerk
    # the hold brings v1 down to the a_p^2 / (2 jerk) that the last ramp removes
    t2 = 0.0
    if a_p < 0.0:
        t2 = max((v1 - 0.5 * a_p * a_p / jerk) / (-a_p), 0.0)
    d2 = v1 * t2 + 0.5 * a_p * t2 * t2
    v2 = v1 + a_p * t2
    d3, _v3, _a3 = _ramp(v2, a_p, jerk, t3)
    return d1 + d2 + d3


@kernel
def stop_distance(v, a, a_fwd, a_bwd, jerk):
    """Signed displacement of the fastest jerk-limited stop from (v, a): the acceleration
    stays within [-a_bwd, a_fwd] (once brought there) and the jerk within +-jerk."""
    if v + a * abs(a) / (2.0 * jerk) >= 0.0:
        return _stop_decel(v, a, a_bwd, jerk)
    return -_stop_decel(-v, -a, a_fwd, jerk)


@kernel
def _speed_jerk(v, a, v_max, jerk, h):
    """The largest jerk for which, after the tick, ``v + a|a|/(2 jerk) <= v_max``."""
    c = v + 0.5 * a * h - v_max
    # the new acceleration x solves x|x|/(2 jerk) + x h/2 + c = 0 (stable form)
    x = -2.0 * c / (0.5 * h + math.sqrt(0.25 * h * h + 2.0 * abs(c) / jerk))
    return (x - a) / h


@kernel
def _slack(r, v, a, j, a_fwd, a_bwd, jerk, h):
    """Distance left after the tick minus the stop distance from the state after it."""
    dp, v1, a1 = _ramp(v, a, j, h)
    return r - dp - stop_distance(v1, a1, a_fwd, a_bwd, jerk)


@kernel
def _jerk_forward(r, v, a, v_fwd, a_fwd, a_bwd, jerk, h, to_position):
    """The greedy law with the goal ahead: the largest admissible jerk (see the module
    docstring). ``r`` (>= 0) is the distance left; ignored unless ``to_position``."""
    j_lo = _clamp((-a_bwd - a) / h, -jerk, jerk)
    j_hi = _clamp((a_fwd - a) / h, -jerk, jerk)
    j_hi = max(j_lo, min(j_hi, _speed_jerk(v, a, v_fwd, jerk, h)))
    if not to_position:
        return j_hi
    g_hi = _slack(r, v, a, j_hi, a_fwd, a_bwd, jerk, h)
    if g_hi >= 0.0:
        return j_hi
    g_lo = _slack(r, v, a, j_lo, a_fwd, a_bwd, jerk, h)
    if g_lo < 0.0:
        return j_lo  # cannot stop in time: brake as hard as allowed
    lo = j_lo
    hi = j_hi
    side = 0
    tol_j = 1e-13 * jerk
    tol_r = 1e-15 * (1.0 + abs(r))
    for _ in range(_ILLINOIS_ITER):
        if hi - lo <= tol_j or g_lo <= tol_r:
            break
        m = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if not (lo < m < hi):
            m = 0.5 * (lo + hi)
        g = _slack(r, v, a, m, a_fwd, a_bwd, jerk, h)
        if g >= 0.0:
            lo = m
            g_lo = g
            if side == 1:
                g_hi *= 0.5
            side = 1
        else:
            hi = m
            g_hi = g
            if side == -1:
                g_lo *= 0.5
            side = -1
    return lo


@kernel
def position_jerk(r, v, a, v_pos, v_neg, a_pos, a_neg, jerk, h):
    """Jerk for one tick of a channel that must stop at distance ``r`` (signed, goal minus
    current) from state (v, a). Speed within [-v_neg, v_pos], acceleration within
    [-a_neg, a_pos], jerk within +-jerk (all positive)."""
    if not jerk > 0.0:
        return 0.0
    # dead-beat: reach (r, v, a) = 0 in three ticks when that fits the limits
    e = -r
    h2 = h * h
    h3 = h2 * h
    j0 = -(11.0 * a * h2 + 6.0 * e + 12.0 * h * v) / (6.0 * h3)
    j1 = (7.0 * a * h2 + 12.0 * e + 18.0 * h * v) / (6.0 * h3)
    j2 = -(a * h2 + 3.0 * e + 3.0 * h * v) / (3.0 * h3)
    if abs(j0) <= jerk and abs(j1) <= jerk and abs(j2) <= jerk:
        a1 = a + j0 * h
        a2 = a1 + j1 * h
        if -a_neg <= a1 <= a_pos and -a_neg <= a2 <= a_pos:
            return j0
    if r >= 0.0:
        return _jerk_forward(r, v, a, v_pos, a_pos, a_neg, jerk, h, True)
    return -_jerk_forward(-r, -v, -a, v_neg, a_neg, a_pos, jerk, h, True)


@kernel
def velocity_jerk(v_goal, v, a, a_pos, a_neg, jerk, h):
    """Jerk for one tick of a channel whose velocity must go to ``v_goal`` from (v, a),
    acceleration within [-a_neg, a_pos], jerk within +-jerk."""
    if not jerk > 0.0:
        return 0.0
    ev = v - v_goal
    j0 = -(ev + 1.5 * a * h) / (h * h)
    j1 = -a / h - j0
    if abs(j0) <= jerk and abs(j1) <= jerk:
        a1 = a + j0 * h
        if -a_neg <= a1 <= a_pos:
            return j0
    if v_goal >= v + a * abs(a) / (2.0 * jerk):
        return _jerk_forward(0.0, v, a, v_goal, a_pos, a_neg, jerk, h, False)
    return -_jerk_forward(0.0, -v, -a, -v_goal, a_neg, a_pos, jerk, h, False)


# --- the horizontal frame --------------------------------------------------------------


@kernel
def _unit(x, y, fx, fy):
    """(x, y) normalised, or (fx, fy) normalised when (x, y) is zero, or (1, 0)."""
    n = math.hypot(x, y)
    if n > 0.0:
        return x / n, y / n
    n = math.hypot(fx, fy)
    if n > 0.0:
        return fx / n, fy / n
    return 1.0, 0.0


@kernel
def _set_frame(state, mode, fx, fy, ux, uy, dem_al, dem_cr, cov_al, cov_cr):
    """Store the frame and the shares of the limits: (w_al, w_cr) is a unit vector along
    the demands (the path each channel still has to fly), raised where needed to cover
    the current state (``cov``: the fraction of the limits it already uses per channel),
    so that both channels start inside their own limits."""
    n = math.hypot(dem_al, dem_cr)
    w_al = 1.0
    w_cr = 0.0
    if n > 0.0:
        w_al = dem_al / n
        w_cr = dem_cr / n
    n = math.hypot(cov_al, cov_cr)
    if n > 1.0:
        cov_al /= n
        cov_cr /= n
    if w_al < cov_al:
        w_al = cov_al
        w_cr = math.sqrt(max(1.0 - cov_al * cov_al, 0.0))
    elif w_cr < cov_cr:
        w_cr = cov_cr
        w_al = math.sqrt(max(1.0 - cov_cr * cov_cr, 0.0))
    if w_cr < _W_MIN:
        w_al = 1.0
        w_cr = 0.0
    elif w_al < _W_MIN:
        w_al = 0.0
        w_cr = 1.0
    state[SH.UX] = ux
    state[SH.UY] = uy
    state[SH.W_AL] = w_al
    state[SH.W_CR] = w_cr
    state[SH.F_MODE] = mode
    state[SH.F_X] = fx
    state[SH.F_Y] = fy


@kernel
def _coverage(v, a, v_max, a_max, jerk):
    """The smallest share w of the limits that covers a channel in state (v, a): |a| <= w
    a_max and |v + a|a|/(2 w jerk)| <= w v_max (the speed it reaches when its acceleration
    is ramped to zero with the share's jerk)."""
    q = math.sqrt(v * v + 2.0 * v_max * a * a / jerk)
    if v * a >= 0.0:
        cv = (abs(v) + q) / (2.0 * v_max)
    else:
        cv = max(abs(v) / v_max, (q - abs(v)) / (2.0 * v_max))
    return max(cv, abs(a) / a_max)


@kernel
def _peak_share(v, a, v_max, a_max, jerk):
    """The smallest share w that keeps a channel in state (v, a) within |a| <= w a_max and
    |v + a|a|/(2 w jerk)| <= v_max (for a velocity goal, the speed itself is the goal's)."""
    over = a * a / (2.0 * jerk)
    w = abs(a) / a_max
    if over > 0.0:
        room = v_max - abs(v) if v * a >= 0.0 else v_max + abs(v)
        w = max(w, over / room if room > over else 1.0)
    return w


@kernel
def _room(v_max, v, a, jerk):
    """What a channel in state (v, a) with jerk ``jerk`` leaves of the speed ``v_max`` to
    the other one (its speed now and when its acceleration is ramped to zero)."""
    s = abs(v)
    if jerk > 0.0:
        s = max(s, abs(v + a * abs(a) / (2.0 * jerk)))
    return math.sqrt(max(v_max * v_max - s * s, 0.0))


@kernel
def _settled(r, v, a):
    """A channel at its goal (offset ``r``) and at rest: the dead-beat ends it exactly there."""
    return abs(r) < _SETTLED and abs(v) < _SETTLED and abs(a) < _SETTLED


@kernel
def _plan_position(state, tx, ty, v_max, acc, jerk):
    """Frame for a horizontal position target: u towards the target."""
    ex = tx - state[SH.X]
    ey = ty - state[SH.Y]
    vx = state[SH.VX]
    vy = state[SH.VY]
    ax = state[SH.AX]
    ay = state[SH.AY]
    ux, uy = _unit(ex, ey, vx, vy)
    if ex == 0.0 and ey == 0.0 and vx == 0.0 and vy == 0.0:
        ux, uy = _unit(ax, ay, 1.0, 0.0)
    v_al = vx * ux + vy * uy
    v_cr = -vx * uy + vy * ux
    a_al = ax * ux + ay * uy
    a_cr = -ax * uy + ay * ux
    r_al = ex * ux + ey * uy
    d_al = stop_distance(v_al, a_al, acc, acc, jerk)
    d_cr = stop_distance(v_cr, a_cr, acc, acc, jerk)
    _set_frame(state, _MODE_POS, tx, ty, ux, uy, abs(r_al - d_al) + abs(d_al), 2.0 * abs(d_cr),
               _coverage(v_al, a_al, v_max, acc, jerk), _coverage(v_cr, a_cr, v_max, acc, jerk))


@kernel
def _plan_velocity(state, gx, gy, vtx, vty, v_max, acc, jerk):
    """Frame for a horizontal velocity target (``gx, gy`` as given, ``vtx, vty`` clipped):
    u along the velocity change."""
    vx = state[SH.VX]
    vy = state[SH.VY]
    ax = state[SH.AX]
    ay = state[SH.AY]
    ux, uy = _unit(vtx - vx, vty - vy, ax, ay)
    a_al = ax * ux + ay * uy
    a_cr = -ax * uy + ay * ux
    r_al = (vtx - vx) * ux + (vty - vy) * uy
    v_al = vx * ux + vy * uy
    v_cr = -vx * uy + vy * ux
    d_al = a_al * abs(a_al) / (2.0 * jerk)
    d_cr = a_cr * abs(a_cr) / (2.0 * jerk)
    _set_frame(state, _MODE_VEL, gx, gy, ux, uy, abs(r_al - d_al) + abs(d_al), 2.0 * abs(d_cr),
               _peak_share(v_al, a_al, v_max, acc, jerk), _peak_share(v_cr, a_cr, v_max, acc, jerk))


# --- the tick --------------------------------------------------------------------------


@kernel
def _finite_or_zero(x):
    return x if math.isfinite(x) else 0.0


@kernel
def reset(state, x, y, z, vx, vy, vz, psi):
    """Start the shaper at the vehicle's state (m, m/s, rad; acceleration and yaw rate
    zero; a NaN or infinite value is taken as zero). The held target becomes "velocity
    zero, yaw rate zero"."""
    state[:] = 0.0
    state[SH.X] = _finite_or_zero(x)
    state[SH.Y] = _finite_or_zero(y)
    state[SH.Z] = _finite_or_zero(z)
    state[SH.VX] = _finite_or_zero(vx)
    state[SH.VY] = _finite_or_zero(vy)
    state[SH.VZ] = _finite_or_zero(vz)
    state[SH.PSI] = _finite_or_zero(psi)
    state[SH.F_MODE] = _MODE_NONE
    state[SH.W_AL] = 1.0
    state[SH.UX] = 1.0
    state[_HELD + _T_VEL_XY] = 1.0
    state[_HELD + _T_VEL_Z] = 1.0
    state[_HELD + _T_YAW_RATE] = 1.0


@kernel
def _write_out(state, out):
    for i in range(_N_REF):
        out[i] = state[i]


@kernel
def _pass_through(state, h):
    """Shaping off: the held target becomes the reference as it is. A position given with
    a velocity (and acceleration) feed-forward is held to first order between targets,
    ``p + v tau + a tau^2 / 2`` and ``v + a tau`` (tau: time since the target arrived), as
    :func:`sim.reference.hold_first_order` holds a streamed reference."""
    t = _HELD
    tau = state[SH.TAU]
    use_vxy = state[t + _T_VEL_XY] != 0.0
    use_vz = state[t + _T_VEL_Z] != 0.0
    ax = state[t + _T_AX]
    ay = state[t + _T_AY]
    az = state[t + _T_AZ]
    vx = state[t + _T_VX] if use_vxy else 0.0
    vy = state[t + _T_VY] if use_vxy else 0.0
    vz = state[t + _T_VZ] if use_vz else 0.0
    if state[t + _T_POS_XY] != 0.0:
        if use_vxy:
            state[SH.X], vx = held(state[t + _T_X], vx, ax, tau)
            state[SH.Y], vy = held(state[t + _T_Y], vy, ay, tau)
        else:
            state[SH.X] = state[t + _T_X]
            state[SH.Y] = state[t + _T_Y]
    else:
        state[SH.X] += vx * h
        state[SH.Y] += vy * h
    if state[t + _T_POS_Z] != 0.0:
        if use_vz:
            state[SH.Z], vz = held(state[t + _T_Z], vz, az, tau)
        else:
            state[SH.Z] = state[t + _T_Z]
    else:
        state[SH.Z] += vz * h
    state[SH.VX] = vx
    state[SH.VY] = vy
    state[SH.VZ] = vz
    state[SH.AX] = state[t + _T_AX]
    state[SH.AY] = state[t + _T_AY]
    state[SH.AZ] = state[t + _T_AZ]
    dpsi = state[t + _T_DPSI] if state[t + _T_YAW_RATE] != 0.0 else 0.0
    if state[t + _T_YAW] != 0.0:
        state[SH.PSI] = state[t + _T_PSI]
    else:
        state[SH.PSI] += dpsi * h
    state[SH.DPSI] = dpsi
    state[SH.DDPSI] = state[t + _T_DDPSI]
    state[SH.F_MODE] = _MODE_NONE


@kernel
def _in_frame(state, vx, vy, ax, ay):
    """The horizontal frame (u, n) of ``state`` and the reference's velocity and
    acceleration in it (along-track, cross-track), with each channel's limit share."""
    ux = state[SH.UX]
    uy = state[SH.UY]
    return (ux, uy, vx * ux + vy * uy, -vx * uy + vy * ux, ax * ux + ay * uy, -ax * uy + ay * ux,
            state[SH.W_AL], state[SH.W_CR])


@kernel
def held(p, v, a, tau):
    """A target held to first order: its position and velocity ``tau`` s after it was given
    with velocity ``v`` and acceleration ``a`` (the feed-forward)."""
    return p + v * tau + 0.5 * a * tau**2, v + a * tau


@kernel
def _shift(state, target, tau, sign, track_xy, track_z):
    """Add (sign 1) or take away (sign -1) the moving target, held to ``tau``, on the
    tracked axes of the reference in ``state``."""
    for axis in range(3):
        if (axis < 2 and track_xy) or (axis == 2 and track_z):
            a = target[_T_AX + axis]
            p, v = held(target[_T_X + axis], target[_T_VX + axis], a, tau)
            state[SH.X + axis] += sign * p
            state[SH.VX + axis] += sign * v
            state[SH.AX + axis] += sign * a


@kernel
def step(state, target, lim, dt, out):
    """One tick: reads ``target`` (layout :class:`TG`) and ``lim`` (:class:`LIM`), advances
    ``state`` (:class:`SH`) by ``dt`` s and writes the reference row (:class:`sim.state.R`)
    into ``out``. Returns the :class:`Status` bits.

    A position given together with a velocity (a trajectory sample: position, velocity and
    acceleration feed-forward) is a moving target: it moves on between targets as
    ``p + v tau + a tau^2 / 2``. With shaping on it is tracked, not chased: the shaper
    drives the *offset* of the reference from the moving target to zero within the limits
    (so a jump is still flown smoothly) and the reference is the moving target plus that
    offset, so once caught up it follows the target with its feed-forward exactly. The
    limits bound the offset's motion, each horizontal channel of it with the whole of
    them (its path need not be straight); the target's own velocity is the caller's command.
    """
    valid = True
    for i in range(N_TG):
        if not math.isfinite(target[i]):
            valid = False
    track_xy = valid and target[_T_POS_XY] != 0.0 and target[_T_VEL_XY] != 0.0
    track_z = valid and target[_T_POS_Z] != 0.0 and target[_T_VEL_Z] != 0.0
    if lim[LIM.SHAPING] == 0.0 or not dt > 0.0:
        track_xy = False
        track_z = False
    track = (1.0 if track_xy else 0.0) + (2.0 if track_z else 0.0)
    if track != state[_TRACK]:
        state[SH.F_MODE] = _MODE_NONE  # entering or leaving tracking: plan the frame afresh
        state[_TRACK] = track
    if track == 0.0:
        return _step_core(state, target, lim, dt, out, True)
    changed = False
    for i in range(N_TG):
        if state[_HELD + i] != target[i]:
            changed = True
    tau0 = 0.0 if changed else state[SH.TAU]
    tau1 = tau0 + dt
    # the moving target now (tau0) and after the tick (tau1), per tracked axis
    saved = (target[_T_X], target[_T_Y], target[_T_Z], target[_T_VEL_XY], target[_T_VEL_Z])
    _shift(state, target, tau0, -1.0, track_xy, track_z)  # the reference becomes the offset
    if track_xy:  # the offset's goal: zero, at rest
        target[_T_X] = 0.0
        target[_T_Y] = 0.0
        target[_T_VEL_XY] = 0.0
    if track_z:
        target[_T_Z] = 0.0
        target[_T_VEL_Z] = 0.0
    status = _step_core(state, target, lim, dt, out, False)
    target[_T_X], target[_T_Y], target[_T_Z], target[_T_VEL_XY], target[_T_VEL_Z] = saved
    for i in range(N_TG):
        state[_HELD + i] = target[i]
    state[SH.TAU] = tau1
    _shift(state, target, tau1, 1.0, track_xy, track_z)  # and back: moving target + offset
    _write_out(state, out)
    return status


@kernel
def _step_core(state, target, lim, dt, out, replan_turns):
    """:func:`step` for a target that is not tracked as a moving one (or for the offset from
    one that is). ``replan_turns``: plan the horizontal frame again once the cross-track
    channel has settled (for fixed targets; an offset from a moving target stays in its
    frame, where a settled cross channel is the normal state of a straight approach)."""
    status = 0
    valid = True
    for i in range(N_TG):
        if not math.isfinite(target[i]):
            valid = False
    if valid:
        changed = False
        for i in range(N_TG):
            if state[_HELD + i] != target[i]:
                changed = True
            state[_HELD + i] = target[i]
        if changed:
            state[SH.TAU] = 0.0
    else:
        status |= _ST_HELD
    if not dt > 0.0:
        _write_out(state, out)
        return status | _ST_NOSTEP
    h = dt
    if lim[LIM.SHAPING] == 0.0:
        _pass_through(state, h)
        state[SH.TAU] += h
        _write_out(state, out)
        return status | _ST_PASS
    state[SH.TAU] += h

    t = _HELD
    v_xy = _floor(lim[LIM.CRUISE_XY])
    v_up = _floor(lim[LIM.VEL_UP])
    v_dn = _floor(lim[LIM.VEL_DN])
    tilt = _clamp(_floor(lim[LIM.TILT]), _TINY, math.radians(89.0))
    a_xy = min(_floor(lim[LIM.ACC_XY]), G_M_S2 * math.tan(tilt))
    a_up = _floor(lim[LIM.ACC_UP])
    a_dn = _floor(lim[LIM.ACC_DN])
    jerk = _floor(lim[LIM.JERK])
    y_rate = _floor(lim[LIM.YAW_RATE])
    y_acc = _floor(lim[LIM.YAW_ACC])
    y_jerk = _floor(lim[LIM.YAW_JERK])

    px = state[SH.X]
    py = state[SH.Y]
    vx = state[SH.VX]
    vy = state[SH.VY]
    ax = state[SH.AX]
    ay = state[SH.AY]

    # --- horizontal: two channels in the frame (u, n) --------------------------------
    if state[t + _T_POS_XY] != 0.0:
        tx = state[t + _T_X]
        ty = state[t + _T_Y]
        if state[SH.F_MODE] != _MODE_POS or state[SH.F_X] != tx or state[SH.F_Y] != ty:
            _plan_position(state, tx, ty, v_xy, a_xy, jerk)
        ux, uy, v_al, v_cr, a_al, a_cr, w_al, w_cr = _in_frame(state, vx, vy, ax, ay)
        ex = tx - px
        ey = ty - py
        if not replan_turns:
            # the offset from a moving target: each channel gets the whole of the limits. Its
            # path need not be straight, and a target whose acceleration turns (a curve)
            # moves the offset across any frame fixed earlier, where a share planned from
            # the offset's own demands would be too small to bring it back.
            w_al = 1.0
            w_cr = 1.0
        elif w_cr > 0.0 and _settled(-ex * uy + ey * ux, v_cr, a_cr):
            # the cross-track channel is done (a turn at speed): the along-track one gets all
            # the limits again, instead of the share it had while the other one braked
            _plan_position(state, tx, ty, v_xy, a_xy, jerk)
            ux, uy, v_al, v_cr, a_al, a_cr, w_al, w_cr = _in_frame(state, vx, vy, ax, ay)
        # each channel's speed within its share and within what the other one leaves
        cap = min(w_al * v_xy, _room(v_xy, v_cr, a_cr, w_cr * jerk))
        j_al = position_jerk(ex * ux + ey * uy, v_al, a_al,
                             cap, cap, w_al * a_xy, w_al * a_xy, w_al * jerk, h)
        cap = min(w_cr * v_xy, _room(v_xy, v_al, a_al, w_al * jerk))
        j_cr = position_jerk(-ex * uy + ey * ux, v_cr, a_cr,
                             cap, cap, w_cr * a_xy, w_cr * a_xy, w_cr * jerk, h)
    else:
        gx = 0.0
        gy = 0.0
        if state[t + _T_VEL_XY] != 0.0:
            gx = state[t + _T_VX]
            gy = state[t + _T_VY]
        n = math.hypot(gx, gy)
        k = v_xy / n if n > v_xy else 1.0
        vtx = gx * k
        vty = gy * k
        if state[SH.F_MODE] != _MODE_VEL or state[SH.F_X] != gx or state[SH.F_Y] != gy:
            _plan_velocity(state, gx, gy, vtx, vty, v_xy, a_xy, jerk)
        ux, uy, v_al, v_cr, a_al, a_cr, w_al, w_cr = _in_frame(state, vx, vy, ax, ay)
        if replan_turns and w_cr > 0.0 and _settled(-vtx * uy + vty * ux - v_cr, 0.0, a_cr):
            _plan_velocity(state, gx, gy, vtx, vty, v_xy, a_xy, jerk)  # (as for a position target)
            ux, uy, v_al, v_cr, a_al, a_cr, w_al, w_cr = _in_frame(state, vx, vy, ax, ay)
        # each channel's goal within what the other one leaves of the cruise speed
        cap = _room(v_xy, v_cr, a_cr, w_cr * jerk)
        j_al = velocity_jerk(_clamp(vtx * ux + vty * uy, -cap, cap), v_al, a_al,
                             w_al * a_xy, w_al * a_xy, w_al * jerk, h)
        cap = _room(v_xy, v_al, a_al, w_al * jerk)
        j_cr = velocity_jerk(_clamp(-vtx * uy + vty * ux, -cap, cap), v_cr, a_cr,
                             w_cr * a_xy, w_cr * a_xy, w_cr * jerk, h)
    jx = j_al * ux - j_cr * uy
    jy = j_al * uy + j_cr * ux

    # --- vertical ---------------------------------------------------------------------
    vz = state[SH.VZ]
    az = state[SH.AZ]
    if state[t + _T_POS_Z] != 0.0:
        jz = position_jerk(state[t + _T_Z] - state[SH.Z], vz, az, v_up, v_dn, a_up, a_dn, jerk, h)
    else:
        gz = state[t + _T_VZ] if state[t + _T_VEL_Z] != 0.0 else 0.0
        jz = velocity_jerk(_clamp(gz, -v_dn, v_up), vz, az, a_up, a_dn, jerk, h)

    # --- yaw --------------------------------------------------------------------------
    psi = state[SH.PSI]
    dpsi = state[SH.DPSI]
    ddpsi = state[SH.DDPSI]
    if state[t + _T_YAW] != 0.0:
        jpsi = position_jerk(wrap_pi(state[t + _T_PSI] - psi), dpsi, ddpsi,
                             y_rate, y_rate, y_acc, y_acc, y_jerk, h)
    else:
        g = state[t + _T_DPSI] if state[t + _T_YAW_RATE] != 0.0 else 0.0
        jpsi = velocity_jerk(_clamp(g, -y_rate, y_rate), dpsi, ddpsi, y_acc, y_acc, y_jerk, h)

    # --- exact integration over the tick ----------------------------------------------
    dx, vx1, ax1 = _ramp(vx, ax, jx, h)
    dy, vy1, ay1 = _ramp(vy, ay, jy, h)
    dz, vz1, az1 = _ramp(vz, az, jz, h)
    dp, dpsi1, ddpsi1 = _ramp(dpsi, ddpsi, jpsi, h)
    x1 = px + dx
    y1 = py + dy
    z1 = state[SH.Z] + dz
    psi1 = psi + dp
    if math.isfinite(x1 + y1 + z1 + vx1 + vy1 + vz1 + ax1 + ay1 + az1 + psi1 + dpsi1 + ddpsi1):
        state[SH.X] = x1
        state[SH.Y] = y1
        state[SH.Z] = z1
        state[SH.VX] = vx1
        state[SH.VY] = vy1
        state[SH.VZ] = vz1
        state[SH.AX] = ax1
        state[SH.AY] = ay1
        state[SH.AZ] = az1
        state[SH.PSI] = psi1
        state[SH.DPSI] = dpsi1
        state[SH.DDPSI] = ddpsi1
    else:  # overflow with absurd (finite) targets: keep the reference, plan afresh
        status |= _ST_NUMERIC
        state[SH.F_MODE] = _MODE_NONE
    _write_out(state, out)
    return status


# --- Python helpers (not kernels) ------------------------------------------------------


def default_limits(**overrides: float) -> np.ndarray:
    """A limits array with the PX4 defaults (SI units); ``overrides`` by :class:`LIM` name."""
    lim = np.zeros(N_LIM)
    lim[LIM.CRUISE_XY] = 5.0
    lim[LIM.VEL_UP] = 3.0
    lim[LIM.VEL_DN] = 1.5
    lim[LIM.ACC_XY] = 3.0
    lim[LIM.ACC_UP] = 4.0
    lim[LIM.ACC_DN] = 3.0
    lim[LIM.JERK] = 4.0
    lim[LIM.TILT] = math.radians(45.0)
    lim[LIM.YAW_RATE] = math.radians(45.0)
    lim[LIM.YAW_ACC] = math.radians(60.0)
    lim[LIM.YAW_JERK] = math.radians(240.0)
    lim[LIM.SHAPING] = 1.0
    for name, value in overrides.items():
        lim[LIM[name]] = value
    return lim


def new_state(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0) -> np.ndarray:
    """A shaper state at rest at (x, y, z), yaw ``psi``."""
    state = np.zeros(N_SH)
    reset(state, x, y, z, 0.0, 0.0, 0.0, psi)
    return state


def make_target(
    pos: tuple[float, float, float] | None = None,
    vel: tuple[float, float, float] | None = None,
    acc: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: float | None = None,
    yaw_rate: float | None = None,
    yaw_acc: float = 0.0,
) -> np.ndarray:
    """A target array: the given fields flagged as used (the others zero, not flagged)."""
    tg = np.zeros(N_TG)
    if pos is not None:
        tg[TG.POS_XY] = tg[TG.POS_Z] = 1.0
        tg[TG.X : TG.Z + 1] = pos
    if vel is not None:
        tg[TG.VEL_XY] = tg[TG.VEL_Z] = 1.0
        tg[TG.VX : TG.VZ + 1] = vel
    tg[TG.AX : TG.AZ + 1] = acc
    if yaw is not None:
        tg[TG.YAW] = 1.0
        tg[TG.PSI] = yaw
    if yaw_rate is not None:
        tg[TG.YAW_RATE] = 1.0
        tg[TG.DPSI] = yaw_rate
    tg[TG.DDPSI] = yaw_acc
    return tg
