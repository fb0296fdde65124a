"""The controller's declared parameter set: every gain and limit, declared once.

Each parameter has a MAVLink-compatible id (at most 16 characters), a float32-exact
default, a unit, a range, a meaning and the paper equation it belongs to. Defaults are
Table 2 (gains) and Table 1 (the controller's model of the airframe), each rounded to
float32. The compiled controller reads them from a flat array laid out by :data:`P`;
docs, the command line and (later) the MAVLink parameter protocol all derive from
:data:`SPECS`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Iterator, Mapping

import numpy as np

from sim.errors import ConfigError
from sim.units import f32
from sim.vehicle import PAPER_VEHICLE, Vehicle


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    unit: str
    minimum: float
    maximum: float
    meaning: str
    eq: str = ""
    integer: bool = False


def _f(name, default, unit, lo, hi, meaning, eq=""):
    return ParamSpec(name, f32(default), unit, f32(lo), f32(hi), meaning, eq)


def _i(name, default, unit, lo, hi, meaning, eq=""):
    return ParamSpec(name, float(default), unit, float(lo), float(hi), meaning, eq, integer=True)


def _cascade_attitude_specs() -> list[ParamSpec]:
    """The PX4-style cascade's attitude P and rate PID gains, per axis, under PX4's names
    (the rate gains act on angular acceleration: fcu.control.cascade)."""
    out = []
    for axis, angle_p, rate_max, rate_p, rate_i in (("ROLL", 6.5, 220.0, 25.0, 10.0), ("PITCH", 6.5, 220.0, 25.0, 10.0),
                                                   ("YAW", 2.8, 200.0, 10.0, 5.0)):
        name = axis.lower()
        out += [
            _f(f"MC_{axis}_P", angle_p, "1/s", 0.0, 20.0, f"cascade: {name} angle P gain"),
            _f(f"MC_{axis}RATE_MAX", rate_max, "deg/s", 1.0, 1800.0, f"cascade: fastest {name} rate setpoint"),
            _f(f"MC_{axis}RATE_P", rate_p, "1/s", 0.0, 500.0,
               f"cascade: {name} rate P (angular acceleration per rate error)"),
            _f(f"MC_{axis}RATE_I", rate_i, "1/s^2", 0.0, 500.0, f"cascade: {name} rate I"),
            _f(f"MC_{axis}RATE_D", 0.0, "-", 0.0, 5.0, f"cascade: {name} rate D"),
        ]
    return out


#: The groups of axes the four laws of the comparison (fcu.control.laws) take gains for, with
#: the unit of each group's coordinate
LAW_GROUPS = (("XY", "m", "x and y"), ("Z", "m", "z"), ("RP", "rad", "roll and pitch"), ("YAW", "rad", "yaw"))

#: Per law (its parameter prefix): the fields of one group, in the order the law reads them,
#: each (field, unit with {u} for the group's coordinate, minimum, maximum, meaning, the
#: defaults for XY, Z, RP, YAW). The defaults put each law's linearised closed-loop poles
#: near the proposed controller's (docs/controller.md).
LAW_FIELDS: dict[str, tuple[tuple[str, str, float, float, str, tuple[float, float, float, float]], ...]] = {
    "BS": (
        ("C1", "1/s", 0.0, 1000.0, "backstepping gain c1 (the virtual control's)", (2.0, 2.5, 10.0, 10.0)),
        ("C2", "1/s", 0.0, 1000.0, "backstepping gain c2 (the second error's)", (3.0, 4.0, 38.0, 38.0)),
        ("LAM", "1/s^2", 0.0, 1000.0, "integral gain lambda (0: plain backstepping)", (0.0, 0.0, 0.0, 0.0)),
    ),
    "ISM": (
        ("LAM", "1/s", 0.0, 1000.0, "surface gain lambda (s = e' + 2 lambda e + lambda^2 int e)",
         (1.5, 2.0, 15.0, 15.0)),
        ("ETA", "1/s", 0.0, 1000.0, "proportional reaching gain eta", (3.0, 4.0, 30.0, 30.0)),
        ("K", "{u}/s^2", 0.0, 1000.0, "switching gain k", (0.5, 1.0, 5.0, 5.0)),
        ("PHI", "{u}/s", 1e-4, 100.0, "boundary layer of sat(s / phi)", (0.5, 0.5, 0.5, 0.5)),
    ),
    "SM2": (
        ("C", "1/s", 0.0, 1000.0, "first surface gain c (s = e' + c e)", (2.0, 2.5, 10.0, 10.0)),
        ("LAM", "1/s", 0.0, 1000.0, "second surface gain lambda (sigma = s' + lambda s)", (3.0, 4.0, 38.0, 38.0)),
        ("K1", "1/s", 0.0, 1000.0, "proportional reaching gain k1", (6.0, 8.0, 60.0, 60.0)),
        ("K2", "{u}/s^3", 0.0, 10000.0, "switching gain k2", (1.0, 2.0, 50.0, 50.0)),
        ("PHI", "{u}/s^2", 1e-4, 1000.0, "boundary layer of sat(sigma / phi)", (0.5, 0.5, 5.0, 5.0)),
    ),
    "GFT": (
        ("ALPHA", "1/s", 0.0, 1000.0, "linear surface gain alpha", (2.0, 2.5, 10.0, 10.0)),
        ("BETA", "{u}^(1-p/q)/s", 0.0, 1000.0, "terminal surface gain beta", (0.5, 0.5, 2.0, 2.0)),
        ("PHI", "1/s", 0.0, 1000.0, "proportional reaching gain phi", (3.0, 4.0, 38.0, 38.0)),
        ("GAMMA", "{u}^(1-p/q)/s^(2-p/q)", 0.0, 1000.0, "terminal reaching gain gamma", (0.5, 0.5, 5.0, 5.0)),
    ),
}

#: What each law is called where its parameters are listed
_LAW_TITLES = {"BS": "BS", "ISM": "ISMC", "SM2": "2-SMC", "GFT": "GFTSMC"}


def _law_specs() -> list[ParamSpec]:
    out = []
    for prefix, fields in LAW_FIELDS.items():
        for g, (group, coordinate, axes) in enumerate(LAW_GROUPS):
            for field, unit, lo, hi, meaning, defaults in fields:
                out.append(_f(f"{prefix}_{group}_{field}", defaults[g], unit.format(u=coordinate), lo, hi,
                              f"{_LAW_TITLES[prefix]}, {axes}: {meaning}"))
        if prefix == "GFT":
            out += [
                _i("GFT_P", 3, "-", 1, 99, "GFTSMC: terminal exponent numerator p (odd, p < q)"),
                _i("GFT_Q", 5, "-", 1, 99, "GFTSMC: terminal exponent denominator q (odd)"),
                _f("GFT_E_MIN", 1e-3, "m or rad", 1e-6, 1.0,
                   "GFTSMC: |e| is taken at least this in |e|^(p/q-1) (the terminal surface's singularity)"),
            ]
    return out


_V = PAPER_VEHICLE
_AXES = (("R", "roll"), ("P", "pitch"), ("Y", "yaw"))

#: Per-axis attitude parameters, in block order (same offsets in each axis block).
_ATT_FIELDS = (
    ("ALPHA", 20.222, "1/s", 0.0, 1000.0, "NFTSS linear gain alpha", "eq 30"),
    ("BETA", 3.9755, "rad^(1-p/q)/s", 0.0, 1000.0, "NFTSS terminal gain beta", "eq 30"),
    ("P", 3, "-", 1, 99, "terminal exponent numerator p (odd, p < q)", "eq 24"),
    ("Q", 5, "-", 1, 99, "terminal exponent denominator q (odd)", "eq 24"),
    ("RHO", 0.05, "rad", 1e-4, 1.0, "error threshold of the nonsingular branch", "eq 31"),
    ("NU", 3.0, "1/s", 0.0, 1000.0, "proportional reaching gain nu", "eq 39"),
    ("GAM1", 0.1, "1/s^2", 0.0, 100.0, "adaptation rate Gamma_1", "eq 52"),
    ("GAM2", 0.1, "1/(rad s^2)", 0.0, 100.0, "adaptation rate Gamma_2", "eq 52"),
    ("GAM3", 1e-5, "s^0", 0.0, 100.0, "adaptation rate Gamma_3", "eq 52"),
    ("A1_0", 0.0, "rad/s^2", 0.0, 1000.0, "initial a1_hat (at arming)", "eq 52"),
    ("A2_0", 0.0, "1/s^2", 0.0, 1000.0, "initial a2_hat (at arming)", "eq 52"),
    ("A3_0", 0.0, "1/rad", 0.0, 1000.0, "initial a3_hat (at arming)", "eq 52"),
    ("A1_MAX", 20.0, "rad/s^2", 0.0, 1e4, "projection bound of a1_hat", "eq 52"),
    ("A2_MAX", 50.0, "1/s^2", 0.0, 1e4, "projection bound of a2_hat", "eq 52"),
    ("A3_MAX", 50.0, "1/rad", 0.0, 1e4, "projection bound of a3_hat", "eq 52"),
)
_INT_ATT_FIELDS = {"P", "Q"}


def _attitude_specs() -> list[ParamSpec]:
    out = []
    for axis, axis_name in _AXES:
        for field, default, unit, lo, hi, meaning, eq in _ATT_FIELDS:
            make = _i if field in _INT_ATT_FIELDS else _f
            out.append(make(f"ATT_{axis}_{field}", default, unit, lo, hi, f"{axis_name}: {meaning}", eq))
    return out


def _position_specs() -> list[ParamSpec]:
    table = {"X": (5.9594, 0.1642, 4.5), "Y": (5.9594, 0.1642, 4.5), "Z": (20.0, 1.0, 10.0)}
    out = []
    for axis, (k1, k2, xi) in table.items():
        a = axis.lower()
        out.append(_f(f"POS_{axis}_K1", k1, "1/s", 0.0, 1000.0, f"{a}: backstepping gain K_{a}1", "eq 59"))
        out.append(_f(f"POS_{axis}_K2", k2, "1/s", 0.0, 1000.0, f"{a}: sliding gain K_{a}2", "eq 62"))
        out.append(_f(f"POS_{axis}_XI", xi, "m/s^2", 0.0, 1000.0, f"{a}: switching gain xi_{a}", "eq 63"))
    return out


SPECS: tuple[ParamSpec, ...] = tuple(
    [
        _f("VEH_MASS", _V.mass_kg, "kg", 0.01, 100.0, "controller's model: mass m", "Table 1"),
        _f("VEH_JX", _V.jx_kg_m2, "kg m^2", 1e-6, 10.0, "controller's model: inertia J_x", "Table 1"),
        _f("VEH_JY", _V.jy_kg_m2, "kg m^2", 1e-6, 10.0, "controller's model: inertia J_y", "Table 1"),
        _f("VEH_JZ", _V.jz_kg_m2, "kg m^2", 1e-6, 10.0, "controller's model: inertia J_z", "Table 1"),
        _f("VEH_ARM", _V.arm_m, "m", 0.01, 5.0, "controller's model: arm length l", "Table 1"),
        _f("VEH_B", _V.thrust_coeff_n_s2, "N s^2", 1e-9, 1e-2, "controller's model: thrust factor b", "Table 1"),
        _f("VEH_D", _V.drag_coeff_n_m_s2, "N m s^2", 1e-11, 1e-3, "controller's model: drag factor d", "Table 1"),
        _f("VEH_JR", _V.rotor_inertia_kg_m2, "kg m^2", 0.0, 1.0, "controller's model: rotor inertia J_r", "Table 1"),
        _f("VEH_G", _V.gravity_m_s2, "m/s^2", 1.0, 30.0, "controller's model: gravity g", "Table 1"),
        *_attitude_specs(),
        _i("ATT_BOUNDED", 1, "bool", 0, 1, "1: a_hat projected to [0, A*_MAX]; 0: the paper's unbounded law", "eq 52"),
        *_position_specs(),
        _f("POS_EPS", 1.0, "m/s", 1e-3, 100.0, "boundary layer of tanh(S/eps) (1: the paper's tanh(S))", "eqs 63-66"),
        _f("POS_RATE_HZ", 1000.0, "Hz", 10.0, 1000.0, "position loop rate (attitude runs at 1 kHz)"),
        _i("SAF_ENABLE", 1, "bool", 0, 1, "large-error safety: nabla_z floor, tilt limit, atan2, eq 66 guard"),
        _f("SAF_NZ_MIN", 5.0, "m/s^2", 0.0, 9.0, "floor on nabla_z (vertical acceleration demand incl. g)", "eq 17"),
        _f("SAF_TILT_MAX", math.radians(45.0), "rad", 0.05, 1.5, "tilt limit applied to nabla_x, nabla_y", "eqs 15-16"),
        _f("SAF_COS_MIN", 0.5, "-", 0.05, 1.0, "guard of eq 66: C_phi C_theta is taken at least this", "eq 66"),
        _i("DEC_YAW_MEAS", 0, "bool", 0, 1, "decoupling uses 0: psi_d (the paper) or 1: the measured psi", "eqs 15-16"),
        _i("CF_ENABLE", 1, "bool", 0, 1, "command filter on phi_d, theta_d (0: derivatives taken as zero)"),
        _f("CF_WN", 20.0, "rad/s", 1.0, 200.0, "command filter natural frequency"),
        _f("CF_ZETA", 0.7, "-", 0.1, 2.0, "command filter damping ratio"),
        _f("MIX_W_MIN", 0.0, "rad/s", 0.0, 5000.0, "lowest rotor speed the mixer commands in flight"),
        _f("MIX_W_MAX", 10000.0, "rad/s", 10.0, 10000.0, "highest rotor speed the mixer commands"),
        _f("MIX_W_IDLE", 130.0, "rad/s", 0.0, 5000.0, "rotor speed while armed and landed"),
        _f("LND_ALT_MAX", 0.05, "m", 0.0, 1.0, "land detector: height above home below which it may be landed"),
        _f("LND_VEL_MAX", 0.1, "m/s", 0.0, 2.0, "land detector: speed below which the vehicle may be landed"),
        _f("LND_TIME", 0.2, "s", 0.0, 10.0, "land detector: how long all its criteria must hold"),
        _f("LND_THR_FRAC", 0.7, "-", 0.05, 1.0,
           "land detector: commanded thrust below this fraction of the weight (PX4: LNDMC_LOW_T_THR)"),
        _f("FS_HOLD_T", 0.1, "s", 0.0, 5.0, "invalid sensor sample: how long the last output is held"),
        _f("FS_THR_FRAC", 0.8, "-", 0.0, 1.0, "failsafe without valid samples: thrust as a fraction of the weight"),
        _f("FS_DESC_SPD", 0.5, "m/s", 0.1, 5.0, "failsafe with valid samples: descent speed"),
        _i("CTL_EQ66_LIT", 0, "bool", 0, 1, "1: eq 66 with the paper's printed leading minus (it cannot fly)", "eq 66"),
        # reference shaping and the commander (PX4's names and units, so ground tools set them)
        _i("SHP_ENABLE", 1, "bool", 0, 1, "shape setpoints and targets through the MPC_* limits (0: pass through)"),
        _f("MPC_XY_CRUISE", 5.0, "m/s", 0.5, 20.0, "horizontal cruise speed of shaped references"),
        _f("MPC_Z_VEL_MAX_UP", 3.0, "m/s", 0.5, 8.0, "fastest climb of shaped references"),
        _f("MPC_Z_VEL_MAX_DN", 1.5, "m/s", 0.5, 4.0, "fastest descent of shaped references"),
        _f("MPC_TKO_SPEED", 1.5, "m/s", 0.5, 5.0, "climb speed of a takeoff"),
        _f("MPC_LAND_SPEED", 0.7, "m/s", 0.2, 2.0, "descent speed of a landing"),
        _f("MPC_ACC_HOR", 3.0, "m/s^2", 0.5, 15.0, "horizontal acceleration of shaped references"),
        _f("MPC_ACC_UP_MAX", 4.0, "m/s^2", 0.5, 15.0, "upward acceleration of shaped references"),
        _f("MPC_ACC_DOWN_MAX", 3.0, "m/s^2", 0.5, 15.0, "downward acceleration of shaped references"),
        _f("MPC_JERK_AUTO", 4.0, "m/s^3", 0.5, 80.0, "jerk of shaped references"),
        _f("MPC_TILTMAX_AIR", 45.0, "deg", 20.0, 89.0, "tilt limit of shaped references (horizontal accel <= g tan)"),
        _f("MPC_YAWRAUTO_MAX", 45.0, "deg/s", 5.0, 360.0, "yaw rate of shaped references"),
        _f("MPC_YAWRAUTO_ACC", 60.0, "deg/s^2", 5.0, 1000.0, "yaw acceleration of shaped references"),
        _f("SHP_YAW_JERK", 240.0, "deg/s^3", 10.0, 10000.0, "yaw jerk of shaped references (ddpsi stays continuous)"),
        _f("MPC_XY_ERR_MAX", 2.0, "m", 0.1, 10.0, "leash of a velocity setpoint: reference to vehicle, horizontal"),
        _f("SHP_Z_LEASH", 1.0, "m", 0.1, 10.0, "leash of a velocity setpoint: reference to vehicle, vertical"),
        _f("MIS_TAKEOFF_ALT", 2.5, "m", 0.5, 100.0, "takeoff altitude above home when none is given"),
        _f("NAV_ACC_RAD", 2.0, "m", 0.05, 200.0,
           "mission: horizontal acceptance radius of a waypoint without its own (the next one is flown from here)"),
        _f("NAV_MC_ALT_RAD", 0.8, "m", 0.05, 200.0, "mission: vertical acceptance of a waypoint"),
        _f("MPC_VEL_MANUAL", 10.0, "m/s", 3.0, 20.0, "sticks, position mode: horizontal speed at full stick"),
        _f("MPC_MAN_TILT_MAX", 35.0, "deg", 1.0, 85.0, "sticks, altitude and stabilized modes: tilt at full stick"),
        _f("MPC_MAN_Y_MAX", 150.0, "deg/s", 0.0, 400.0, "sticks: yaw rate at full stick"),
        _f("MPC_HOLD_DZ", 0.1, "-", 0.0, 0.8, "sticks: dead zone about the centre (fraction of the stick's travel)"),
        _i("COM_RC_IN_MODE", 1, "-", 0, 4,
           "stick input: 1 joystick (MANUAL_CONTROL; QGroundControl then asks for no RC), 2, 3 either, "
           "0 RC only and 4 none (MANUAL_CONTROL ignored)"),
        _f("COM_RC_LOSS_T", 0.5, "s", 0.0, 35.0, "sticks older than this in a manual mode: NAV_RCL_ACT"),
        _i("NAV_RCL_ACT", 2, "-", 0, 6, "stick loss in a manual mode: 0 none, 1 hold, 2 return, 3 land, "
           "5 terminate, 6 lockdown (4: as 2)"),
        _i("NAV_DLL_ACT", 0, "-", 0, 6, "ground link loss (no ground station heartbeat for COM_DL_LOSS_T): "
           "0 none, 1 hold, 2 return, 3 land, 5 terminate, 6 lockdown (4: as 2)"),
        _f("COM_DL_LOSS_T", 10.0, "s", 5.0, 300.0, "ground station heartbeats older than this: NAV_DLL_ACT"),
        _f("RC_OVERRIDE_TIME", 3.0, "s", 0.1, 120.0,
           "ArduPilot: RC overrides older than this lapse (a stick loss in a manual mode)"),
        _i("FS_THR_VALUE", 975, "us", 910, 1100, "ArduPilot: a throttle channel below this is a stick loss"),
        _f("FLW_TGT_DST", 8.0, "m", 1.0, 100.0, "follow-me: horizontal distance kept from the target"),
        _f("FLW_TGT_FA", 180.0, "deg", -180.0, 180.0,
           "follow-me: angle from the target's heading, clockwise: 0 front, 90 right, 180 behind"),
        _f("FLW_TGT_HT", 8.0, "m", 1.0, 1000.0, "follow-me: height above home (FLW_TGT_ALT_M 0) or the target (2)"),
        _f("FLW_TGT_RS", 0.1, "-", 0.0, 1.0, "follow-me: smoothing of the target's reports (0 none; time constant "
           "RS / (1 - RS) s)"),
        _i("FLW_TGT_ALT_M", 0, "-", 0, 2, "follow-me altitude: 0 above home, 1 as 0 (flat ground), 2 above the target"),
        _f("FLW_TGT_MAX_VEL", 5.0, "m/s", 0.0, 20.0, "follow-me: fastest the follow point goes round the target"),
        _i("BAT1_N_CELLS", 4, "-", 1, 16, "battery: cells in series"),
        _f("BAT1_CAPACITY", 5000.0, "mAh", 10.0, 100000.0, "battery: capacity"),
        _f("BAT1_V_CHARGED", 4.05, "V", 3.0, 5.0, "battery: a full cell's open-circuit voltage"),
        _f("BAT1_V_EMPTY", 3.6, "V", 2.5, 4.5, "battery: an empty cell's open-circuit voltage"),
        _f("BAT1_R_INTERNAL", 0.005, "ohm", 0.0, 0.2, "battery: internal resistance of a cell"),
        _f("BAT_P_HOVER", 120.0, "W", 1.0, 100000.0, "battery: electrical power of a hover at the weight "
           "(momentum theory scales it, T^1.5, per rotor)"),
        _f("BAT_P_AVIONICS", 5.0, "W", 0.0, 1000.0, "battery: power drawn besides the rotors"),
        _f("BAT_LOW_THR", 0.15, "-", 0.12, 0.5, "battery: low below this level (a warning)"),
        _f("BAT_CRIT_THR", 0.07, "-", 0.05, 0.25, "battery: critical below this level (COM_LOW_BAT_ACT)"),
        _f("BAT_EMERGEN_THR", 0.05, "-", 0.03, 0.1, "battery: emergency below this level (land)"),
        _i("COM_LOW_BAT_ACT", 0, "-", 0, 3, "battery critical: 0 warning, 2 land, 3 return (land at emergency); "
           "1 as 3"),
        _i("SYS_FAILURE_EN", 0, "bool", 0, 1, "failure injection (MAV_CMD_INJECT_FAILURE) allowed"),
        _i("EKF2_NOAID_TOUT", 5000000, "us", 500000, 10000000,
           "without GPS this long, the position estimate is invalid (the position-loss failsafe)"),
        _f("FD_FAIL_R", 60.0, "deg", 0.0, 180.0, "failure detector: roll beyond this (0: off) ..."),
        _f("FD_FAIL_P", 60.0, "deg", 0.0, 180.0, "failure detector: ... or pitch beyond this ..."),
        _f("FD_FAIL_R_TTRI", 0.3, "s", 0.02, 5.0, "failure detector: ... for this long is an attitude failure"),
        _f("MPC_THR_HOVER", 0.25, "-", 0.1, 0.8,
           "hover thrust as a fraction of full scale (attitude setpoints' thrust; set to the vehicle's own)"),
        _i("GUID_OPTIONS", 0, "bitmask", 0, 255,
           "ArduPilot guided: bit 3 (8) reads SET_ATTITUDE_TARGET's thrust as thrust, not a climb rate"),
        _i("RALLY_INCL_HOME", 1, "bool", 0, 1, "return: home is a place to return to besides the rally points"),
        _f("RALLY_LIMIT_KM", 0.0, "km", 0.0, 100.0,
           "return: rally points farther than this are not returned to (0: no limit)"),
        _f("MC_ORBIT_RAD_MAX", 1000.0, "m", 1.0, 10000.0, "orbit: largest radius (a larger one is capped)"),
        _f("MIS_DIST_1WP", 900.0, "m", 0.0, 100000.0,
           "mission: refused to start if its first waypoint is farther from the vehicle (0: no check)"),
        _f("COM_OF_LOSS_T", 1.0, "s", 0.1, 60.0, "offboard setpoints older than this: hold position"),
        _f("COM_DISARM_LAND", 2.0, "s", 0.0, 20.0, "disarm this long after landing (0: never)"),
        _f("COM_DISARM_PRFLT", 10.0, "s", 0.0, 60.0, "disarm when armed this long without taking off (0: never)"),
        _f("RTL_RETURN_ALT", 60.0, "m", 0.0, 500.0, "return altitude above home of RTL"),
        _f("GF_MAX_HOR_DIST", 0.0, "m", 0.0, 10000.0, "geofence: horizontal distance from home (0: off)"),
        _f("GF_MAX_VER_DIST", 0.0, "m", 0.0, 10000.0, "geofence: height above home (0: off)"),
        _i("GF_ENABLE", 1, "bool", 0, 1, "geofence: 0 turns every fence off (ArduPilot's FENCE_ENABLE)"),
        _i("GF_TYPE", 7, "bitmask", 0, 7, "geofence: the fences that count (ArduPilot's FENCE_TYPE): "
           "1 the ceiling GF_MAX_VER_DIST, 2 the distance GF_MAX_HOR_DIST, 4 the uploaded fence plan"),
        _i("GF_ACTION", 2, "-", 0, 5,
           "geofence breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate (motors off), 5 land"),
        _i("GF_PREDICT", 1, "bool", 0, 1, "geofence: act on the predicted stop point (the braking distance ahead)"),
        # what QGroundControl reads on connect to call a PX4 vehicle ready (no effect here)
        _f("FS_EKF_THRESH", 0.8, "-", 0.0, 100.0, "ArduPilot: EKF failsafe variance threshold; compatibility only"),
        _f("MOT_SPIN_MIN", 0.15, "-", 0.0, 0.3, "ArduPilot: lowest motor output in flight; compatibility only"),
        _f("MOT_SPIN_ARM", 0.10, "-", 0.0, 0.2, "ArduPilot: motor output when armed; compatibility only"),
        _i("SYS_AUTOSTART", 10016, "-", 0, 9999999, "airframe id (10016: a SITL quadrotor); compatibility only"),
        _i("SYS_HITL", 0, "-", 0, 0, "hardware in the loop: off; compatibility only"),
        _i("CAL_GYRO0_ID", 1310988, "-", 0, 16777215, "gyro calibration id (non-zero: calibrated); compatibility only"),
        _i("CAL_ACC0_ID", 1310988, "-", 0, 16777215, "accelerometer calibration id; compatibility only"),
        _i("CAL_MAG0_ID", 197388, "-", 0, 16777215, "magnetometer calibration id; compatibility only"),
        _i("SENS_BOARD_ROT", 0, "-", 0, 0, "board rotation: none; compatibility only"),
        _i("COM_ARM_WO_GPS", 1, "-", 0, 1, "arming without GPS allowed; compatibility only"),
        _f("GUID_TIMEOUT", 3.0, "s", 0.1, 5.0, "ArduPilot guided: velocity, acceleration and attitude targets "
           "older than this: stop (zero velocity; level, no climb)"),
        _i("FOLL_ENABLE", 0, "bool", 0, 1, "ArduPilot follow: 1 lets FOLLOW mode be entered"),
        _f("FOLL_OFS_X", 0.0, "m", -1000.0, 1000.0, "ArduPilot follow: offset from the lead, north (FOLL_OFS_TYPE 0) "
           "or ahead of it (1); all three 0: the offset where FOLLOW begins"),
        _f("FOLL_OFS_Y", 0.0, "m", -1000.0, 1000.0, "ArduPilot follow: offset east (0) or to the lead's right (1)"),
        _f("FOLL_OFS_Z", 0.0, "m", -1000.0, 1000.0, "ArduPilot follow: offset down (negative: above the lead)"),
        _i("FOLL_OFS_TYPE", 0, "-", 0, 1,
           "ArduPilot follow: offsets 0 north-east-down, 1 relative to the lead's heading"),
        _i("FOLL_YAW_BEHAVE", 1, "-", 0, 3,
           "ArduPilot follow: yaw 0 kept, 1 facing the lead, 2 the lead's heading, 3 the direction of flight"),
        _f("FOLL_DIST_MAX", 100.0, "m", 1.0, 1000.0, "ArduPilot follow: a lead farther than this is not followed"),
        _i("FOLL_SYSID", 0, "-", 0, 255, "ArduPilot follow: the lead's MAVLink system id (0: the first heard)"),
        # the controller (fcu.control.controller's table) and the PX4-style cascade's gains (fcu.control.cascade)
        _i("CTL_TYPE", 0, "-", 0, 5, "controller: 0 the paper's BSMC-ANFTSMC, 1 the PX4-style cascade, 2 BS, 3 ISMC, "
           "4 2-SMC, 5 GFTSMC (disarmed only)"),
        _f("MPC_XY_P", 0.95, "1/s", 0.0, 10.0, "cascade: horizontal position P gain"),
        _f("MPC_Z_P", 1.0, "1/s", 0.0, 10.0, "cascade: vertical position P gain"),
        _f("MPC_XY_VEL_MAX", 12.0, "m/s", 0.5, 30.0, "cascade: fastest horizontal velocity setpoint"),
        _f("MPC_XY_VEL_P_ACC", 1.8, "1/s", 0.0, 20.0, "cascade: horizontal velocity P gain"),
        _f("MPC_XY_VEL_I_ACC", 0.4, "1/s^2", 0.0, 20.0, "cascade: horizontal velocity I gain"),
        _f("MPC_XY_VEL_D_ACC", 0.2, "-", 0.0, 2.0, "cascade: horizontal velocity D gain"),
        _f("MPC_Z_VEL_P_ACC", 4.0, "1/s", 0.0, 30.0, "cascade: vertical velocity P gain"),
        _f("MPC_Z_VEL_I_ACC", 2.0, "1/s^2", 0.0, 30.0, "cascade: vertical velocity I gain"),
        _f("MPC_Z_VEL_D_ACC", 0.0, "-", 0.0, 2.0, "cascade: vertical velocity D gain"),
        *_cascade_attitude_specs(),
        # the four laws of the paper's comparison (fcu.control.laws)
        *_law_specs(),
        _f("POS_Z_KI", 0.0, "1/s^3", 0.0, 100.0, "z: integral gain added to the BSMC's nabla_z, KI int(z_d - z) dt "
           "(0: the paper's law, which holds a steady offset under a mass error)", "eq 66"),
        _f("HTE_WN", 0.0, "rad/s", 0.0, 200.0, "hover-thrust estimator: natural frequency at hover; eq 66 then "
           "uses the estimated mass (0: off, VEH_MASS as the paper)", "eq 66"),
        _f("HTE_ZETA", 1.0, "-", 0.1, 5.0, "hover-thrust estimator: damping ratio"),
        _i("SAF_THR_PRIO", 1, "bool", 0, 1, "large-error safety: the horizontal demand gets only what the rotors' "
           "most thrust (4 VEH_B MIX_W_MAX^2) leaves after the vertical one (0: the tilt limit alone)", "eqs 15-16"),
    ]
)

P = enum.IntEnum("P", [(spec.name, i) for i, spec in enumerate(SPECS)])  # type: ignore[misc]
N_P = len(SPECS)
SPEC_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in SPECS}

#: Offsets inside one attitude axis block (roll, pitch, yaw blocks follow each other).
ATT_BLOCK = len(_ATT_FIELDS)
ATT_BASE = (int(P["ATT_R_ALPHA"]), int(P["ATT_P_ALPHA"]), int(P["ATT_Y_ALPHA"]))
ATT_OFFSET = {field[0]: k for k, field in enumerate(_ATT_FIELDS)}
#: Where each law's gains start in the parameter array, per group (XY, Z, RP, YAW)
LAW_BASES = {prefix: tuple(int(P[f"{prefix}_{group}_{fields[0][0]}"]) for group, _, _ in LAW_GROUPS)
             for prefix, fields in LAW_FIELDS.items()}


class ParamSet(Mapping[str, float]):
    """An immutable, validated assignment of values to every declared parameter.

    Values are stored rounded to float32, as they would arrive over MAVLink.
    """

    __slots__ = ("_values",)

    def __init__(self, values: Mapping[str, float] | None = None) -> None:
        merged = {spec.name: spec.default for spec in SPECS}
        for name, value in (values or {}).items():
            merged[name] = _checked(name, value)
        _check_cross(merged)
        self._values = merged

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def replace(self, **values: float) -> ParamSet:
        merged = dict(self._values)
        merged.update(values)
        return ParamSet(merged)

    def to_array(self) -> np.ndarray:
        """The flat float64 array the compiled controller reads (layout :data:`P`)."""
        return np.array([self._values[spec.name] for spec in SPECS], dtype=np.float64)

    def matching(self, vehicle: Vehicle) -> ParamSet:
        """These parameters with the mixer's rotor limits set to ``vehicle``'s, and its
        hover thrust as a fraction of full scale (the rotor limit, or twice the hover
        speed for unlimited rotors)."""
        w_max = min(vehicle.omega_max_rad_s, SPEC_BY_NAME["MIX_W_MAX"].maximum)
        return self.replace(MIX_W_MIN=f32(vehicle.omega_min_rad_s), MIX_W_MAX=f32(w_max),
                            MPC_THR_HOVER=f32(hover_thrust_fraction(vehicle)))


def full_scale_rotor_speed_rad_s(vehicle: Vehicle) -> float:
    """The rotor speed that is full scale (thrust 1, VFR_HUD 100 %, PWM 2000 us): the rotor
    limit, or twice the hover speed for the paper's unlimited rotors."""
    w_max = vehicle.omega_max_rad_s
    return w_max if math.isfinite(w_max) else 2.0 * vehicle.hover_omega_rad_s


