"""The flight controller's tick: the whole cascade, top to bottom, once per 1 kHz tick.

    sensor sample  -> validity check (NaN/inf never reaches the mixer)
    reference      -> land detector (idle on the ground, adaptation frozen)
                   -> position law (CTL_TYPE 0: BSMC, eqs 57-66; 1: the PX4-style position P
                      and velocity PID of fcu.control.cascade; 2-5: BS, ISMC, 2-SMC or
                      GFTSMC of fcu.control.laws per axis), every POS_RATE_HZ tick
                   -> safety layer and decoupling (eqs 15-16), shared
                   -> U1 from the held vertical demand and the current attitude (eq 66)
    attitude input -> (in place of) phi_d, theta_d and / or U1, its rates integrated
                   -> command filter on phi_d, theta_d
                   -> attitude law (0: ANFTSMC, eqs 30-52; 1: attitude P and rate PID;
                      2-5: the same law as the position's, per axis), yaw wrap-aware
                   -> mixer (inverse of eq 9, desaturation) -> four rotor speeds
                   -> adaptation (eq 52), the cascade's integrals or the laws' states, on the axes the mixer
                      delivered

State lives in a flat array laid out by :class:`CS`; the gains in the parameter array
of :data:`fcu.control.params.P`. Nothing here knows about clocks, MAVLink or the plant: time
comes in as ``dt``, the vehicle as a sensor sample (layout :class:`sim.state.S`) and the
target as a reference row (layout :class:`sim.state.R`).

Yaw: the yaw error is wrapped into (-pi, pi], and the desired yaw used by the
decoupling is unwrapped next to the measured one, so a command from 179 deg to -179 deg
turns 2 deg and neither |e|^(p/q), varpi nor a2_hat winds up on a long way round.

Invalid samples (any NaN or infinity): the last rotor command is held for FS_HOLD_T,
then the failsafe latches (until the next arming). While samples stay invalid the
failsafe spins all rotors equally at FS_THR_FRAC of the hover thrust (no torque, a slow
level sink); once samples are valid again it descends at FS_DESC_SPD over the point
where they came back, and lands. Every state is reported in the returned status bits.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from sim import dynamics
from sim.jit import dependency, jit_for
from sim.state import R, S

from . import attitude, cascade, cmdfilter, laws, mixer, position
from .params import ATT_BASE, ATT_OFFSET, P

kernel = jit_for(globals())
_dyn = dependency(globals(), dynamics)
_cas = dependency(globals(), cascade)
_pos = dependency(globals(), position)
_att = dependency(globals(), attitude)
_cf = dependency(globals(), cmdfilter)
_mix = dependency(globals(), mixer)
_laws = dependency(globals(), laws)
euler_drift = _dyn.euler_drift
rho_coefficients = _dyn.rho_coefficients
wrap_pi = _dyn.wrap_pi
position_demand = _pos.position_demand
collective_thrust = _pos.collective_thrust
hover_thrust_step = _pos.hover_thrust_step
axis_torque = _att.axis_torque
branch_coefficients = _att.branch_coefficients
adapt = _att.adapt
filter_step = _cf.filter_step
mix = _mix.mix
demand_from_nabla = _pos.demand_from_nabla
velocity_pid = _cas.velocity_pid
limit_horizontal = _cas.limit_horizontal
rate_pid = _cas.rate_pid
rate_limits = _cas.rate_limits
law_axis = _laws.law_axis
group_bases = _laws.group_bases


class CS(enum.IntEnum):
    """Controller state array."""

    ARMED = 0
    ON_GROUND = 1
    LAND_TIMER = 2
    HOME_Z = 3
    TICK = 4
    STATUS = 5
    BAD_T = 6
    FAILSAFE = 7
    FS_SET = 8
    FS_X = 9
    FS_Y = 10
    FS_Z = 11
    FS_PSI = 12
    CF_PHI = 13  # command filter state: phi_c, phi_c'
    CF_DPHI = 14
    CF_THETA = 15
    CF_DTHETA = 16
    CF_DDPHI = 17  # and its second derivatives (for the log)
    CF_DDTHETA = 18
    NABLA_X = 19  # held outputs of the position stage
    NABLA_Y = 20
    NABLA_Z = 21
    PHI_D = 22
    THETA_D = 23
    PSI_D = 24  # desired yaw, unwrapped next to the measured one
    A_HAT = 25  # 9 entries: roll a1 a2 a3, pitch a1 a2 a3, yaw a1 a2 a3
    W1 = 34  # last rotor speeds applied (rad/s)
    W2 = 35
    W3 = 36
    W4 = 37
    U1 = 38  # commanded wrench
    U_PHI = 39
    U_THETA = 40
    U_PSI = 41
    U1_ACH = 42  # wrench the mixer achieved
    U_PHI_ACH = 43
    U_THETA_ACH = 44
    U_PSI_ACH = 45
    SIGMA_PHI = 46
    SIGMA_THETA = 47
    SIGMA_PSI = 48
    #: the attitude input (:func:`command_attitude`): which parts come from it (bits of
    #: :class:`AttitudeInput`), the commanded roll and pitch (rad, inside Euler angles) with
    #: their rates (rad/s, integrated every tick), and the commanded collective (N)
    ATT_MODE = 49
    ATT_PHI = 50
    ATT_THETA = 51
    ATT_DPHI = 52
    ATT_DTHETA = 53
    ATT_U1 = 54
    #: the PX4-style cascade (CTL_TYPE 1, fcu.control.cascade): the velocity PID's integrals
    #: and last measured velocities, the rate PID's integrals, last rates and last errors
    VI_X = 55
    VI_Y = 56
    VI_Z = 57
    V_PREV_X = 58
    V_PREV_Y = 59
    V_PREV_Z = 60
    RI_PHI = 61
    RI_THETA = 62
    RI_PSI = 63
    RATE_PREV_PHI = 64
    RATE_PREV_THETA = 65
    RATE_PREV_PSI = 66
    RATE_E_PHI = 67
    RATE_E_THETA = 68
    RATE_E_PSI = 69
    #: the four laws of the comparison (CTL_TYPE 2-5, fcu.control.laws): each axis' state
    #: (an error integral or the control itself) and, for the attitude, the rate to add
    #: once the mixer has delivered the axis; LAW_Z is also the BSMC's z integral (POS_Z_KI)
    LAW_X = 70
    LAW_Y = 71
    LAW_Z = 72
    LAW_PHI = 73
    LAW_THETA = 74
    LAW_PSI = 75
    LAW_RATE_PHI = 76
    LAW_RATE_THETA = 77
    LAW_RATE_PSI = 78
    #: the hover-thrust estimator (HTE_WN > 0): its vertical velocity (m/s, z-up) and its
    #: thrust gain VEH_MASS / m (1 at arming)
    HTE_VZ = 79
    HTE_GAIN = 80
    #: per attitude axis (roll, pitch, yaw: 6 entries each) the ANFTSMC's p, q and rho the
    #: constants below were computed from, then p/q and eqs 33-34's l1 and l2: a power and
    #: four divisions per axis a tick saved while the gains stay as they are
    ATT_CONST = 81
    ATT_CONST_END = 98  # the last of the 18 (so that N_CS covers them)


N_CS = max(int(m) for m in CS) + 1


class Status(enum.IntFlag):
    """Bits of the status a tick returns."""

    ARMED = 1
    ON_GROUND = 2
    SAMPLE_INVALID = 4
    HOLDING_OUTPUT = 8
    FAILSAFE = 16
    YAW_CUT = 32
    ROLL_PITCH_CUT = 64
    COLLECTIVE_SHIFTED = 128


class AttitudeInput(enum.IntFlag):
    """What the attitude input gives in place of the position stage's output."""

    ATTITUDE = 1  # roll and pitch (the position stage's phi_d, theta_d)
    THRUST = 2  # the collective U1 (else eq 66 from the vertical channel of the position stage)


