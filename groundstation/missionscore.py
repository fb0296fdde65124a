"""Scoring a mission flown from a plan: how the recorded flight (a .tlog) followed the plan's legs.

The plan's position items (takeoff, waypoints, loiters, land) are put in the vehicle's LOCAL_NED
frame about the home in the log (its last HOME_POSITION before the first item was reached: the
home's geodetic position and its LOCAL_NED offset from the local origin), with
:func:`fcu.frames.local_ned_from_global`, the projection the vehicle itself uses. An item whose
latitude and longitude are both 0 (or unset) is "here": the previous item's point (home for the
first one), as the navigator flies it.

A *leg* is the straight segment between two consecutive position items. Per leg: the time from the
MISSION_ITEM_REACHED of its start item to that of its end item (vehicle time since boot: the last
time stamp of the vehicle before each), and the cross-track error of the flown horizontal path
(LOCAL_POSITION_NED in that interval) from the segment: the horizontal distance of each sample from
the segment (to its nearer end beyond it), as its maximum and RMS over the samples. A vertical leg
(a land where the last waypoint is) thus scores the horizontal drift from that point.

Item numbers: ``item`` is the plan's (0 = the first mission item), ``seq`` the vehicle's (ArduPilot
keeps home at seq 0, so there ``seq = item + 1``; told from the log's HEARTBEAT autopilot).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fcu import frames

from .analysis import read_tlog
from .client import GroundStationError, M
from .plans import GLOBAL_FRAMES, INT32_MAX, Plan

#: the items that fly to a point
POSITION_COMMANDS = frozenset({
    M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TURNS, M.MAV_CMD_NAV_LOITER_TIME,
    M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LOITER_TO_ALT, M.MAV_CMD_NAV_SPLINE_WAYPOINT,
})
#: altitudes above mean sea level (the others count from home, the flat ground included)
_AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})


@dataclasses.dataclass(frozen=True)
class LogHome:
    """The vehicle's home as its HOME_POSITION states it: geodetic, and its LOCAL_NED point (m)."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass
class MissionLog:
    """What the scoring reads from a tlog, in the vehicle's time since boot (s)."""

    position: np.ndarray  # (m, 4): t_s, north_m, east_m, down_m (LOCAL_POSITION_NED)
    reached: list[tuple[float, int]]  # (t_s, seq) per MISSION_ITEM_REACHED, in order
    home: LogHome | None
    first_seq: int  # the vehicle's seq of the plan's item 0 (ArduPilot: 1)
    t_armed_s: float | None  # the first HEARTBEAT with the armed flag
    path: Path | None = None


@dataclasses.dataclass(frozen=True)
class Leg:
    number: int  # 1, 2, ...
    from_item: int  # plan item numbers
    to_item: int
    start_ned_m: tuple[float, float, float]
    end_ned_m: tuple[float, float, float]
    length_m: float  # horizontal
    time_s: float | None  # None where either end was not reached
    samples: int
    max_cross_track_m: float | None
    rms_cross_track_m: float | None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"start_ned_m": list(self.start_ned_m), "end_ned_m": list(self.end_ned_m)}


@dataclasses.dataclass(frozen=True)
class MissionScore:
    legs: tuple[Leg, ...]
    items_reached: tuple[int, ...]  # plan item numbers, in the order reached
    seq_reached: tuple[int, ...]  # the same as the vehicle numbers them
    position_items: int  # the plan's position items
    mission_items: int  # all the plan's mission items
    position_items_reached: int
    total_time_s: float | None  # from arming (else the first item reached) to the last item reached
    max_cross_track_m: float | None
    home: LogHome

    @property
    def all_reached(self) -> bool:
        return self.position_items_reached == self.position_items

    def to_dict(self) -> dict[str, Any]:
        return {
            "legs": [leg.to_dict() for leg in self.legs],
            "items_reached": list(self.items_reached),
            "seq_reached": list(self.seq_reached),
            "position_items": self.position_items,
            "position_items_reached": self.position_items_reached,
            "mission_items": self.mission_items,
            "all_reached": self.all_reached,
            "total_time_s": self.total_time_s,
            "max_cross_track_m": self.max_cross_track_m,
            "home": dataclasses.asdict(self.home) | {"ned_m": list(self.home.ned_m)},
        }


def read_mission_log(path: str | Path) -> MissionLog:
    """The position track (via :func:`groundstation.analysis.read_tlog`), the items reached, the home
    and the arming time of a tlog."""
    from pymavlink import mavutil

    rec = read_tlog(path)  # also: a missing file is a GroundStationError
    log = mavutil.mavlink_connection(str(path), dialect="common", notimestamps=False)
    reached: list[tuple[float, int]] = []
    home: LogHome | None = None
    first_seq = 0
    t_armed: float | None = None
    t_boot = 0.0
    try:
        while (m := log.recv_match()) is not None:
            kind = m.get_type()
            if kind == "BAD_DATA" or m.get_srcSystem() == 255:  # ours, not the vehicle's
                continue
            boot_ms = getattr(m, "time_boot_ms", None)
            if boot_ms is not None:
                t_boot = boot_ms / 1000.0
            if kind == "MISSION_ITEM_REACHED":
                reached.append((t_boot, int(m.seq)))
            elif kind == "HOME_POSITION" and not reached:  # the home the mission was flown about
                home = LogHome(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0,
                               (float(m.x), float(m.y), float(m.z)))
            elif kind == "HEARTBEAT" and m.type != M.MAV_TYPE_GCS:
                if m.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
                    first_seq = 1
                if t_armed is None and m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                    t_armed = t_boot
    finally:
        log.close()
    return MissionLog(rec.position[:, :4].copy(), reached, home, first_seq, t_armed, rec.path)


