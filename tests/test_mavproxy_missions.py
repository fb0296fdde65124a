"""Missions, fences and rally points through a real MAVProxy 1.8.75 (headless, commands on its standard input, as
in ``tests/test_mavproxy.py``), in both flavors: ``wp load`` of a QGC WPL 110 file, ``wp list`` (what it prints
and the ``way.txt`` it saves), ``wp clear``; ``fence load`` / ``fence list`` / ``fence clear``; ``rally load`` /
``rally list`` / ``rally clear``; and in the ArduPilot flavor ``mode auto`` + ``arm throttle`` flying the loaded
mission.

What MAVProxy 1.8.75 sends is read from the vehicle's own tlog (``quadfcu serve --log``): with pymavlink 2.4.50
its ``fence`` and ``rally`` modules are the mission-protocol ones (``mavwp.MissionItemProtocol_Fence`` /
``_Rally`` exist, so the legacy ``fenceitem_protocol`` / ``rallypoint_protocol`` modules with FENCE_POINT and
RALLY_POINT are not loaded), in both flavors: MISSION_COUNT / MISSION_ITEM_INT with mission_type 1 (fence) and 2
(rally). A pymavlink :class:`~tests.mavsdk_helpers.Observer` on a second link records what the vehicle says.
"""

from __future__ import annotations

import contextlib
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from .mavsdk_helpers import Observer, free_port, tlog_messages

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (pip install --no-deps MAVProxy)")

from .test_mavproxy import MavProxy  # after the skip: it needs MAVProxy too

M = mavutil.mavlink
MODULES = "param,arm,mode,cmdlong,misc,wp,fence,rally"
HOME = (47.397742, 8.545594, 488.0)  # quadfcu serve's default
AP_AUTO = 3
REL, GLOBAL, MISSION_FRAME = M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL, M.MAV_FRAME_MISSION
FLAVORS = ["px4", "ardupilot"]


def offset(north_m: float, east_m: float) -> tuple[float, float]:
    r = 6_371_000.0
    return (HOME[0] + math.degrees(north_m / r),
            HOME[1] + math.degrees(east_m / (r * math.cos(math.radians(HOME[0])))))


def metres(lat: float, lon: float, north_m: float, east_m: float) -> float:
    """Horizontal distance from (lat, lon) to the point ``north_m``, ``east_m`` from home."""
    r = 6_371_000.0
    n = math.radians(lat - HOME[0]) * r - north_m
    e = math.radians(lon - HOME[1]) * r * math.cos(math.radians(HOME[0])) - east_m
    return math.hypot(n, e)


# a QGC WPL 110 line: seq current frame command p1 p2 p3 p4 lat lon alt autocontinue
Row = tuple[int, int, int, float, float, float, float, float, float, float, int]


def row(frame: int, command: int, params=(0.0, 0.0, 0.0, 0.0), north: float | None = 0.0, east: float = 0.0,
        alt: float = 0.0, current: int = 0, autocontinue: int = 1) -> Row:
    lat, lon = (0.0, 0.0) if north is None else offset(north, east)
    return (current, frame, command, *params, lat, lon, alt, autocontinue)


def wpl(rows: list[Row]) -> str:
    lines = ["QGC WPL 110"]
    for seq, (cur, frame, cmd, p1, p2, p3, p4, lat, lon, alt, auto) in enumerate(rows):
        lines.append("\t".join([str(seq), str(cur), str(frame), str(cmd), *(f"{p:.6f}" for p in (p1, p2, p3, p4)),
                                f"{lat:.8f}", f"{lon:.8f}", f"{alt:.6f}", str(auto)]))
    return "\n".join(lines) + "\n"


def read_wpl(path: Path) -> list[Row]:
    """The rows of a QGC WPL 110 file as MAVProxy saves it."""
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110", lines[:1]
    out = []
    for line in lines[1:]:
        if not line.strip() or line.startswith("#"):
            continue
        a = line.split()
        out.append((int(a[1]), int(a[2]), int(a[3]), *map(float, a[4:11]), int(a[11])))
    return out


LATLON_SAVED = 6.5e-7
"""How close a saved latitude or longitude comes to the one written: MAVProxy sends int(x * 1e7) (truncated: up
to 1e-7 deg), the vehicle keeps that, and pymavlink's save writes it with %f (rounded to 1e-6 deg, 0.1 m)."""
LATLON_PRINTED = 1.5e-7  # `list` prints %.10f: only the truncation to 1e-7 deg, and the 1e-8 of the file written


def same_rows(got: list[Row], want: list[Row], skip_current: bool = True) -> bool:
    """Rows equal: lat/lon to LATLON_SAVED, the rest to 1e-5."""
    if len(got) != len(want):
        return False
    for g, w in zip(got, want):
        for i, (a, b) in enumerate(zip(g, w)):
            if i == 0 and skip_current:
                continue
            if abs(a - b) > (LATLON_SAVED if i in (7, 8) else 1e-5):
                return False
    return True