#: the controllers by name, as ``--controller`` and the parameter CTL_TYPE choose them: the
#: paper's BSMC-ANFTSMC, the PX4-style cascade (fcu.control.cascade) and the four laws the
#: paper compares with (fcu.control.laws)
CONTROLLERS = {"anftsmc": 0, "px4": 1, "bs": laws.CTL_BS, "ismc": laws.CTL_ISMC, "2smc": laws.CTL_2SMC,
               "gftsmc": laws.CTL_GFTSMC}
CONTROLLER_NAMES = {number: name for name, number in CONTROLLERS.items()}  # CTL_TYPE -> name
_CTL_CASCADE = CONTROLLERS["px4"]
_CTL_LAWS = laws.CTL_BS  # this and above: fcu.control.laws
_CTL_2SMC = laws.CTL_2SMC
_AI_ATTITUDE = int(AttitudeInput.ATTITUDE)
_AI_THRUST = int(AttitudeInput.THRUST)
_ST_ARMED = int(Status.ARMED)
_ST_GROUND = int(Status.ON_GROUND)
_ST_INVALID = int(Status.SAMPLE_INVALID)
_ST_HOLD = int(Status.HOLDING_OUTPUT)
_ST_FS = int(Status.FAILSAFE)
_ST_YAW = int(Status.YAW_CUT)
_ST_RP = int(Status.ROLL_PITCH_CUT)
_ST_SHIFT = int(Status.COLLECTIVE_SHIFTED)
_A_HAT = int(CS.A_HAT)
_ATT_CONST = int(CS.ATT_CONST)
_VI_X = int(CS.VI_X)
_LAST_INTEGRAL = int(CS.LAW_RATE_PSI)
_W1 = int(CS.W1)
_BASE_R, _BASE_P, _BASE_Y = ATT_BASE
_O_ALPHA = ATT_OFFSET["ALPHA"]
_O_BETA = ATT_OFFSET["BETA"]
_O_P = ATT_OFFSET["P"]
_O_Q = ATT_OFFSET["Q"]
_O_RHO = ATT_OFFSET["RHO"]
_O_NU = ATT_OFFSET["NU"]
_O_G1 = ATT_OFFSET["GAM1"]
_O_A0 = ATT_OFFSET["A1_0"]
_O_AMAX = ATT_OFFSET["A1_MAX"]


