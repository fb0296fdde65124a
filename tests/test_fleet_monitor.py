"""``quadgcs monitor`` watching a fleet: a real ``quadfcu serve --count 3`` (a subprocess, at
2x real time) whose vehicles all send to one UDP port per ground station (a link each),
quadgcs subprocesses listening there; another of the fleet's ports lets the test command
one vehicle while the monitor watches."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

from groundstation.fleet import SharedLink

from .mavclient import free_udp_port, stop
from .test_quadgcs import gcs_start

SPEED = 2.0


def _row(text: str, system: int) -> str:
    """The --once table's row of ``system``."""
    for line in text.splitlines():
        if line.split()[:1] == [str(system)]:
            return line
    raise AssertionError(f"no row for system {system} in:\n{text}")


def test_monitor_shows_a_row_per_vehicle_and_each_ones_link():
    port, one_port, unknown_port, side = (free_udp_port() for _ in range(4))
    url = f"udpin:127.0.0.1:{port}"
    links = [a for p in (port, one_port, unknown_port, side) for a in ("--link", f"udpout:127.0.0.1:{p}")]
    fleet = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--count", "3", "--speed", str(SPEED),
                              "--no-default-links", *links], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        runs = {
            "table": gcs_start("monitor", "--once", "--connect", url, "--timeout", "60"),
            "one": gcs_start("monitor", "--once", "--system", "2", "--connect", f"udpin:127.0.0.1:{one_port}",
                             "--timeout", "60"),
            "unknown": gcs_start("monitor", "--once", "--system", "9", "--connect",
                                 f"udpin:127.0.0.1:{unknown_port}", "--timeout", "8"),
            "two ids": gcs_start("monitor", "--system", "1-2", "--connect", url),
        }
        for proc in runs.values():
            proc.finish(90)
            proc.check_clean()
        table = runs["table"]
        assert table.rc == 0, table.stderr
        assert table.stdout.splitlines()[0].split()[:4] == ["system", "link", "mode", "armed"]
        for system in (1, 2, 3):
            row = _row(table.stdout, system)
            assert re.search(r"OK \d+\.\d s", row) and "LOITER" in row and " no " in row, row
            assert int(row.split()[-1]) > 20, row  # its messages per second
        assert "vehicle: system" not in table.stdout  # not the one-vehicle view
        one = runs["one"]
        assert one.rc == 0, one.stderr
        assert f"vehicle: system 2, px4 via udpin:127.0.0.1:{one_port}\n" in one.stdout
        assert "mode: LOITER" in one.stdout
        unknown = runs["unknown"]
        assert unknown.rc == 3, unknown.stderr
        assert "no heartbeat from system 9 within 8 s" in unknown.stderr
        assert "heard: systems 1, 2, 3" in unknown.stderr
        assert runs["two ids"].rc == 2 and "give one system id" in runs["two ids"].stderr

        # as on a terminal: the fleet's table, drawn by rich (meanwhile, on the port now free)
        drawn = subprocess.Popen([sys.executable, "-m", "groundstation.cli", "monitor", "--duration", "2.5",
                                  "--connect", f"udpin:127.0.0.1:{unknown_port}", "--timeout", "60"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 env={**os.environ, "FORCE_COLOR": "1", "COLUMNS": "120"})
        # live, not on a terminal: a line per vehicle per second, and each one's link events
        live = gcs_start("monitor", "--duration", "60", "--connect", url)
        for system in (1, 2, 3):
            live.wait_for(f"system {system} link up", timeout=20)
        live.wait_for("system 3 link OK")
        with SharedLink(f"udpin:127.0.0.1:{side}") as other:  # another ground station arms vehicle 2
            other.wait_systems([2], 10)
            two = other.client(2)
            two.arm()
            two.close()
        armed = live.wait_for("system 2 link OK", timeout=10)
        t_end = time.monotonic() + 10
        while "armed yes" not in armed and time.monotonic() < t_end:
            armed = live.wait_for("system 2 link OK", timeout=5)
        assert "armed yes" in armed, armed
        assert "armed no" in live.wait_for("system 1 link OK") and "armed no" in live.wait_for("system 3 link OK")
        out, err = drawn.communicate(timeout=60)
        assert drawn.returncode == 0 and "Traceback" not in err, err
        assert f"3 vehicles via udpin:127.0.0.1:{unknown_port}" in out and "\x1b[" in out
        stop(fleet)  # every vehicle goes silent
        lost: set[str] = set()  # (the three lines come in any order)
        while len(lost) < 3:
            line = live.wait_for("LINK LOST", timeout=15)
            lost |= {f"system {s}" for s in (1, 2, 3) if f"system {s} LINK LOST" in line}
        assert lost == {"system 1", "system 2", "system 3"}
        live.wait_for("link LOST")
        live.popen.terminate()
        live.finish(10)
    finally:
        stop(fleet)
