"""Flight test 2 flown over MAVLink (setpoints streamed at 50 Hz with their feed-forward,
shaping off) against the same flight flown headless with ``--setpoint-rate 50``."""

from __future__ import annotations

import numpy as np
import pytest

from fcu import frames
from fcu.control.closed_loop import L
from fcu.lab.flight import fly_scenario
from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.mavlink.telemetry import RATES_NORMAL
from fcu.vehicle.simvehicle import SimVehicle
from sim import scenarios
from sim.state import R

from .lockstep import Gcs, M

RATE = 50.0
SECONDS = 30.0
POS_VEL_ACC_YAW = 0b1000_0000_0000  # everything but the yaw rate


def test_paper_test2_over_mavlink_matches_the_headless_flight():
    scenario = scenarios.paper_test2()
    headless = fly_scenario(scenario, setpoint_rate_hz=RATE, duration_s=SECONDS, log_every=10)

    gcs = Gcs()
    vehicle = SimVehicle(scenario)
    vehicle.set_param("SHP_ENABLE", 0)
    link = UdpOutLink("127.0.0.1", gcs.port, 1, 1)
    server = MavlinkServer(vehicle, [(link, RATES_NORMAL)])
    gcs.peer = ("127.0.0.1", link.local_port)  # where the vehicle listens
    try:
        origin = vehicle.position_m  # LOCAL_NED's origin: the spawn point
        samples = scenario.reference.sample(np.arange(0.0, SECONDS + 1e-9, 1.0 / RATE))

        def send(row):
            n, e, d = frames.ned_from_nwu(row[R.X] - origin[0], row[R.Y] - origin[1], row[R.Z] - origin[2])
            vn, ve, vd = frames.ned_from_nwu(row[R.VX], row[R.VY], row[R.VZ])
            an, ae, ad = frames.ned_from_nwu(row[R.AX], row[R.AY], row[R.AZ])
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_VEL_ACC_YAW,
                                                       n, e, d, vn, ve, vd, an, ae, ad, -row[R.PSI], 0.0)

        # at t = 0: the first setpoint, offboard, arm (as a script would, before any time passes)
        send(samples[0])
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0,
                                  0, 0, 0, 0)
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        rows = []
        per_sample = int(round(1.0 / RATE / 0.01))
        for k in range(int(SECONDS / 0.01)):
            if k % per_sample == 0 and k:
                send(samples[k // per_sample])
            rows.append((*vehicle.position_m, vehicle.attitude_rad[2]))
            server.step(0.01)
            if k % 20 == 0:
                gcs.pump()
                gcs.inbox.clear()
        assert vehicle.commander.mode.value == "offboard" and vehicle.commander.armed
    finally:
        server.close()
        gcs.close()
    flown = np.array(rows)
    ref = headless.log
    n = min(len(flown), len(ref))
    for i, col in enumerate((L.X, L.Y, L.Z)):
        np.testing.assert_allclose(flown[:n, i], ref[:n, col], atol=2e-4)  # float32 setpoints
    ise_mav = np.sum((ref[:n, L.REF_X] - flown[:n, 0]) ** 2) * 0.01
    ise_headless = np.sum((ref[:n, L.REF_X] - ref[:n, L.X]) ** 2) * 0.01
    assert ise_mav == pytest.approx(ise_headless, rel=1e-3)