@contextlib.contextmanager
def session(tmp_path: Path, flavor: str, speed: float = 5.0):
    """``quadfcu serve`` (its tlog in ``tmp_path/tlog``) sending to MAVProxy and to an :class:`Observer`; yields
    (mavproxy, observer) once MAVProxy has seen the vehicle and downloaded its parameters."""
    mp_port, observer = free_port(), Observer()
    log = open(tmp_path / "serve.log", "w")  # closed in the finally below
    serve = subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{mp_port}",
         "--link", f"udpout:127.0.0.1:{observer.port}", "--speed", str(speed), "--flavor", flavor,
         "--log", str(tmp_path / "tlog")],
        stdout=log, stderr=subprocess.STDOUT,
    )
    mavproxy = None
    try:
        assert observer.wait("HEARTBEAT", timeout=30) is not None, "no heartbeat from quadfcu serve"
        mavproxy = MavProxy(mp_port, tmp_path / "mavproxy", MODULES)
        mavproxy.expect(r"online system 1", timeout=20)
        mavproxy.expect(r"Received \d+ parameters", timeout=30)
        yield mavproxy, observer
    except BaseException:
        log.flush()
        print("--- quadfcu serve:\n" + (tmp_path / "serve.log").read_text()[-3000:])
        if mavproxy is not None:
            print("--- MAVProxy:\n" + mavproxy.output[-6000:])
        print(f"--- the vehicle said: {observer.texts()[-40:]}")
        raise
    finally:
        if mavproxy is not None:
            mavproxy.close()
        serve.terminate()
        try:
            serve.wait(timeout=10)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait(timeout=5)
        log.close()
        observer.close()


def state_dir(tmp_path: Path) -> Path:
    return tmp_path / "mavproxy" / "state"


def listed(mp: MavProxy, at: int, count: int) -> list[tuple]:
    """The item lines `wp|fence|rally list` printed after ``at``: (command, frame, lat, lon, alt, p1..p4, cur, auto)."""
    pattern = (r"^(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=(-?[\d.]+) p2=(-?[\d.]+) p3=(-?[\d.]+) "
               r"p4=(-?[\d.]+|nan) cur=(\d) auto=(\d)\s*$")
    lines = [m.groups() for m in re.finditer(pattern, mp.output[at:], re.M)]
    assert len(lines) >= count, mp.output[at:][-2000:]
    return [(int(g[0]), int(g[1]), *map(float, g[2:9]), int(g[9]), int(g[10])) for g in lines[:count]]


def mission_rows(flavor: str) -> list[Row]:
    rows = [row(REL, M.MAV_CMD_NAV_TAKEOFF, alt=5.0, current=1),
            row(REL, M.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, 0.0, 0.0), 15.0, 0.0, 5.0),
            row(MISSION_FRAME, M.MAV_CMD_DO_CHANGE_SPEED, (1.0, 2.0, -1.0, 0.0), north=None),
            row(REL, M.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, 0.0, 0.0), 15.0, 15.0, 5.0),
            row(REL, M.MAV_CMD_NAV_LAND, north=15.0, east=15.0)]
    if flavor == "ardupilot":  # item 0 is home: a placeholder, as Mission Planner and MAVProxy write it
        rows = [row(GLOBAL, M.MAV_CMD_NAV_WAYPOINT, alt=HOME[2], current=0), *rows]
    return rows


