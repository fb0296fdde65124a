"""Flying a trajectory: record, arm, stream in offboard, finish, score. One routine for
``quadgcs fly`` (any vehicle, wall clock) and ``quadgcs demo`` (the emulator, lock-step)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import analysis
from .client import Client, CommandRefused, GroundStationError, LinkTimeout, Setpoint
from .record import Recorder
from .trajectory import Trajectory

#: What LOCAL_POSITION_NED and ATTITUDE are asked for during a flight, so that the score
#: from the log matches the flight core's 1 ms one (the emulator streams at most 100 Hz).
TELEMETRY_HZ = 100.0


@dataclasses.dataclass
class FlightOutcome:
    trajectory: Trajectory
    tlog: Path
    csv: Path
    completed: bool  # the whole trajectory was streamed
    reason: str  # "completed", "link lost" or "interrupted"
    t0_vehicle_s: float  # the vehicle's time at trajectory time 0
    metrics: dict[str, object] | None = None
    grid: analysis.Grid | None = None


def setpoint_source(trajectory: Trajectory, rate_hz: float,
                    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Callable[[float], Setpoint]:
    """The trajectory sampled once at ``rate_hz`` (position, velocity and acceleration
    feed-forward, yaw), shifted by ``origin_ned_m``; the function returns the sample due at t."""
    t = np.arange(0.0, trajectory.duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    s = trajectory.sample(t)
    pos = s.position_ned_m + np.asarray(origin_ned_m, dtype=float)
    # a row of Python floats per sample: north, east, down, their rates, accelerations, yaw
    rows = np.column_stack([pos, s.velocity_ned_m_s, s.acceleration_ned_m_s2, s.yaw_rad]).tolist()
    last = len(t) - 1

    def source(t_s: float) -> Setpoint:
        n, e, d, vn, ve, vd, an, ae, ad, yaw = rows[min(max(int(round(t_s * rate_hz)), 0), last)]
        return Setpoint(n, e, d, (vn, ve, vd), (an, ae, ad), yaw_rad=yaw)

    return source


def fly_trajectory(
    client: Client,
    trajectory: Trajectory,
    out_dir: str | Path,
    *,
    name: str = "flight",
    rate_hz: float = 50.0,
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    telemetry_hz: float | None = TELEMETRY_HZ,
    finish: str = "hold",
    on_progress: Callable[[float, float], None] | None = None,
    on_warning: Callable[[str], None] | None = None,
    settle_s: float = 5.0,
) -> FlightOutcome:
    """Fly ``trajectory`` in the offboard mode and score it from the recorded tlog.

    Records into ``out_dir`` (``NAME.tlog`` and ``NAME.csv``), asks for telemetry at
    ``telemetry_hz``, arms if needed, streams the setpoints at ``rate_hz`` and then
    ``finish``es: ``"hold"`` (the flavor's hold mode), ``"land"`` (land and wait for the
    disarm) or ``"none"``. If the link is lost it stops streaming (the vehicle's
    offboard-loss failsafe then holds it); on Ctrl-C it stops streaming, asks for hold and
    closes the log before the KeyboardInterrupt goes on.
    """
    if finish not in ("hold", "land", "none"):
        raise GroundStationError(f"finish must be hold, land or none, got {finish!r}")
    warn = on_warning or (lambda text: None)
    recorder = Recorder(out_dir, name)
    client.attach(recorder)
    outcome = FlightOutcome(trajectory, recorder.tlog_path, recorder.csv_path, False, "interrupted", math.nan)
    try:
        client.wait_heartbeat()
        if telemetry_hz:
            for message in ("LOCAL_POSITION_NED", "ATTITUDE"):
                try:
                    client.set_message_rate(message, telemetry_hz)
                except CommandRefused as exc:
                    warn(f"{message} at {telemetry_hz:g} Hz refused ({exc}); the score is less exact")
        if not client.telemetry.armed:
            client.arm()
        stream = client.start_offboard(setpoint_source(trajectory, rate_hz, origin_ned_m), rate_hz,
                                       duration_s=trajectory.duration_s)
        outcome.t0_vehicle_s = client.vehicle_time_s - stream.elapsed_s
        duration = trajectory.duration_s
        while not stream.done:
            client.advance(min(0.5, max(duration - stream.elapsed_s, 0.0) + 0.02))
            if on_progress is not None:
                on_progress(min(stream.elapsed_s, duration), duration)
            if not client.link_ok:
                client.stop_streams()
                outcome.reason = "link lost"
                warn("link lost: stopped streaming setpoints; the vehicle's offboard-loss failsafe holds it")
                break
        else:
            outcome.completed = True
            outcome.reason = "completed"
        if outcome.completed:
            t_last = outcome.t0_vehicle_s + duration

            def covered() -> bool:  # the log holds the state up to the end of the trajectory
                p, a = client.telemetry.position, client.telemetry.attitude
                return p is not None and a is not None and min(p.time_s, a.time_s) >= t_last - 1e-6

            try:
                client.advance_until(covered, 2.0, "telemetry up to the end of the trajectory")
            except GroundStationError as exc:
                warn(f"{exc}; the score covers less")
            try:
                if finish == "hold":
                    client.hold()
                elif finish == "land":
                    client.land()
                    client.advance_until(lambda: not client.telemetry.armed, 120.0, "landing and disarm")
            except LinkTimeout as exc:  # the vehicle went silent as the trajectory ended
                outcome.completed = False
                outcome.reason = "link lost"
                warn(f"link lost at the end of the trajectory ({exc}); the vehicle's offboard-loss failsafe holds it")
    except KeyboardInterrupt:
        client.stop_streams()
        try:
            client.hold()
        except (GroundStationError, OSError):
            pass
        raise
    finally:
        client.detach(recorder)
        recorder.close()
    if outcome.completed:
        window = (outcome.t0_vehicle_s, outcome.t0_vehicle_s + trajectory.duration_s)
        outcome.grid = analysis.reconstruct(analysis.read_tlog(outcome.tlog), window)
        outcome.metrics = analysis.score(outcome.grid, settle_s)
    return outcome
