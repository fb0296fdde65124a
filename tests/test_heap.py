"""The start-up's objects frozen out of the garbage collector's full passes (sim.heap):
once per process, by the first lock-step harness or served vehicle, with what comes later
still collected. Each case runs in a fresh interpreter, whose collector nothing else touched."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def _run(code: str) -> None:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_first_lockstep_vehicle_freezes_the_startup_once_and_later_ones_are_still_collected():
    _run("""
        import gc, weakref
        from groundstation.sitl import Sitl
        assert gc.get_freeze_count() == 0
        first = Sitl()
        frozen = gc.get_freeze_count()
        assert frozen > 50_000, frozen  # the modules, the dialect, the kernels
        second = Sitl()
        assert gc.get_freeze_count() <= frozen  # once per process (a frozen object freed leaves it)
        vehicle = weakref.ref(second.vehicle)
        second.client.arm()
        second.client.advance(1.0)
        second.close()
        del second
        gc.collect()
        assert vehicle() is None  # made after the freeze: collected as ever
        first.close()
    """)


def test_a_fleet_and_a_served_vehicle_freeze_after_their_warm_up():
    _run("""
        import gc
        from groundstation.sitl import fleet
        with fleet(3) as f:
            f.advance(0.5)
        assert gc.get_freeze_count() > 50_000
    """)
    _run("""
        import gc
        from fcu.mavlink.server import warm_up
        warm_up()
        assert gc.get_freeze_count() > 50_000
    """)