@pytest.mark.parametrize("flavor", FLAVORS)
def test_wp_load_list_clear(tmp_path, flavor):
    rows = mission_rows(flavor)
    (tmp_path / "mission.txt").write_text(wpl(rows))
    with session(tmp_path, flavor) as (mp, obs):
        at = mp.send(f"wp load {tmp_path / 'mission.txt'}")
        mp.expect(rf"Loaded {len(rows)} waypoints from", at)
        mp.expect(rf"Sent all {len(rows)} waypoints", at)
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", at)
        total = len(rows) - (flavor == "ardupilot")  # MISSION_CURRENT.total: ArduPilot counts without home
        assert obs.wait("MISSION_CURRENT",
                        lambda m: m.total == total and m.mission_state == M.MISSION_STATE_NOT_STARTED, 5) is not None

        at = mp.send("wp list")
        mp.expect(rf"Requesting {len(rows)} waypoints", at)
        mp.expect(rf"Saved {len(rows)} waypoints to .*way\.txt", at)
        printed = listed(mp, at, len(rows))
        saved = read_wpl(state_dir(tmp_path) / "way.txt")
        want = list(rows)
        if flavor == "ardupilot":  # home as the vehicle has it: NAV_WAYPOINT, frame GLOBAL, altitude AMSL
            want[0] = row(GLOBAL, M.MAV_CMD_NAV_WAYPOINT, alt=HOME[2])
        assert same_rows(saved, want), (saved, want)
        for (command, frame, lat, lon, alt, *_), w in zip(printed, want):
            assert (command, frame) == (w[2], w[1])
            assert abs(lat - w[7]) < LATLON_PRINTED and abs(lon - w[8]) < LATLON_PRINTED
            assert alt == pytest.approx(w[9], abs=1e-5)
        # one item is current: item 0, where the mission starts (PX4) or home, the mission not started (ArduPilot)
        assert [r[0] for r in saved] == [1] + [0] * (len(rows) - 1)

        at = mp.send("wp clear")
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", at)
        assert obs.wait("MISSION_CURRENT", lambda m: m.mission_state == M.MISSION_STATE_NO_MISSION, 5) is not None
        at = mp.send("wp list")
        # ArduPilot keeps home as item 0 of an empty mission
        mp.expect(rf"Requesting {int(flavor == 'ardupilot')} waypoints", at)

    sent = tlog_messages(tmp_path / "tlog", {"MISSION_COUNT", "MISSION_CLEAR_ALL"})
    from_mp = [m for m in sent if m.get_srcSystem() == 255]
    assert [(m.get_type(), m.mission_type) for m in from_mp] == [("MISSION_COUNT", 0), ("MISSION_CLEAR_ALL", 0)]
    assert from_mp[0].count == len(rows)


def fence_rows() -> list[Row]:
    square = [(-60.0, -60.0), (60.0, -60.0), (60.0, 60.0), (-60.0, 60.0)]
    rows = [row(GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (4.0, 0.0, 0.0, 0.0), n, e)
            for n, e in square]
    rows.append(row(GLOBAL, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, (5.0, 0.0, 0.0, 0.0), 25.0, 25.0))
    rows.append(row(GLOBAL, M.MAV_CMD_NAV_FENCE_RETURN_POINT, north=-10.0, alt=10.0))
    return rows


def rally_rows() -> list[Row]:
    return [row(REL, M.MAV_CMD_NAV_RALLY_POINT, north=30.0, alt=10.0, autocontinue=0),
            row(REL, M.MAV_CMD_NAV_RALLY_POINT, north=-30.0, east=10.0, alt=12.0, autocontinue=0)]