@kernel
def _axis(cp, cs, base, axis, e, e_dot, ref_acc, drift, inertia):
    a = _A_HAT + 3 * axis
    c = _ATT_CONST + 6 * axis
    p = cp[base + _O_P]
    q = cp[base + _O_Q]
    rho = cp[base + _O_RHO]
    if cs[c] != p or cs[c + 1] != q or cs[c + 2] != rho:  # new gains (or a fresh state)
        cs[c] = p
        cs[c + 1] = q
        cs[c + 2] = rho
        cs[c + 3] = p / q
        cs[c + 4], cs[c + 5] = branch_coefficients(cs[c + 3], rho)
    return axis_torque(
        e, e_dot, ref_acc, drift, inertia,
        cp[base + _O_ALPHA], cp[base + _O_BETA], cs[c + 3], rho, cs[c + 4], cs[c + 5],
        cp[base + _O_NU], cs[a], cs[a + 1], cs[a + 2],
    )


@kernel
def _adapt_axis(cp, cs, base, axis, e, e_dot, sigma, dt):
    a = _A_HAT + 3 * axis
    g = base + _O_G1
    m = base + _O_AMAX
    cs[a], cs[a + 1], cs[a + 2] = adapt(
        cs[a], cs[a + 1], cs[a + 2], e, e_dot, sigma,
        cp[g], cp[g + 1], cp[g + 2], dt, cp[P.ATT_BOUNDED] != 0.0,
        cp[m], cp[m + 1], cp[m + 2],
    )


@kernel
def reset_adaptation(cp, cs):
    """a_hat back to its declared initial values (done at every arming)."""
    for axis, base in enumerate((_BASE_R, _BASE_P, _BASE_Y)):
        for j in range(3):
            cs[_A_HAT + 3 * axis + j] = cp[base + _O_A0 + j]


@kernel
def arm(cp, cs, sample, home_z, landed):
    """Arm: reset adaptation, filter and failsafe; ``landed`` says the vehicle stands on
    the ground at height ``home_z`` (m, z-up)."""
    cs[:] = 0.0
    cs[CS.ARMED] = 1.0
    cs[CS.ON_GROUND] = 1.0 if landed else 0.0
    cs[CS.HOME_Z] = home_z
    reset_adaptation(cp, cs)
    _reset_filter(cs, sample)
    _reset_cascade(cs, sample)
    cs[CS.NABLA_Z] = cp[P.VEH_G]
    cs[CS.PSI_D] = sample[S.PSI]
    cs[CS.HTE_VZ] = sample[S.VZ]
    cs[CS.HTE_GAIN] = 1.0


@kernel
def command_attitude(cp, cs, mode, phi, theta, dphi, dtheta, u1):
    """The attitude input: roll and pitch (rad) moving at (dphi, dtheta) rad/s between
    calls, and the collective U1 (N), used as ``mode`` (:class:`AttitudeInput` bits) says;
    mode 0 gives control back to the position stage. With the safety layer on, roll and
    pitch are held within SAF_TILT_MAX."""
    cs[CS.ATT_MODE] = mode
    limit = cp[P.SAF_TILT_MAX] if cp[P.SAF_ENABLE] != 0.0 else 1.5
    cs[CS.ATT_PHI] = min(max(phi, -limit), limit)
    cs[CS.ATT_THETA] = min(max(theta, -limit), limit)
    cs[CS.ATT_DPHI] = dphi
    cs[CS.ATT_DTHETA] = dtheta
    cs[CS.ATT_U1] = max(u1, 0.0)


@kernel
def disarm(cs):
    cs[CS.ARMED] = 0.0
    for i in range(4):
        cs[_W1 + i] = 0.0


@kernel
def _reset_cascade(cs, sample):
    """The integrals (the cascade's and the laws') to zero, the cascade's last measurements
    to the sample's (no derivative kick)."""
    for i in range(_VI_X, _LAST_INTEGRAL + 1):
        cs[i] = 0.0
    cs[CS.V_PREV_X] = sample[S.VX]
    cs[CS.V_PREV_Y] = sample[S.VY]
    cs[CS.V_PREV_Z] = sample[S.VZ]
    cs[CS.RATE_PREV_PHI] = sample[S.DPHI]
    cs[CS.RATE_PREV_THETA] = sample[S.DTHETA]
    cs[CS.RATE_PREV_PSI] = sample[S.DPSI]


