"""Two commander slots in one compiled call (fcu.vehicle.steady): a lock-step vehicle that
flies them so sends, byte for byte, what one that flies every slot on its own sends, and
ends in the same state, through a steady offboard flight and through what ends steadiness
between two slots: the setpoints stopping (the offboard loss), the failure detector's tilt
with a low FD_FAIL_R, a battery reaching its levels, an injected failure, a mode change."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.vehicle.simvehicle import KERNEL_ARRAYS
from groundstation.client import Setpoint
from groundstation.flying import setpoint_source
from groundstation.sitl import Sitl
from groundstation.trajectory import from_scenario
from sim import scenarios

#: what the two commanders are compared on at the end
_COMMANDER = ("mode", "armed", "landed", "target", "_state", "_last_vz", "_battery_level", "_tilted_since",
              "_attitude_failure", "_offboard_times", "setpoint_taken_s")


class Twin:
    """One vehicle and its client, every datagram its client reads kept; ``fused`` False:
    each slot flown on its own."""

    def __init__(self, fused: bool, params: dict[str, float], flavor: str = "px4") -> None:
        self.sitl = Sitl(scenarios.paper_test2(), param_values=params, flavor=flavor)
        self.sitl.server.fly_two_slots = fused
        self.datagrams: list[bytes] = []
        conn = self.sitl.client.conn
        read = conn.recv

        def recv(n=None):
            data = read(n)
            if data:
                self.datagrams.append(bytes(data))
            return data

        conn.recv = recv
        self.fused_slots = 0
        advance_two = self.sitl.vehicle.advance_two_slots

        def counted(edge):
            flown = advance_two(edge)
            self.fused_slots += flown == 20
            return flown

        self.sitl.vehicle.advance_two_slots = counted
        #: after every lock-step step: the clock and what the commander decided
        self.steps: list[tuple] = []
        server, cmd = self.sitl.server, self.sitl.vehicle.commander
        step = server.step

        def recorded(seconds):
            step(seconds)
            self.steps.append((self.sitl.vehicle.ticks, *(getattr(cmd, name) for name in _COMMANDER)))

        server.step = recorded

    def close(self) -> None:
        self.sitl.close()


def _fly(script, params: dict[str, float] | None = None, flavor: str = "px4") -> tuple[Twin, Twin]:
    twins = Twin(True, params or {}, flavor), Twin(False, params or {}, flavor)
    try:
        for twin in twins:
            script(twin.sitl.client)
        fused, alone = twins
        assert fused.datagrams == alone.datagrams  # every byte the ground heard, in order
        assert fused.steps == alone.steps  # step by step, the commander's decisions and state
        for name in KERNEL_ARRAYS:
            assert np.array_equal(getattr(fused.sitl.vehicle, name), getattr(alone.sitl.vehicle, name)), name
        for name in _COMMANDER:
            assert getattr(fused.sitl.vehicle.commander, name) == getattr(alone.sitl.vehicle.commander, name), name
        assert alone.fused_slots == 0
        return twins
    finally:
        for twin in twins:
            twin.close()


def _offboard(client, seconds: float, then=None) -> None:
    trajectory = from_scenario(scenarios.paper_test2())
    client.set_param("SHP_ENABLE", 0)
    client.arm()
    stream = client.start_offboard(setpoint_source(trajectory, 50.0), 50.0, duration_s=trajectory.duration_s)
    client.advance(seconds)
    if then is not None:
        then(client, stream)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_a_steady_offboard_flight_flies_every_second_slot_fused_and_sends_the_same_bytes(flavor):
    fused, _ = _fly(lambda c: _offboard(c, 20.0), flavor=flavor)
    assert fused.fused_slots > 300  # of about 1,000 steps: where no stream or event fell due in between


@pytest.mark.parametrize("case", ["loss", "tilt", "battery", "failure", "mode", "crash", "crash-steeper"])
def test_what_ends_steadiness_between_two_slots_is_taken_at_the_same_slot(case):
    # (setpoints are stamped at the commander's last update, the one between two slots: a loss
    # limit of 0.495 s falls due at a slot between two as well)
    params = {"battery": {"BAT1_CAPACITY": 60.0}, "tilt": {"FD_FAIL_R": 1.0, "FD_FAIL_P": 1.0},
              "loss": {"COM_OF_LOSS_T": 0.495}}.get(case, {})

    def then(client, stream):
        if case == "loss":  # COM_OF_LOSS_T after the last setpoint, at a slot between two: the hold
            stream.stop()
            for _ in range(100):
                client.advance(0.02)
        elif case == "tilt":  # (the limits set before: the tilt crosses them in flight, at any slot)
            client.advance(10.0)
        elif case == "battery":
            client.set_param("BAT_LOW_THR", 0.5)
            client.advance(15.0)
        elif case == "failure":
            client.set_param("SYS_FAILURE_EN", 1)
            client.inject_failure("gps", "off")
            client.advance(3.0)
        elif case.startswith("crash"):  # down into the ground, fast: the crash check, near the ground
            stream.stop()
            client.stream_setpoints(Setpoint(0.0, 0.0, 30.0 if case == "crash" else 45.0), 50.0)
            client.advance(4.0)
        else:
            stream.stop()
            client.send_setpoint(Setpoint(0.0, 0.0, -2.0))
            client.hold()
            client.advance(2.0)

    fused, _ = _fly(lambda c: _offboard(c, 6.0, then), params)
    assert fused.fused_slots > 50
    texts = " ".join(t for _, _, t in fused.sitl.client.telemetry.status_texts)
    expected = {"loss": "offboard setpoints lost", "tilt": "attitude failure", "battery": "battery low",
                "failure": "", "mode": "", "crash": "crash", "crash-steeper": "crash"}[case]
    assert expected in texts
