"""Suite-wide setup: the kernels are compiled once, before the workers start.

With a cold kernel cache (a fresh checkout, or the first run after a kernel module
changed) every ``quadfcu serve`` the tests start would compile the kernels itself before it
sends its first heartbeat, several at once on the workers, and a client that waits 20 s for
a heartbeat (MAVSDK's discovery) would give up. Compiling them here, in the process that
starts the workers, fills the cache they all load from. The cold start itself is tested on
its own cache (tests/test_mavsdk_missions.py).
"""

from __future__ import annotations


def pytest_configure(config) -> None:
    if hasattr(config, "workerinput"):  # a pytest-xdist worker: the controller has done it
        return
    from fcu.lab.flight import fly_batch
    from fcu.vehicle.simvehicle import warm_up
    from sim import scenarios

    warm_up()
    fly_batch([scenarios.get("hover")], duration_s=0.01)