@kernel
def _reset_filter(cs, sample):
    cs[CS.CF_PHI] = sample[S.PHI]
    cs[CS.CF_THETA] = sample[S.THETA]
    cs[CS.CF_DPHI] = 0.0
    cs[CS.CF_DTHETA] = 0.0
    cs[CS.CF_DDPHI] = 0.0
    cs[CS.CF_DDTHETA] = 0.0
    cs[CS.PHI_D] = sample[S.PHI]
    cs[CS.THETA_D] = sample[S.THETA]


@kernel
def _output_equal(cp, cs, w, w_out):
    """All four rotors at ``w`` rad/s, recorded as applied."""
    for i in range(4):
        cs[_W1 + i] = w
        w_out[i] = w
    s = w * w
    cs[CS.U1] = cp[P.VEH_B] * 4.0 * s
    cs[CS.U1_ACH] = cs[CS.U1]
    cs[CS.U_PHI] = 0.0
    cs[CS.U_THETA] = 0.0
    cs[CS.U_PSI] = 0.0
    cs[CS.U_PHI_ACH] = 0.0
    cs[CS.U_THETA_ACH] = 0.0
    cs[CS.U_PSI_ACH] = 0.0


@kernel
def _sample_valid(sample):
    for i in range(12):
        if not math.isfinite(sample[i]):
            return False
    return True


@kernel
def _cascade_position(cp, cs, rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, sample, psi, dt, acc_max):
    """The cascade's position P and velocity PID (fcu.control.cascade), then the shared
    safety and decoupling. The integrals grow while the demand is not cut by the tilt limit."""
    vsx, vsy = limit_horizontal(cp[P.MPC_XY_P] * (rx - sample[S.PX]) + rvx,
                                cp[P.MPC_XY_P] * (ry - sample[S.PY]) + rvy, cp[P.MPC_XY_VEL_MAX])
    vsz = min(max(cp[P.MPC_Z_P] * (rz - sample[S.PZ]) + rvz, -cp[P.MPC_Z_VEL_MAX_DN]), cp[P.MPC_Z_VEL_MAX_UP])
    kp, ki, kd = cp[P.MPC_XY_VEL_P_ACC], cp[P.MPC_XY_VEL_I_ACC], cp[P.MPC_XY_VEL_D_ACC]
    ax, ex = velocity_pid(vsx, sample[S.VX], cs[CS.V_PREV_X], cs[CS.VI_X], rax, kp, ki, kd, dt)
    ay, ey = velocity_pid(vsy, sample[S.VY], cs[CS.V_PREV_Y], cs[CS.VI_Y], ray, kp, ki, kd, dt)
    az, ez = velocity_pid(vsz, sample[S.VZ], cs[CS.V_PREV_Z], cs[CS.VI_Z], raz, cp[P.MPC_Z_VEL_P_ACC],
                          cp[P.MPC_Z_VEL_I_ACC], cp[P.MPC_Z_VEL_D_ACC], dt)
    cs[CS.V_PREV_X] = sample[S.VX]
    cs[CS.V_PREV_Y] = sample[S.VY]
    cs[CS.V_PREV_Z] = sample[S.VZ]
    demand = demand_from_nabla(cp, ax, ay, az + cp[P.VEH_G], psi, acc_max)
    if demand.nabla_x_m_s2 == ax and demand.nabla_y_m_s2 == ay:  # (anti-windup: not cut by the tilt limit)
        cs[CS.VI_X] += ex * dt
        cs[CS.VI_Y] += ey * dt
    if demand.nabla_z_m_s2 == az + cp[P.VEH_G]:
        cs[CS.VI_Z] += ez * dt
    return demand


@kernel
def _law_position(ctl, cp, cs, rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, sample, psi, dt, acc_max):
    """One of the comparison's laws (fcu.control.laws) on x, y and z, then the shared safety
    and decoupling; each axis' state advances where the demand was not cut."""
    b_xy, b_z, _, _ = group_bases(ctl)
    ax, rate_x = law_axis(ctl, cp, b_xy, rx - sample[S.PX], rvx - sample[S.VX], rax, 0.0, cs[CS.LAW_X])
    ay, rate_y = law_axis(ctl, cp, b_xy, ry - sample[S.PY], rvy - sample[S.VY], ray, 0.0, cs[CS.LAW_Y])
    az, rate_z = law_axis(ctl, cp, b_z, rz - sample[S.PZ], rvz - sample[S.VZ], raz, 0.0, cs[CS.LAW_Z])
    g = cp[P.VEH_G]
    demand = demand_from_nabla(cp, ax, ay, az + g, psi, acc_max)
    if ctl == _CTL_2SMC:  # the state is the control: it goes on from the demand delivered
        cs[CS.LAW_X] = demand.nabla_x_m_s2 + rate_x * dt
        cs[CS.LAW_Y] = demand.nabla_y_m_s2 + rate_y * dt
        cs[CS.LAW_Z] = demand.nabla_z_m_s2 - g + rate_z * dt
        return demand
    if demand.nabla_x_m_s2 == ax and demand.nabla_y_m_s2 == ay:
        cs[CS.LAW_X] += rate_x * dt
        cs[CS.LAW_Y] += rate_y * dt
    if demand.nabla_z_m_s2 == az + g:
        cs[CS.LAW_Z] += rate_z * dt
    return demand