def plan_points(plan: Plan, home: LogHome) -> list[tuple[int, tuple[float, float, float]]]:
    """(plan item number, LOCAL_NED point in m) of each position item of the plan's mission."""
    out: list[tuple[int, tuple[float, float, float]]] = []
    here = home.ned_m
    for i, item in enumerate(plan.mission):
        if item.command not in POSITION_COMMANDS or item.frame not in GLOBAL_FRAMES:
            continue
        unset = item.x == INT32_MAX or item.y == INT32_MAX or (item.x == 0 and item.y == 0)
        if unset:
            north, east = here[0], here[1]
        else:
            n, e, _ = frames.local_ned_from_global(item.lat_deg, item.lon_deg, home.alt_amsl_m,
                                                   home.lat_deg, home.lon_deg, home.alt_amsl_m)
            north, east = home.ned_m[0] + n, home.ned_m[1] + e
        if item.command == M.MAV_CMD_NAV_LAND:
            down = home.ned_m[2]  # the ground is flat, at home
        elif not math.isfinite(item.z):
            down = here[2]
        else:
            height_m = item.z - home.alt_amsl_m if item.frame in _AMSL_FRAMES else item.z
            down = home.ned_m[2] - height_m
        here = (north, east, down)
        out.append((i, here))
    return out


def cross_track_m(north_east_m: np.ndarray, a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """Horizontal distance (m) of each (north, east) row from the segment a-b (to the nearer end past it)."""
    p = np.asarray(north_east_m, dtype=float).reshape(-1, 2)
    a2, b2 = np.asarray(a[:2], dtype=float), np.asarray(b[:2], dtype=float)
    ab = b2 - a2
    length2 = float(ab @ ab)
    u = np.zeros(len(p)) if length2 < 1e-12 else np.clip((p - a2) @ ab / length2, 0.0, 1.0)
    return np.hypot(*(p - (a2 + u[:, None] * ab)).T)


def score_mission(log: MissionLog, plan: Plan, home: LogHome | None = None) -> MissionScore:
    """The legs, items reached and times of ``log`` flown from ``plan`` (``home``: else the log's)."""
    home = home or log.home
    if home is None:
        raise GroundStationError(f"{log.path or 'the log'}: no HOME_POSITION before the mission: cannot put the "
                                 "plan in the local frame")
    points = plan_points(plan, home)
    if not points:
        raise GroundStationError("the plan has no position items: nothing to score")
    times: dict[int, float] = {}  # plan item -> when first reached
    items_reached = []
    for t, seq in log.reached:
        item = seq - log.first_seq
        items_reached.append(item)
        times.setdefault(item, t)
    pos = log.position
    legs = []
    for k, ((i, a), (j, b)) in enumerate(itertools.pairwise(points), start=1):
        t0, t1 = times.get(i), times.get(j)
        time_s = xmax = xrms = None
        n = 0
        if t0 is not None and t1 is not None and t1 >= t0:
            time_s = t1 - t0
            inside = (pos[:, 0] >= t0) & (pos[:, 0] <= t1)
            n = int(inside.sum())
            if n:
                d = cross_track_m(pos[inside, 1:3], a, b)
                xmax, xrms = float(d.max()), float(np.sqrt(np.mean(d ** 2)))
        legs.append(Leg(k, i, j, a, b, math.hypot(b[0] - a[0], b[1] - a[1]), time_s, n, xmax, xrms))
    planned = {i for i, _ in points}
    t_start = log.t_armed_s if log.t_armed_s is not None else (log.reached[0][0] if log.reached else None)
    total = log.reached[-1][0] - t_start if log.reached and t_start is not None else None
    scored = [leg.max_cross_track_m for leg in legs if leg.max_cross_track_m is not None]
    return MissionScore(tuple(legs), tuple(items_reached), tuple(seq for _, seq in log.reached), len(points),
                        len(plan.mission), len(planned & set(items_reached)), total,
                        max(scored) if scored else None, home)


def score_tlog(path: str | Path, plan: Plan) -> tuple[MissionScore, MissionLog]:
    log = read_mission_log(path)
    return score_mission(log, plan), log


def plot_mission(score: MissionScore, log: MissionLog, path: str | Path, title: str = "mission") -> Path:
    """A PNG of the flown horizontal path (from arming on) over the planned legs, seen from above:
    north up, east right, equal scales, the position items numbered as in the plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    pos = log.position
    if log.t_armed_s is not None:
        pos = pos[pos[:, 0] >= log.t_armed_s]
    fig, ax = plt.subplots(figsize=(7, 7), layout="constrained")
    if score.legs:
        starts = [leg.start_ned_m for leg in score.legs] + [score.legs[-1].end_ned_m]
        items = [leg.from_item for leg in score.legs] + [score.legs[-1].to_item]
        ax.plot([p[1] for p in starts], [p[0] for p in starts], "k--", lw=1.0, marker="o", ms=5, label="planned")
        labels: dict[tuple[float, float], list[str]] = {}  # one label per point: a land below a waypoint
        for item, p in zip(items, starts):
            labels.setdefault((round(p[0], 1), round(p[1], 1)), []).append(str(item))
        for (north, east), names in labels.items():
            ax.annotate(", ".join(names), (east, north), textcoords="offset points", xytext=(6, 6), fontsize=9)
    ax.plot(pos[:, 2], pos[:, 1], lw=1.2, label="flown")
    ax.plot(score.home.ned_m[1], score.home.ned_m[0], "k^", ms=8, label="home")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    worst = "-" if score.max_cross_track_m is None else f"{score.max_cross_track_m:.2f} m"
    ax.set_title(f"{title}: flown path over the planned legs (max cross-track {worst})")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
