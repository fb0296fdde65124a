"""Scoring and plotting a recorded flight (a .tlog) with the flight core's own metrics and plots.

From a tlog the ground side knows what it sent (SET_POSITION_TARGET_LOCAL_NED, time-stamped
with the vehicle's time since boot) and what the vehicle reported (LOCAL_POSITION_NED with
velocity, ATTITUDE with body rates, SERVO_OUTPUT_RAW). :func:`reconstruct` puts both on the
flight core's 1 ms tick grid:

* the reference is what the vehicle holds between setpoints: each setpoint extrapolated to
  first order with its own velocity and acceleration feed-forward
  (:func:`sim.reference.hold_first_order`, the hold the headless ``--setpoint-rate`` uses);
* the vehicle's position is a cubic Hermite interpolation of LOCAL_POSITION_NED through the
  reported positions and velocities; its yaw, roll and pitch likewise through ATTITUDE with
  the Euler-angle rates obtained from the body rates (:func:`fcu.frames.euler_rates_from_body_frd`);
* rotor outputs (fractions of the PWM range) are held between SERVO_OUTPUT_RAW messages.

The grid is then scored by :func:`sim.metrics.accumulate_series`, the very kernel the
flight core runs tick by tick, so a flight flown over MAVLink and the same flight flown
headless are scored by one definition (ISE as ``sum e^2 dt``, left rectangles at 1 ms).
Frames: the grid is in the inside frame (north-west-up, yaw counter-clockwise; the flight
core's log columns), with the origin at LOCAL_NED's origin, so :mod:`sim.plots` draws it.
Rotor metrics are fractions of the output range (a ground station does not know the
rotors' speeds in rad/s).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from fcu import frames
from sim import metrics as metrics_mod
from sim.reference import hold_first_order
from sim.state import N_R, N_X, R, X
from sim.vehicle import VP

from .client import GroundStationError, M
from .record import setpoint_row

DT_S = 0.001  # the flight core's control tick
EXTRAPOLATE_S = 0.05  # how far the grid may reach past the first or last telemetry sample


@dataclasses.dataclass
class Recording:
    """The parts of a tlog the analysis uses, as arrays over the vehicle's time since boot."""

    setpoints: np.ndarray  # (k, 1 + N_R): t_s, then a sim.state.R row in LOCAL_NED (record.setpoint_row)
    position: np.ndarray  # (m, 7): t_s, n, e, d, vn, ve, vd
    attitude: np.ndarray  # (m, 7): t_s, roll, pitch, yaw, p, q, r (body FRD, rad, rad/s)
    rotors: np.ndarray  # (m, 5): t_s, four outputs as fractions 0-1
    modes: list[tuple[float, str]]
    path: Path | None = None


def read_tlog(path: str | Path) -> Recording:
    """Read a tlog (ours, QGroundControl's, MAVProxy's or ``quadfcu serve --log``'s)."""
    from pymavlink import mavutil

    p = Path(path)
    if not p.is_file():
        raise GroundStationError(f"{p}: no such log file")
    try:
        log = mavutil.mavlink_connection(str(p), dialect="common", notimestamps=False)
    except OSError as exc:
        raise GroundStationError(f"{p}: cannot read: {exc.strerror or exc}") from None
    sp, pos, att, rot = [], [], [], []
    modes: list[tuple[float, str]] = []
    last_boot = 0.0
    types = ["SET_POSITION_TARGET_LOCAL_NED", "LOCAL_POSITION_NED", "ATTITUDE", "SERVO_OUTPUT_RAW", "HEARTBEAT"]
    try:
        while True:
            m = log.recv_match(type=types)
            if m is None:
                break
            kind = m.get_type()
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                if int(m.coordinate_frame) == M.MAV_FRAME_LOCAL_NED:  # other frames need the vehicle state
                    t_sp, row = setpoint_row(m)
                    sp.append((t_sp, *row))
            elif kind == "LOCAL_POSITION_NED":
                last_boot = m.time_boot_ms / 1000.0
                pos.append((last_boot, m.x, m.y, m.z, m.vx, m.vy, m.vz))
            elif kind == "ATTITUDE":
                last_boot = m.time_boot_ms / 1000.0
                att.append((last_boot, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed))
            elif kind == "SERVO_OUTPUT_RAW":
                out = [m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw]
                rot.append((m.time_usec / 1e6, *[min(max((v - 1000) / 1000.0, 0.0), 1.0) for v in out]))
            elif kind == "HEARTBEAT" and m.type != M.MAV_TYPE_GCS:  # not a ground station's
                name = mavutil.mode_string_v10(m)
                if not modes or modes[-1][1] != name:
                    modes.append((last_boot, name))
    finally:
        log.close()

    def arr(rows: list, width: int) -> np.ndarray:
        return np.array(rows, dtype=float).reshape(-1, width)

    return Recording(arr(sp, 1 + N_R), arr(pos, 7), arr(att, 7), arr(rot, 5), modes, p)


@dataclasses.dataclass
class Grid:
    """A flight on the 1 ms grid: flight-core log columns (``T``, ``X``, ``REF_X`` ...)."""

    columns: dict[str, np.ndarray]
    states: np.ndarray  # (n, N_X) plant layout
    refs: np.ndarray  # (n, N_R)
    rotors: np.ndarray  # (n, 4) fractions
    t0_s: float  # vehicle time of grid row 0


