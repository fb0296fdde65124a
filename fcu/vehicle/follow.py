"""Follow-me (PX4's AUTO.FOLLOW_TARGET; ArduPilot's FOLLOW where it maps): the vehicle keeps
a place beside a moving target that a ground station reports with FOLLOW_TARGET. Plain
Python on simulated time; the commander asks :meth:`Follow.target` every update.

PX4's parameters (the six MAVSDK's follow_me plugin reads and writes):

* ``FLW_TGT_DST`` (m): the horizontal distance kept from the target;
* ``FLW_TGT_FA`` (deg): where, as an angle from the target's heading, clockwise seen from
  above: 0 in front, 90 to its right, 180 behind (the default), -90 to its left. The heading
  is the target's course over ground (its velocity, while it moves faster than 0.5 m/s);
* ``FLW_TGT_HT`` (m): the height, above home (``FLW_TGT_ALT_M`` 0, "2D") or above the
  target (2, "3D"; 1, PX4's terrain mode, is flown as 0 over the flat ground);
* ``FLW_TGT_RS`` (0..1): how smoothly the target's reports are followed: its position is
  predicted with its reported velocity and pulled towards each report with the time
  constant ``RS / (1 - RS)`` s (0: the reports as they are), so a target at a steady speed
  is followed without lag;
* ``FLW_TGT_MAX_VEL`` (m/s): the fastest the follow point goes round the target when the
  angle changes (the target turning, or a new ``FLW_TGT_FA``).

The point beside the target moves with the target's velocity as feed-forward, so the
shaper tracks it; the nose points at the target. A target not heard of for
:data:`TARGET_LOST_S` is lost: the vehicle holds where it is until reports come again.

ArduPilot's FOLLOW (:meth:`Follow.target_ardupilot`) keeps a Cartesian offset from the lead
instead: ``FOLL_OFS_X/Y/Z`` (m), north-east-down (``FOLL_OFS_TYPE`` 0) or ahead, right and
down of the lead's heading (1); all three 0, the offset is where the vehicle is from the
lead when FOLLOW begins (ArduPilot then writes it to the parameters; here it is kept for
the flight in FOLLOW). The lead is extrapolated with its reported velocity, unsmoothed;
``FOLL_YAW_BEHAVE`` turns the nose (kept, towards the lead, the lead's heading, the
direction of flight); a lead farther than ``FOLL_DIST_MAX`` is not followed (the vehicle
stops and holds).
"""

from __future__ import annotations

import dataclasses
import math

from .. import frames
from ..control.params import ParamSet

#: a target silent this long (s) is lost
TARGET_LOST_S = 3.0
#: slower than this (m/s), the target's heading is the last one it had
MIN_COURSE_SPEED_M_S = 0.5
#: a follow point (world NWU, m), its velocity (m/s) and the yaw to fly (rad)
FollowPoint = tuple[tuple[float, float, float], tuple[float, float, float], float]


@dataclasses.dataclass
class Report:
    """One FOLLOW_TARGET, in the inside frame (world NWU, m, m/s)."""

    t_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]


