"""Suite-wide setup: the kernels are compiled once, before the workers start.

With a cold kernel cache (a fresh checkout, or the first run after a kernel module
changed) every ``quadfcu serve`` the tests start would compile the kernels itself before it
sends its first heartbeat, several at once on the workers, and a client that waits 20 s for
a heartbeat (MAVSDK's discovery) would give up. Compiling them here, in the process that
starts the workers, fills the cache they all load from. The cold start itself is tested on
its own cache (tests/test_mavsdk_missions.py).
"""

from __future__ import annotations

import os

import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_auto_num_workers(config) -> int | None:
    """``-n auto``: one worker more than the cores. The slowest tests are ground tools
    (DroneKit, MAVSDK, MAVProxy) flying a vehicle on the wall clock, waiting most of the
    time: a third worker on two cores takes the suite from about 9 to 7.5 minutes.
    PYTEST_XDIST_AUTO_NUM_WORKERS, when set, decides instead."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None  # (xdist's own reading of it)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return cores + 1


def pytest_configure(config) -> None:
    if hasattr(config, "workerinput"):  # a pytest-xdist worker: the controller has done it
        return
    from fcu.lab.flight import fly_batch
    from fcu.mavlink.server import warm_up
    from sim import scenarios

    warm_up()
    fly_batch([scenarios.get("hover")], duration_s=0.01)