@kernel
def _law_attitude(ctl, cp, cs, e_phi, ed_phi, dd_phi, f_phi, e_th, ed_th, dd_th, f_theta, e_psi, ed_psi, dd_psi,
                  f_psi):
    """One of the comparison's laws on roll, pitch and yaw: three torques (N m); the states'
    rates are kept for after the mixer."""
    _, _, b_rp, b_yaw = group_bases(ctl)
    a_phi, cs[CS.LAW_RATE_PHI] = law_axis(ctl, cp, b_rp, e_phi, ed_phi, dd_phi, f_phi, cs[CS.LAW_PHI])
    a_th, cs[CS.LAW_RATE_THETA] = law_axis(ctl, cp, b_rp, e_th, ed_th, dd_th, f_theta, cs[CS.LAW_THETA])
    a_psi, cs[CS.LAW_RATE_PSI] = law_axis(ctl, cp, b_yaw, e_psi, ed_psi, dd_psi, f_psi, cs[CS.LAW_PSI])
    return cp[P.VEH_JX] * a_phi, cp[P.VEH_JY] * a_th, cp[P.VEH_JZ] * a_psi


@kernel
def _cascade_attitude(cp, cs, e_phi, dphi_c, dphi, e_th, dth_c, dtheta, e_psi, rdpsi, dpsi, dt):
    """The cascade's attitude P and rate PID: three torques (N m); the rate errors are kept
    for the integrals, which grow after the mixer (on the axes it delivered)."""
    r_max, p_max, y_max = rate_limits(cp)
    u_phi, e_r = rate_pid(e_phi, dphi_c, dphi, cs[CS.RATE_PREV_PHI], cs[CS.RI_PHI], cp[P.MC_ROLL_P], r_max,
                          cp[P.MC_ROLLRATE_P], cp[P.MC_ROLLRATE_I], cp[P.MC_ROLLRATE_D], cp[P.VEH_JX], dt)
    u_th, e_p = rate_pid(e_th, dth_c, dtheta, cs[CS.RATE_PREV_THETA], cs[CS.RI_THETA], cp[P.MC_PITCH_P], p_max,
                         cp[P.MC_PITCHRATE_P], cp[P.MC_PITCHRATE_I], cp[P.MC_PITCHRATE_D], cp[P.VEH_JY], dt)
    u_psi, e_y = rate_pid(e_psi, rdpsi, dpsi, cs[CS.RATE_PREV_PSI], cs[CS.RI_PSI], cp[P.MC_YAW_P], y_max,
                          cp[P.MC_YAWRATE_P], cp[P.MC_YAWRATE_I], cp[P.MC_YAWRATE_D], cp[P.VEH_JZ], dt)
    cs[CS.RATE_E_PHI] = e_r
    cs[CS.RATE_E_THETA] = e_p
    cs[CS.RATE_E_PSI] = e_y
    cs[CS.RATE_PREV_PHI] = dphi
    cs[CS.RATE_PREV_THETA] = dtheta
    cs[CS.RATE_PREV_PSI] = dpsi
    return u_phi, u_th, u_psi