@dataclasses.dataclass
class Follow:
    """The follow-me state: the target's last report, its filtered position, the angle flown."""

    report: Report | None = None
    filtered_m: tuple[float, float, float] | None = None
    heading_rad: float | None = None  # the target's course (NWU, counter-clockwise from north)
    angle_rad: float | None = None  # the follow point's bearing from the target (NWU)
    t_s: float = 0.0
    #: ArduPilot's offset (FOLL_OFS_*, in their frame) taken where FOLLOW began, when they are 0
    offset_m: tuple[float, float, float] | None = None

    def heard(self, report: Report) -> None:
        self.report = report
        vx, vy, _ = report.velocity_m_s
        if math.hypot(vx, vy) > MIN_COURSE_SPEED_M_S:
            self.heading_rad = math.atan2(vy, vx)

    def lost(self, now_s: float) -> bool:
        return self.report is None or now_s - self.report.t_s > TARGET_LOST_S

    def target(self, now_s: float, here_m: tuple[float, float, float], home_m: tuple[float, float, float],
               params: ParamSet) -> FollowPoint:
        """The follow point (world NWU), its velocity, and the yaw towards the target."""
        report = self.report
        assert report is not None
        dt = max(0.0, now_s - self.t_s) if self.filtered_m is not None else 0.0
        self.t_s = now_s
        seen = _extrapolated(report, now_s)
        rs = params["FLW_TGT_RS"]
        if self.filtered_m is None or rs <= 0.0:
            self.filtered_m = seen  # type: ignore[assignment]
        else:  # predicted with the reported velocity, then pulled towards the report: no lag at a steady speed
            k = 1.0 - math.exp(-dt * (1.0 - rs) / rs) if rs < 1.0 else 0.0
            predicted = [f + v * dt for f, v in zip(self.filtered_m, report.velocity_m_s)]
            self.filtered_m = tuple(p + k * (s - p) for p, s in zip(predicted, seen))  # type: ignore[assignment]
        tx, ty, tz = self.filtered_m  # type: ignore[misc]
        heading = self.heading_rad if self.heading_rad is not None else math.atan2(here_m[1] - ty, here_m[0] - tx) \
            + math.pi
        wanted = frames.wrap_pi(heading - math.radians(params["FLW_TGT_FA"]))  # clockwise from the heading
        distance = params["FLW_TGT_DST"]
        if self.angle_rad is None:
            self.angle_rad = wanted
        else:
            step = params["FLW_TGT_MAX_VEL"] / max(distance, 1.0) * dt
            turn = frames.wrap_pi(wanted - self.angle_rad)
            self.angle_rad = frames.wrap_pi(self.angle_rad + max(-step, min(step, turn)))
        height = params["FLW_TGT_HT"] + (tz if int(params["FLW_TGT_ALT_M"]) == 2 else home_m[2])
        point = (tx + distance * math.cos(self.angle_rad), ty + distance * math.sin(self.angle_rad), height)
        vx, vy, vz = report.velocity_m_s
        velocity = (vx, vy, vz if int(params["FLW_TGT_ALT_M"]) == 2 else 0.0)
        yaw = math.atan2(ty - here_m[1], tx - here_m[0]) if math.hypot(tx - here_m[0], ty - here_m[1]) > 0.5 \
            else heading
        return point, velocity, yaw

    def target_ardupilot(self, now_s: float, here_m: tuple[float, float, float], yaw_rad: float,
                         params: ParamSet) -> FollowPoint | None:
        """ArduPilot's follow point (world NWU), its velocity and the yaw; None: the lead is
        farther than FOLL_DIST_MAX."""
        report = self.report
        assert report is not None
        lx, ly, lz = _extrapolated(report, now_s)
        if math.dist((lx, ly, lz), here_m) > params["FOLL_DIST_MAX"]:
            return None
        heading = self.heading_rad if self.heading_rad is not None else yaw_rad
        # the offsets' axes in the world (NWU): north and east, or ahead and right of the lead
        if int(params["FOLL_OFS_TYPE"]) == 1:
            ahead, right = (math.cos(heading), math.sin(heading)), (math.sin(heading), -math.cos(heading))
        else:
            ahead, right = (1.0, 0.0), (0.0, -1.0)
        offset = (params["FOLL_OFS_X"], params["FOLL_OFS_Y"], params["FOLL_OFS_Z"])
        if offset == (0.0, 0.0, 0.0):
            if self.offset_m is None:  # where the vehicle is from the lead when FOLLOW begins
                dx, dy, dz = here_m[0] - lx, here_m[1] - ly, here_m[2] - lz
                self.offset_m = (dx * ahead[0] + dy * ahead[1], dx * right[0] + dy * right[1], -dz)
            offset = self.offset_m
        x, y, down = offset
        point = (lx + x * ahead[0] + y * right[0], ly + x * ahead[1] + y * right[1], lz - down)
        velocity = report.velocity_m_s
        behave = int(params["FOLL_YAW_BEHAVE"])
        if behave == 1 and math.hypot(lx - here_m[0], ly - here_m[1]) > 0.5:
            yaw = math.atan2(ly - here_m[1], lx - here_m[0])
        elif behave == 2:
            yaw = heading
        elif behave == 3 and math.hypot(velocity[0], velocity[1]) > MIN_COURSE_SPEED_M_S:
            yaw = math.atan2(velocity[1], velocity[0])
        else:
            yaw = yaw_rad
        return point, velocity, yaw


def _extrapolated(report: Report, now_s: float) -> tuple[float, float, float]:
    """Where the reported target is now, by its reported velocity."""
    ahead = now_s - report.t_s
    x, y, z = (p + v * ahead for p, v in zip(report.position_m, report.velocity_m_s))
    return x, y, z


__all__ = ["TARGET_LOST_S", "Follow", "Report"]