def hover_thrust_fraction(vehicle: Vehicle) -> float:
    """The hover thrust as a fraction of the full-scale thrust (MPC_THR_HOVER's value for it)."""
    return min(0.8, max(0.1, (vehicle.hover_omega_rad_s / full_scale_rotor_speed_rad_s(vehicle)) ** 2))


def _checked(name: str, value: float) -> float:
    spec = SPEC_BY_NAME.get(name)
    if spec is None:
        raise ConfigError(f"unknown parameter {name!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"parameter {name} must be a number, got {value!r}")
    v = f32(float(value))  # parameters travel as MAVLink float32: store what would arrive
    if not math.isfinite(v):
        raise ConfigError(f"parameter {name} must be finite, got {v!r}")
    if spec.integer and v != round(v):
        raise ConfigError(f"parameter {name} must be an integer, got {v!r}")
    if not (spec.minimum <= v <= spec.maximum):
        raise ConfigError(
            f"parameter {name} = {v!r} is outside its range [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}"
        )
    return v


def _check_cross(values: dict[str, float]) -> None:
    for axis, _ in _AXES:
        p = values[f"ATT_{axis}_P"]
        q = values[f"ATT_{axis}_Q"]
        if p % 2 == 0 or q % 2 == 0 or not p < q:
            raise ConfigError(
                f"parameters ATT_{axis}_P = {p:g} and ATT_{axis}_Q = {q:g} must be odd with P < Q (eq 24)"
            )
    p, q = values["GFT_P"], values["GFT_Q"]
    if p % 2 == 0 or q % 2 == 0 or not p < q:
        raise ConfigError(f"parameters GFT_P = {p:g} and GFT_Q = {q:g} must be odd with GFT_P < GFT_Q")
    if values["MIX_W_MAX"] <= values["MIX_W_MIN"]:
        raise ConfigError("parameter MIX_W_MAX must exceed MIX_W_MIN")


DEFAULTS = ParamSet()
