"""``quadgcs mission|fence|rally`` as a user runs them: subprocesses talking MAVLink over UDP to
``quadfcu serve`` (another subprocess, at 5x real time), their output, files and exit codes checked."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from groundstation.plans import MissionItem, Plan, numbered, read_plan, read_wpl, write_plan
from sim.errors import ConfigError

from .mavclient import free_udp_port
from .test_groundstation_missions import at, square_plan
from .test_quadgcs import gcs, gcs_start, vehicle

DATA = Path(__file__).parent / "data"


def _loiter_plan() -> Plan:
    """Take off, a waypoint, loiter without end at a second one (the mission waits there for a new current
    item, whatever the timing), a third waypoint, land."""
    loiter = at(10, 10, 3, M.MAV_CMD_NAV_LOITER_UNLIM)
    items = list(square_plan(10.0, 3.0).mission)
    items[2] = loiter
    return Plan(numbered(items), home=square_plan().home)


def test_bad_files_and_usage_are_refused_before_connecting(tmp_path):
    nobody = f"udpin:127.0.0.1:{free_udp_port()}"
    plan = json.loads((DATA / "sample.plan").read_text())
    plan["mission"]["items"][1]["params"] = plan["mission"]["items"][1]["params"][:6]
    broken = tmp_path / "broken.plan"
    broken.write_text(json.dumps(plan))
    with pytest.raises(ConfigError) as expected:
        read_plan(broken)
    wpl = tmp_path / "bad.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3\t8.5\t488\t1\n"
                   "1\t0\t3\t16\t0\t0\t0\t0\t91.5\t8.5\t10\t1\n")  # latitude 91.5
    link = ("--connect", nobody, "--timeout", "0.5")
    runs = {
        "bad plan": gcs_start("mission", "upload", broken, *link),
        "bad wpl": gcs_start("mission", "upload", wpl, *link),
        "extension": gcs_start("mission", "upload", tmp_path / "route.txt", *link),
        "download extension": gcs_start("mission", "download", tmp_path / "out.json", *link),
        "fence in wpl": gcs_start("fence", "upload", DATA / "sample.waypoints", *link),
        "rally to wpl": gcs_start("rally", "download", tmp_path / "rally.waypoints", *link),
        "missing": gcs_start("fence", "upload", tmp_path / "missing.plan", *link),
        "usage": gcs_start("mission", "current", "next", *link),
        "no vehicle": gcs_start("mission", "status", *link),
        "help": gcs_start("mission", "upload", "--help"),
    }
    for proc in runs.values():
        proc.finish(30)
        proc.check_clean()
    for name in ("bad plan", "bad wpl", "extension", "download extension", "fence in wpl", "rally to wpl", "missing",
                 "usage"):
        r = runs[name]
        assert r.rc == 2 and r.stderr.startswith(("quadgcs: error:", "usage:")), (name, r.stderr)
        assert "no heartbeat" not in r.stderr, name  # refused before connecting
    assert runs["bad plan"].stderr == f"quadgcs: error: {expected.value}\n"  # groundstation.plans' own message
    assert "mission item 1: params: 6 values, expected 7" in runs["bad plan"].stderr
    assert "line 3" in runs["bad wpl"].stderr and "91.5" in runs["bad wpl"].stderr
    assert ".plan or a QGC WPL 110 .waypoints" in runs["extension"].stderr
    assert "holds a mission only (use a .plan file for the fence)" in runs["fence in wpl"].stderr
    assert "rally points" in runs["rally to wpl"].stderr and not (tmp_path / "rally.waypoints").exists()
    assert "missing.plan" in runs["missing"].stderr
    r = runs["no vehicle"]
    assert r.rc == 3 and "no heartbeat" in r.stderr and nobody in r.stderr, r.stderr
    r = runs["help"]
    assert r.rc == 0 and "--mission-only" in r.stdout and "exit codes" in r.stdout


def test_upload_download_clear_a_plan_and_a_refusal(tmp_path):
    sample = read_plan(DATA / "sample.plan")
    bad = tmp_path / "bad.plan"
    items = list(sample.mission)
    items[3] = MissionItem(3, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan, 50_000, 0, -10)
    write_plan(Plan(numbered(items), home=sample.home), bad)
    with vehicle() as (url, _):
        r = gcs("mission", "upload", DATA / "sample.plan", "--connect", url)
        assert r.rc == 0, r.stderr
        assert r.stdout == "uploaded to system 1 (px4): mission of 15 items, fence of 5 items, 2 rally points\n"
        for name in ("back.plan", "back.waypoints"):
            r = gcs("mission", "download", tmp_path / name, "--connect", url)
            assert r.rc == 0 and str(tmp_path / name) in r.stdout, r.stderr
        r = gcs("fence", "download", tmp_path / "fence.plan", "--connect", url)
        assert r.rc == 0 and "fence of 5 items" in r.stdout, r.stderr
        back = read_plan(tmp_path / "back.plan")
        assert (back.mission, back.fence, back.rally) == (sample.mission, sample.fence, sample.rally)
        assert read_wpl(tmp_path / "back.waypoints").mission == sample.mission
        fence = read_plan(tmp_path / "fence.plan")
        assert fence.fence == sample.fence and fence.mission == fence.rally == ()
        # refused by the vehicle: exit 1, its result and reason; the plan on board stays
        r = gcs("mission", "upload", bad, "--connect", url)
        assert r.rc == 1, r.stderr
        assert "upload of the mission: UNSUPPORTED_FRAME" in r.stderr and "frame LOCAL_NED" in r.stderr
        r = gcs("mission", "status", "--connect", url)
        assert r.rc == 0 and "mission: item 0 (1/15), NOT_STARTED, not in mission mode" in r.stdout, r.stdout
        assert re.search(r"plan ids: mission 0x[0-9a-f]{8}, fence 0x[0-9a-f]{8}", r.stdout), r.stdout
        # one type at a time: --mission-only leaves the fence (and the rally points cleared here)
        assert gcs("rally", "clear", "--connect", url).rc == 0
        r = gcs("mission", "upload", DATA / "sample.plan", "--mission-only", "--connect", url)
        assert r.rc == 0 and r.stdout.endswith(": mission of 15 items\n"), r.stdout
        r = gcs("mission", "download", tmp_path / "now.plan", "--connect", url)
        assert "mission of 15 items, fence of 5 items, 0 rally points" in r.stdout, r.stdout
        assert gcs("fence", "clear", "--connect", url).rc == 0
        r = gcs("fence", "upload", tmp_path / "fence.plan", "--connect", url)
        assert r.rc == 0 and r.stdout.endswith(": fence of 5 items\n"), r.stdout
        # the live view, as on a terminal: a mission not started, given up after --wait-timeout (exit 1)
        live = subprocess.run([sys.executable, "-m", "groundstation.cli", "mission", "status", "--follow",
                               "--wait-timeout", "1", "--connect", url], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "FORCE_COLOR": "1", "COLUMNS": "120"})
        assert live.returncode == 1 and "not finished within 1 s" in live.stderr, live.stderr
        assert "quadgcs mission: system 1" in live.stdout and "NOT_STARTED" in live.stdout and "\x1b[" in live.stdout
        r = gcs("mission", "clear", "--all", "--connect", url)
        assert r.rc == 0 and "mission, fence and rally points" in r.stdout
        r = gcs("mission", "status", "--connect", url)
        assert "NO_MISSION" in r.stdout, r.stdout


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_fly_a_mission_pause_resume_skip_an_item_and_follow_it_to_the_end(tmp_path, flavor):
    write_plan(_loiter_plan(), tmp_path / "loiter.plan")
    first = 1 if flavor == "ardupilot" else 0  # ArduPilot's item 0 is home
    by_mode = ("--mode",) if flavor == "ardupilot" else ()
    viewer = free_udp_port()  # the follower listens on a port of its own: the vehicle sends to both
    with vehicle("--flavor", flavor, "--link", f"udpout:127.0.0.1:{viewer}") as (url, _):
        assert gcs("mission", "upload", tmp_path / "loiter.plan", "--connect", url).rc == 0
        # followed from the start: MISSION_ITEM_REACHED are events, a later follower misses the earlier ones
        follow = gcs_start("mission", "start", "--arm", *by_mode, "--follow", "--wait-timeout", "120", "--connect",
                           f"udpin:127.0.0.1:{viewer}")
        how = "mode AUTO" if by_mode else "MISSION_START"
        follow.wait_for(f"mission started ({how}, from the current item)")
        follow.wait_for(f"reached {first}, {first + 1}, {first + 2} ", timeout=60)  # at the loiter point, staying
        r = gcs("mission", "pause", *by_mode, "--connect", url)
        assert r.rc == 0 and "paused" in r.stdout, r.stderr
        follow.wait_for("PAUSED", timeout=20)
        r = gcs("mission", "status", "--connect", url)
        assert f"item {first + 2} (3/5), PAUSED" in r.stdout and "mode LOITER" in r.stdout, r.stdout
        r = gcs("mission", "current", first + 4, "--connect", url)  # past the last waypoint: land
        assert r.rc == 0 and f"current mission item: {first + 4}" in r.stdout, r.stderr
        assert gcs("mission", "resume", *by_mode, "--connect", url).rc == 0
        follow.finish(60)
        follow.check_clean()
        assert follow.rc == 0, follow.stderr
        reached = ", ".join(str(first + k) for k in (0, 1, 2, 4))  # item 3 skipped
        assert follow.out[-1] == f"mission finished: COMPLETE, item 5/5, reached items {reached}\n", follow.out[-3:]
        states = [line.split(" | ")[0].split()[-1] for line in follow.out[1:-1]]
        assert "PAUSED" in states and states[-1] == "COMPLETE"