def reconstruct(rec: Recording, window_s: tuple[float, float] | None = None) -> Grid:
    """Put a recording on the 1 ms grid over ``window_s`` (vehicle time; default: from the
    first setpoint to the last), cut to the span the telemetry covers (give or take
    EXTRAPOLATE_S)."""
    sp = rec.setpoints
    sp = sp[np.all(np.isfinite(sp[:, 1:4]), axis=1)] if len(sp) else sp
    if len(sp) < 2:
        raise GroundStationError(f"{rec.path or 'recording'}: fewer than two LOCAL_NED position setpoints; "
                                 "nothing to score")
    if len(rec.position) < 4 or len(rec.attitude) < 4:
        raise GroundStationError(f"{rec.path or 'recording'}: too little LOCAL_POSITION_NED / ATTITUDE telemetry")
    t_start, t_end = (sp[0, 0], sp[-1, 0]) if window_s is None else window_s
    # never far beyond the telemetry: a cubic extrapolates well for a sample interval or so,
    # not for seconds
    t_start = max(t_start, max(rec.position[0, 0], rec.attitude[0, 0]) - EXTRAPOLATE_S)
    t_end = min(t_end, min(rec.position[-1, 0], rec.attitude[-1, 0]) + EXTRAPOLATE_S)
    n = int(round((t_end - t_start) / DT_S))
    if n < 2:
        raise GroundStationError(f"{rec.path or 'recording'}: the scoring window is empty")
    t = t_start + np.arange(n) * DT_S

    # the reference: each setpoint held to first order until the next one
    rows = sp[:, 1:].copy()
    rows[~np.isfinite(rows[:, R.PSI]), R.PSI] = 0.0  # a setpoint without a yaw: heading north
    held = hold_first_order(rows, sp[:, 0], t)
    ref_ned, vel_ned, ref_yaw = held[:, [R.X, R.Y, R.Z]], held[:, [R.VX, R.VY, R.VZ]], held[:, R.PSI]

    # the vehicle: cubic Hermite through position and velocity
    pos = _dedupe(rec.position)
    p_spline = CubicHermiteSpline(pos[:, 0], pos[:, 1:4], pos[:, 4:7], axis=0)
    p_ned = p_spline(t)
    v_ned = p_spline.derivative()(t)
    att = _dedupe(rec.attitude)
    roll, pitch, yaw = att[:, 1], att[:, 2], np.unwrap(att[:, 3])
    inside = frames.flipped_rows(np.column_stack([roll, pitch, yaw]))
    rates = np.array([frames.euler_rates_from_body_frd(phi, theta, psi, *a[4:7])
                      for (phi, theta, psi), a in zip(inside, att)])  # inside Euler-angle rates
    a_spline = CubicHermiteSpline(att[:, 0], np.column_stack([roll, pitch, yaw]), frames.flipped_rows(rates), axis=0)
    rpy = a_spline(t)
    if len(rec.rotors):
        rot = rec.rotors
        ri = np.clip(np.searchsorted(rot[:, 0], t + 1e-9, side="right") - 1, 0, len(rot) - 1)
        rotors = rot[ri, 1:5]
    else:
        rotors = np.full((n, 4), np.nan)

    # into the inside frame, origin at LOCAL_NED's origin
    xyz, vxyz = frames.flipped_rows(p_ned), frames.flipped_rows(v_ned)
    euler = frames.flipped_rows(rpy)  # (phi, theta, psi), psi continuous
    states = np.zeros((n, N_X))
    states[:, [X.PX, X.PY, X.PZ]] = xyz
    states[:, [X.VX, X.VY, X.VZ]] = vxyz
    states[:, [X.PHI, X.THETA, X.PSI]] = euler
    refs = np.zeros((n, N_R))
    refs[:, [R.X, R.Y, R.Z]] = frames.flipped_rows(ref_ned)
    refs[:, [R.VX, R.VY, R.VZ]] = frames.flipped_rows(vel_ned)
    refs[:, R.PSI] = -ref_yaw  # the yaw flip of frames.yaw_flu_from_ned, on an array
    columns = {
        "T": t - t_start, "X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2],
        "PHI": euler[:, 0], "THETA": euler[:, 1], "PSI": euler[:, 2],
        "REF_X": refs[:, R.X], "REF_Y": refs[:, R.Y], "REF_Z": refs[:, R.Z], "REF_PSI": refs[:, R.PSI],
    }
    if np.isfinite(rotors).any():
        columns.update({f"OUT{i + 1}": rotors[:, i] for i in range(4)})
    return Grid(columns, states, refs, rotors, t_start)


def _dedupe(a: np.ndarray) -> np.ndarray:
    """Rows with strictly increasing time (a repeated stamp keeps its last row)."""
    keep = np.append(np.diff(a[:, 0]) > 0, True)
    return a[keep]


def score(grid: Grid, settle_s: float = 5.0) -> dict[str, object]:
    """The flight core's metrics (:func:`sim.metrics.summary`) of a grid."""
    m = metrics_mod.new_metrics(settle_s)
    vp = np.zeros(len(VP))
    vp[VP.W_MIN] = 0.0
    vp[VP.W_MAX] = 1.0  # rotor outputs are fractions of the range
    ws = np.where(np.isfinite(grid.rotors), grid.rotors, 0.5)
    metrics_mod.accumulate_series(m, grid.states, grid.refs, ws, vp, 0.0, DT_S)
    out = metrics_mod.summary(m)
    out["peak_rotor_output"] = out.pop("peak_rotor_speed_rad_s")
    if not np.isfinite(grid.rotors).any():
        out["peak_rotor_output"] = math.nan
        out["time_at_rotor_limit_s"] = math.nan
    out["duration_s"] = float(len(grid.states) * DT_S)
    return out


def report(path: str | Path, window_s: tuple[float, float] | None = None, settle_s: float = 5.0) -> dict[str, object]:
    """Metrics of a recorded flight, from its tlog."""
    return score(reconstruct(read_tlog(path), window_s), settle_s)