@kernel
def tick(cp, cs, sample, ref, dt, w_out):
    """One control tick: reads sample and ref, updates cs, writes four rotor speeds
    (rad/s) into ``w_out`` and returns the status bits."""
    k = int(cs[CS.TICK])
    cs[CS.TICK] = k + 1
    status = 0
    armed = cs[CS.ARMED] != 0.0
    if armed:
        status |= _ST_ARMED

    # --- validity: a bad sample never reaches the mixer -------------------------
    if not _sample_valid(sample):
        status |= _ST_INVALID
        cs[CS.BAD_T] += dt
        if cs[CS.FAILSAFE] == 0.0 and cs[CS.BAD_T] <= cp[P.FS_HOLD_T]:
            status |= _ST_HOLD
            for i in range(4):
                w_out[i] = cs[_W1 + i]
        else:
            cs[CS.FAILSAFE] = 1.0
            status |= _ST_FS
            w = 0.0
            if armed:
                w = math.sqrt(cp[P.FS_THR_FRAC] * cp[P.VEH_MASS] * cp[P.VEH_G] / (4.0 * cp[P.VEH_B]))
                w = min(max(w, cp[P.MIX_W_MIN]), cp[P.MIX_W_MAX])
            _output_equal(cp, cs, w, w_out)
        cs[CS.STATUS] = status
        return status
    cs[CS.BAD_T] = 0.0

    if not armed:
        _output_equal(cp, cs, 0.0, w_out)
        cs[CS.STATUS] = status
        return status

    # --- the reference: as given, or the failsafe descent -------------------------
    rx = ref[R.X]
    ry = ref[R.Y]
    rz = ref[R.Z]
    rvx = ref[R.VX]
    rvy = ref[R.VY]
    rvz = ref[R.VZ]
    rax = ref[R.AX]
    ray = ref[R.AY]
    raz = ref[R.AZ]
    rpsi = ref[R.PSI]
    rdpsi = ref[R.DPSI]
    rddpsi = ref[R.DDPSI]
    if cs[CS.FAILSAFE] != 0.0:
        status |= _ST_FS
        if cs[CS.FS_SET] == 0.0:
            cs[CS.FS_SET] = 1.0
            cs[CS.FS_X] = sample[S.PX]
            cs[CS.FS_Y] = sample[S.PY]
            cs[CS.FS_Z] = sample[S.PZ]
            cs[CS.FS_PSI] = sample[S.PSI]
        floor = cs[CS.HOME_Z] - 0.1
        rvz = 0.0
        if cs[CS.FS_Z] > floor:
            cs[CS.FS_Z] = max(cs[CS.FS_Z] - cp[P.FS_DESC_SPD] * dt, floor)
            rvz = -cp[P.FS_DESC_SPD]
        rx = cs[CS.FS_X]
        ry = cs[CS.FS_Y]
        rz = cs[CS.FS_Z]
        rvx = 0.0
        rvy = 0.0
        rax = 0.0
        ray = 0.0
        raz = 0.0
        rpsi = cs[CS.FS_PSI]
        rdpsi = 0.0
        rddpsi = 0.0

    # --- the attitude input, if any (never in the failsafe): integrate its rates ----------
    att = int(cs[CS.ATT_MODE]) if cs[CS.FAILSAFE] == 0.0 else 0
    if att & _AI_ATTITUDE:
        limit = cp[P.SAF_TILT_MAX] if cp[P.SAF_ENABLE] != 0.0 else 1.5
        cs[CS.ATT_PHI] = min(max(cs[CS.ATT_PHI] + cs[CS.ATT_DPHI] * dt, -limit), limit)
        cs[CS.ATT_THETA] = min(max(cs[CS.ATT_THETA] + cs[CS.ATT_DTHETA] * dt, -limit), limit)

    # --- land detector (its weight from the hover-thrust estimate, when on) ---------
    mass = cp[P.VEH_MASS]
    if cp[P.HTE_WN] > 0.0:
        mass /= cs[CS.HTE_GAIN]
    home = cs[CS.HOME_Z]
    ref_on_ground = rz - home <= cp[P.LND_ALT_MAX] and rvz <= 0.0
    if att & _AI_THRUST:  # a commanded collective: on the ground while it is low
        ref_on_ground = cs[CS.ATT_U1] <= cp[P.LND_THR_FRAC] * mass * cp[P.VEH_G]
    lifting_off = False
    if cs[CS.ON_GROUND] != 0.0:
        if not ref_on_ground:
            cs[CS.ON_GROUND] = 0.0
            cs[CS.LAND_TIMER] = 0.0
            lifting_off = True
    else:
        vx = sample[S.VX]
        vy = sample[S.VY]
        vz = sample[S.VZ]
        still = (
            sample[S.PZ] - home <= cp[P.LND_ALT_MAX]
            and math.sqrt(vx * vx + vy * vy + vz * vz) <= cp[P.LND_VEL_MAX]
        )
        # low thrust: the last commanded collective is below LND_THR_FRAC of the weight (a
        # vehicle hovering just above the ground is not landed however still it is)
        low_thrust = cs[CS.U1] <= cp[P.LND_THR_FRAC] * mass * cp[P.VEH_G]
        if still and ref_on_ground and low_thrust:
            cs[CS.LAND_TIMER] += dt
            if cs[CS.LAND_TIMER] >= cp[P.LND_TIME]:
                cs[CS.ON_GROUND] = 1.0
        else:
            cs[CS.LAND_TIMER] = 0.0
    psi = sample[S.PSI]
    cs[CS.PSI_D] = psi + wrap_pi(rpsi - psi)
    if cs[CS.ON_GROUND] != 0.0:
        status |= _ST_GROUND
        _reset_filter(cs, sample)
        _reset_cascade(cs, sample)
        cs[CS.NABLA_X] = 0.0
        cs[CS.NABLA_Y] = 0.0
        cs[CS.NABLA_Z] = cp[P.VEH_G]
        cs[CS.HTE_VZ] = sample[S.VZ]
        idle = min(max(cp[P.MIX_W_IDLE], cp[P.MIX_W_MIN]), cp[P.MIX_W_MAX])
        _output_equal(cp, cs, idle, w_out)
        cs[CS.STATUS] = status
        return status

    # --- hover-thrust estimator: the mass eq 66 uses ------------------------------
    if cp[P.HTE_WN] > 0.0:
        # the ground may carry part of the weight while the vehicle is near it and not
        # climbing away from it: hold (a take-off is learnt from its first centimetre)
        if (sample[S.PZ] - home <= cp[P.LND_ALT_MAX] and sample[S.VZ] <= cp[P.LND_VEL_MAX]) or lifting_off:
            cs[CS.HTE_VZ] = sample[S.VZ]
        else:
            accel_model = cs[CS.U1_ACH] * math.cos(sample[S.PHI]) * math.cos(sample[S.THETA]) / cp[P.VEH_MASS]
            cs[CS.HTE_VZ], cs[CS.HTE_GAIN] = hover_thrust_step(
                cs[CS.HTE_VZ], cs[CS.HTE_GAIN], sample[S.VZ], accel_model, cp[P.HTE_WN], cp[P.HTE_ZETA],
                cp[P.VEH_G], dt)
            mass = cp[P.VEH_MASS] / cs[CS.HTE_GAIN]

    # --- position stage (at POS_RATE_HZ), U1 every tick ----------------------------
    divider = max(1, int(round(1.0 / (cp[P.POS_RATE_HZ] * dt))))
    if k % divider == 0 or lifting_off:
        acc_max = 4.0 * cp[P.VEH_B] * cp[P.MIX_W_MAX] * cp[P.MIX_W_MAX] / mass
        psi_dec = psi if cp[P.DEC_YAW_MEAS] != 0.0 else cs[CS.PSI_D]
        ctl = int(cp[P.CTL_TYPE])
        if ctl == _CTL_CASCADE:
            demand = _cascade_position(cp, cs, rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, sample, psi_dec,
                                       divider * dt, acc_max)
        elif ctl >= _CTL_LAWS:
            demand = _law_position(ctl, cp, cs, rx, ry, rz, rvx, rvy, rvz, rax, ray, raz, sample, psi_dec,
                                   divider * dt, acc_max)
        else:
            demand = position_demand(
                cp, rx, ry, rz, rvx, rvy, rvz, rax, ray, raz,
                sample[S.PX], sample[S.VX], sample[S.PY], sample[S.VY], sample[S.PZ], sample[S.VZ],
                psi_dec, cs[CS.LAW_Z], acc_max,
            )
            # POS_Z_KI's integral, frozen while the vertical demand sits on its floor
            if cp[P.POS_Z_KI] != 0.0 and not (cp[P.SAF_ENABLE] != 0.0 and demand.nabla_z_m_s2 <= cp[P.SAF_NZ_MIN]):
                cs[CS.LAW_Z] += (rz - sample[S.PZ]) * divider * dt
        cs[CS.NABLA_X] = demand.nabla_x_m_s2
        cs[CS.NABLA_Y] = demand.nabla_y_m_s2
        cs[CS.NABLA_Z] = demand.nabla_z_m_s2
        cs[CS.PHI_D] = demand.phi_d_rad
        cs[CS.THETA_D] = demand.theta_d_rad
    if att & _AI_ATTITUDE:
        cs[CS.PHI_D] = cs[CS.ATT_PHI]
        cs[CS.THETA_D] = cs[CS.ATT_THETA]
    if att & _AI_THRUST:
        u1 = cs[CS.ATT_U1]
    else:
        u1 = collective_thrust(cp, mass, cs[CS.NABLA_Z], sample[S.PHI], sample[S.THETA])

    # --- command filter ----------------------------------------------------------
    if cp[P.CF_ENABLE] != 0.0:
        wn = cp[P.CF_WN]
        zeta = cp[P.CF_ZETA]
        phi_c, dphi_c, ddphi_c = filter_step(cs[CS.CF_PHI], cs[CS.CF_DPHI], cs[CS.PHI_D], wn, zeta, dt)
        th_c, dth_c, ddth_c = filter_step(cs[CS.CF_THETA], cs[CS.CF_DTHETA], cs[CS.THETA_D], wn, zeta, dt)
    else:
        phi_c = cs[CS.PHI_D]
        th_c = cs[CS.THETA_D]
        dphi_c = 0.0
        dth_c = 0.0
        ddphi_c = 0.0
        ddth_c = 0.0
    cs[CS.CF_PHI] = phi_c
    cs[CS.CF_DPHI] = dphi_c
    cs[CS.CF_DDPHI] = ddphi_c
    cs[CS.CF_THETA] = th_c
    cs[CS.CF_DTHETA] = dth_c
    cs[CS.CF_DDTHETA] = ddth_c

    # --- attitude stage ------------------------------------------------------------
    w_tilde = cs[CS.W2] + cs[CS.W4] - cs[CS.W1] - cs[CS.W3]
    dphi = sample[S.DPHI]
    dtheta = sample[S.DTHETA]
    dpsi = sample[S.DPSI]
    rho = rho_coefficients(cp[P.VEH_JX], cp[P.VEH_JY], cp[P.VEH_JZ], cp[P.VEH_JR], cp[P.VEH_MASS])
    f_phi, f_theta, f_psi = euler_drift(dphi, dtheta, dpsi, w_tilde, rho)
    e_phi = phi_c - sample[S.PHI]
    ed_phi = dphi_c - dphi
    e_th = th_c - sample[S.THETA]
    ed_th = dth_c - dtheta
    e_psi = cs[CS.PSI_D] - psi
    ed_psi = rdpsi - dpsi
    ctl = int(cp[P.CTL_TYPE])
    cascade_law = ctl == _CTL_CASCADE
    other_law = ctl >= _CTL_LAWS
    s_phi = s_th = s_psi = 0.0
    if cascade_law:
        u_phi, u_th, u_psi = _cascade_attitude(cp, cs, e_phi, dphi_c, dphi, e_th, dth_c, dtheta, e_psi, rdpsi,
                                               dpsi, dt)
    elif other_law:
        u_phi, u_th, u_psi = _law_attitude(ctl, cp, cs, e_phi, ed_phi, ddphi_c, f_phi, e_th, ed_th, ddth_c, f_theta,
                                           e_psi, ed_psi, rddpsi, f_psi)
    else:
        u_phi, s_phi = _axis(cp, cs, _BASE_R, 0, e_phi, ed_phi, ddphi_c, f_phi, cp[P.VEH_JX])
        u_th, s_th = _axis(cp, cs, _BASE_P, 1, e_th, ed_th, ddth_c, f_theta, cp[P.VEH_JY])
        u_psi, s_psi = _axis(cp, cs, _BASE_Y, 2, e_psi, ed_psi, rddpsi, f_psi, cp[P.VEH_JZ])

    # --- mixer ---------------------------------------------------------------------
    out = mix(u1, u_phi, u_th, u_psi, cp[P.VEH_B], cp[P.VEH_D], cp[P.VEH_ARM],
              cp[P.MIX_W_MIN], cp[P.MIX_W_MAX])
    w_out[0] = out.w1_rad_s
    w_out[1] = out.w2_rad_s
    w_out[2] = out.w3_rad_s
    w_out[3] = out.w4_rad_s
    for i in range(4):
        cs[_W1 + i] = w_out[i]
    cs[CS.U1] = u1
    cs[CS.U_PHI] = u_phi
    cs[CS.U_THETA] = u_th
    cs[CS.U_PSI] = u_psi
    cs[CS.U1_ACH] = out.u1_n
    cs[CS.U_PHI_ACH] = out.u_phi_nm
    cs[CS.U_THETA_ACH] = out.u_theta_nm
    cs[CS.U_PSI_ACH] = out.u_psi_nm
    cs[CS.SIGMA_PHI] = s_phi
    cs[CS.SIGMA_THETA] = s_th
    cs[CS.SIGMA_PSI] = s_psi

    # --- adaptation on the axes the mixer delivered (anti-windup) -------------------
    if ctl == _CTL_2SMC:  # the 2-SMC's state is the control: it goes on from the torques delivered
        cs[CS.LAW_PHI] = out.u_phi_nm / cp[P.VEH_JX]
        cs[CS.LAW_THETA] = out.u_theta_nm / cp[P.VEH_JY]
        cs[CS.LAW_PSI] = out.u_psi_nm / cp[P.VEH_JZ]
    if out.rp_scale >= 1.0:
        if cascade_law:
            cs[CS.RI_PHI] += cs[CS.RATE_E_PHI] * dt
            cs[CS.RI_THETA] += cs[CS.RATE_E_THETA] * dt
        elif other_law:
            cs[CS.LAW_PHI] += cs[CS.LAW_RATE_PHI] * dt
            cs[CS.LAW_THETA] += cs[CS.LAW_RATE_THETA] * dt
        else:
            _adapt_axis(cp, cs, _BASE_R, 0, e_phi, ed_phi, s_phi, dt)
            _adapt_axis(cp, cs, _BASE_P, 1, e_th, ed_th, s_th, dt)
    else:
        status |= _ST_RP
    if out.yaw_scale >= 1.0:
        if cascade_law:
            cs[CS.RI_PSI] += cs[CS.RATE_E_PSI] * dt
        elif other_law:
            cs[CS.LAW_PSI] += cs[CS.LAW_RATE_PSI] * dt
        else:
            _adapt_axis(cp, cs, _BASE_Y, 2, e_psi, ed_psi, s_psi, dt)
    else:
        status |= _ST_YAW
    if out.collective_shifted:
        status |= _ST_SHIFT
    cs[CS.STATUS] = status
    return status


def new_state() -> np.ndarray:
    """A disarmed controller state."""
    return np.zeros(N_CS)