@pytest.mark.parametrize("flavor", FLAVORS)
def test_fence_and_rally_load_list_clear(tmp_path, flavor):
    fence, rally = fence_rows(), rally_rows()
    (tmp_path / "fence.txt").write_text(wpl(fence))
    (tmp_path / "rally.txt").write_text(wpl(rally))
    # MAVProxy's older fence file: one "lat lon" a line, the return point first, the closing vertex last
    corners = [offset(-5.0, 0.0), offset(-40.0, -40.0), offset(40.0, -40.0), offset(40.0, 40.0),
               offset(-40.0, 40.0), offset(-40.0, -40.0)]
    (tmp_path / "fence-points.txt").write_text("".join(f"{lat:.8f} {lon:.8f}\n" for lat, lon in corners))
    with session(tmp_path, flavor) as (mp, _obs):
        at = mp.send(f"fence load {tmp_path / 'fence.txt'}")
        mp.expect(rf"Sent all {len(fence)} fence items", at)
        mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", at)
        at = mp.send("fence list")
        mp.expect(rf"Saved {len(fence)} fence items to .*fence-items\.txt", at)
        assert same_rows(read_wpl(state_dir(tmp_path) / "fence-items.txt"), fence)
        assert [c for c, *_ in listed(mp, at, len(fence))] == [r[2] for r in fence]

        at = mp.send(f"rally load {tmp_path / 'rally.txt'}")
        mp.expect(rf"Sent all {len(rally)} rally items", at)
        mp.expect(r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED", at)
        at = mp.send("rally list")
        mp.expect(rf"Saved {len(rally)} rally items to .*rally-items\.txt", at)
        assert same_rows(read_wpl(state_dir(tmp_path) / "rally-items.txt"), rally)

        # the older point-list fence file: a return point and a 4-vertex inclusion polygon (the closing point
        # dropped), sent by the mission protocol too
        at = mp.send(f"fence load {tmp_path / 'fence-points.txt'}")
        mp.expect(r"Sent all 5 fence items", at)
        mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", at)
        at = mp.send("fence list")
        mp.expect(r"Saved 5 fence items to .*fence-items\.txt", at)
        saved = read_wpl(state_dir(tmp_path) / "fence-items.txt")
        assert [r[2] for r in saved] == [M.MAV_CMD_NAV_FENCE_RETURN_POINT] + \
            [M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
        assert [r[3] for r in saved[1:]] == [4.0] * 4
        for (*_, lat, lon, _alt, _auto), (want_lat, want_lon) in zip(saved, corners[:5]):
            assert abs(lat - want_lat) < LATLON_SAVED and abs(lon - want_lon) < LATLON_SAVED

        at = mp.send("fence clear")
        mp.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", at)
        at = mp.send("rally clear")
        mp.expect(r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED", at)
        at = mp.send("fence list")
        mp.expect(r"Requesting 0 fence items", at)
        at = mp.send("rally list")
        mp.expect(r"Requesting 0 rally items", at)

    # what MAVProxy sent: the mission protocol with mission_type 1 and 2, never the legacy FENCE_* / RALLY_*
    sent = [m for m in tlog_messages(tmp_path / "tlog", {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                                                         "MISSION_CLEAR_ALL", "FENCE_POINT", "FENCE_FETCH_POINT",
                                                         "RALLY_POINT", "RALLY_FETCH_POINT"})
            if m.get_srcSystem() == 255]
    assert not [m for m in sent if m.get_type().startswith(("FENCE", "RALLY"))]
    assert [(m.get_type(), m.mission_type, getattr(m, "count", None)) for m in sent
            if m.get_type() != "MISSION_ITEM_INT"] == [
        ("MISSION_COUNT", 1, len(fence)), ("MISSION_COUNT", 2, len(rally)), ("MISSION_COUNT", 1, 5),
        ("MISSION_CLEAR_ALL", 1, None), ("MISSION_CLEAR_ALL", 2, None)]
    # every item of each upload, of its type (an item may come twice: the vehicle asks again after 0.25 s)
    items = {(m.mission_type, m.seq) for m in sent if m.get_type() == "MISSION_ITEM_INT"}
    assert items == {(1, seq) for seq in range(len(fence))} | {(2, seq) for seq in range(len(rally))}


def test_ardupilot_mode_auto_arm_throttle_flies_the_loaded_mission(tmp_path):
    """ArduCopter's way with MAVProxy: `wp load`, `mode auto`, `arm throttle`: the mission starts at arming."""
    rows = mission_rows("ardupilot")
    (tmp_path / "mission.txt").write_text(wpl(rows))
    with session(tmp_path, "ardupilot") as (mp, obs):
        at = mp.send(f"wp load {tmp_path / 'mission.txt'}")
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", at)
        at = mp.send("mode auto")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
        assert obs.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.custom_mode == AP_AUTO, 10) is not None
        mp.expect(r"\bAUTO> |Mode AUTO\b", at)
        mark = obs.mark()
        at = mp.send("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", at)
        mp.expect(r"\bARMED\b", at)
        # items 1 (takeoff) .. 5 (land) done in order; home (0) is never flown
        assert obs.wait("MISSION_ITEM_REACHED", lambda m: m.seq == 5, 60, mark) is not None, \
            [m.seq for _, m in obs.messages("MISSION_ITEM_REACHED", mark)]
        mp.expect(r"\bDISARMED\b", at, timeout=30)
        reached = obs.messages("MISSION_ITEM_REACHED", mark)
        assert [m.seq for _, m in reached] == [1, 2, 3, 4, 5]
        at_item = {m.seq: t for t, m in reached}
        positions = obs.messages("GLOBAL_POSITION_INT", mark)

        def near(t_sim: float):
            return min(positions, key=lambda p: abs(p[0] - t_sim))[1]

        for seq, (north, east) in ((2, (15.0, 0.0)), (4, (15.0, 15.0))):
            p = near(at_item[seq])
            # the acceptance radius 2 m, and at 5 m/s 1 m for the timing: MISSION_ITEM_REACHED carries no time of
            # its own (it gets the last time_boot_ms heard) and the nearest 5 Hz position sample is up to 0.1 s away
            assert metres(p.lat * 1e-7, p.lon * 1e-7, north, east) < 2.0 + 1.0, (seq, p)
            assert p.relative_alt / 1000.0 == pytest.approx(5.0, abs=0.9)
        # after the DO_CHANGE_SPEED (item 3), the second leg at 2 m/s
        leg = [math.hypot(m.vx, m.vy) / 100.0 for t, m in positions if at_item[3] + 1.0 <= t <= at_item[4]]
        assert leg and max(leg) <= 2.0 + 0.2, max(leg, default=None)
        last = positions[-1][1]
        assert metres(last.lat * 1e-7, last.lon * 1e-7, 15.0, 15.0) < 1.0 and abs(last.relative_alt) < 150
        assert "mission: complete" in obs.texts(mark)
        # MAVProxy followed it: "waypoint N" on each MISSION_CURRENT change
        for seq in (2, 3, 4, 5):
            mp.expect(rf"\bwaypoint {seq}\b", at)
