"""The commander's steady update (Commander.steady_update): a lock-step vehicle that makes it
in steady offboard flight sends, byte for byte, what one that makes the full update at every
slot sends, and decides the same, step by step, through a steady flight and through all
that ends steadiness: the setpoints stopping (the offboard loss), the failure detector's
tilt, the battery's levels, an injected failure, a mode change, a crash, a fence, a
parameter changed in flight, the ground link lost, setpoints the steady update does not
take (velocities), for PX4 and ArduPilot."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.vehicle.simvehicle import KERNEL_ARRAYS
from groundstation.client import Setpoint
from groundstation.flying import setpoint_source
from groundstation.sitl import Sitl
from groundstation.trajectory import from_scenario
from sim import scenarios

#: what the two commanders are compared on, step by step
_COMMANDER = ("mode", "armed", "landed", "target", "_state", "_last_vz", "_battery_level", "_tilted_since",
              "_attitude_failure", "_offboard_times", "setpoint_taken_s", "_breached", "_ground_lost", "_has_flown",
              "_landed_since", "terminated", "position_valid", "_gps_off_since", "_acc_velocity", "_stream_start")


class Twin:
    """One vehicle and its client, every datagram its client reads kept; ``steady`` False:
    the full update at every slot."""

    def __init__(self, steady: bool, params: dict[str, float], flavor: str) -> None:
        self.sitl = Sitl(scenarios.paper_test2(), param_values=params, flavor=flavor)
        vehicle = self.sitl.vehicle
        vehicle.steady_slots = steady
        self.datagrams: list[bytes] = []
        conn = self.sitl.client.conn
        read = conn.recv

        def recv(n=None):
            data = read(n)
            if data:
                self.datagrams.append(bytes(data))
            return data

        conn.recv = recv
        self.steady_updates = 0
        steady_update = vehicle._steady_update

        def counted():
            target = steady_update()
            self.steady_updates += target is not None
            return target

        vehicle._steady_update = counted
        self.steps: list[tuple] = []
        server, cmd = self.sitl.server, vehicle.commander
        step = server.step

        def recorded(seconds):
            step(seconds)
            self.steps.append((vehicle.ticks, *(getattr(cmd, name) for name in _COMMANDER)))

        server.step = recorded

    def close(self) -> None:
        self.sitl.close()


def _fly(script, params: dict[str, float] | None = None, flavor: str = "px4") -> Twin:
    twins = Twin(True, params or {}, flavor), Twin(False, params or {}, flavor)
    try:
        for twin in twins:
            script(twin.sitl.client)
        steady, full = twins
        assert steady.datagrams == full.datagrams  # every byte the ground heard, in order
        assert len(steady.steps) == len(full.steps)
        for a, b in zip(steady.steps, full.steps, strict=True):
            assert a == b, [(name, x, y) for name, x, y in zip(("ticks", *_COMMANDER), a, b, strict=True) if x != y]
        for name in KERNEL_ARRAYS:
            assert np.array_equal(getattr(steady.sitl.vehicle, name), getattr(full.sitl.vehicle, name)), name
        assert full.steady_updates == 0
        return steady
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
def test_a_steady_offboard_flight_makes_the_steady_update_and_sends_the_same_bytes(flavor):
    steady = _fly(lambda c: _offboard(c, 20.0), flavor=flavor)
    assert steady.steady_updates > 1_500  # of about 2,000 slots in offboard


_PARAMS = {"battery": {"BAT1_CAPACITY": 60.0}, "tilt": {"FD_FAIL_R": 1.0, "FD_FAIL_P": 1.0},
           "loss": {"COM_OF_LOSS_T": 0.495}, "link": {"NAV_DLL_ACT": 1, "COM_DL_LOSS_T": 5.0}}


@pytest.mark.parametrize("case", ["loss", "tilt", "battery", "failure", "mode", "crash", "crash-steeper", "ground",
                                  "fence", "param", "link", "velocity"])
def test_what_ends_steadiness_is_taken_at_the_same_slot(case):
    def then(client, stream):
        if case == "loss":  # COM_OF_LOSS_T after the last setpoint: the hold
            stream.stop()
            for _ in range(100):
                client.advance(0.02)
        elif case == "tilt":  # (the limits set before: crossed in flight, at any slot)
            client.advance(10.0)
        elif case == "link":  # the ground's heartbeats stopped: COM_DL_LOSS_T later, NAV_DLL_ACT's hold
            client._next_heartbeat_s = float("inf")
            client.advance(7.0)
        elif case == "battery":
            client.set_param("BAT_LOW_THR", 0.5)
            client.advance(15.0)
        elif case == "failure":
            client.set_param("SYS_FAILURE_EN", 1)
            client.inject_failure("gps", "off")
            client.advance(8.0)  # (EKF2_NOAID_TOUT later: the position estimate invalid, a descent)
        elif case.startswith("crash"):  # down into the ground, fast: the crash check, near the ground
            stream.stop()
            client.stream_setpoints(Setpoint(0.0, 0.0, 30.0 if case == "crash" else 45.0), 50.0)
            client.advance(4.0)
        elif case == "ground":  # low over the ground (within 0.2 m: near it), then down onto it slowly
            stream.stop()
            client.stream_setpoints(Setpoint(0.0, 0.0, -0.15), 50.0)
            client.advance(8.0)
            client.stop_streams()
            client.stream_setpoints(Setpoint(0.0, 0.0, 0.3), 50.0)
            client.advance(4.0)
        elif case == "fence":  # a distance from home the trajectory is past: the breach's action
            client.set_param("GF_MAX_HOR_DIST", 0.3)
            client.advance(3.0)
        elif case == "param":  # the loss limit lowered in flight, then the setpoints stopped
            client.set_param("COM_OF_LOSS_T", 0.25)
            client.advance(1.0)
            stream.stop()
            client.advance(1.0)
        elif case == "velocity":  # velocity setpoints: the full update at every slot
            stream.stop()
            client.stream_setpoints(Setpoint(0.0, 0.0, -5.0, velocity_ned_m_s=(1.0, 0.0, 0.0)), 50.0)
            client.advance(2.0)
        else:
            stream.stop()
            client.send_setpoint(Setpoint(0.0, 0.0, -2.0))
            client.hold()
            client.advance(2.0)

    steady = _fly(lambda c: _offboard(c, 6.0, then), _PARAMS.get(case))
    assert steady.steady_updates > 200
    texts = " ".join(t for _, _, t in steady.sitl.client.telemetry.status_texts)
    expected = {"loss": "offboard setpoints lost", "tilt": "attitude failure", "battery": "battery low",
                "crash": "crash", "crash-steeper": "crash", "fence": "geofence", "param": "offboard setpoints lost",
                "link": "ground link lost", "failure": "position estimate invalid",
                "ground": "landing detected"}.get(case, "")
    assert expected in texts
