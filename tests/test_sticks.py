"""Flying by sticks in lock-step over real UDP with pymavlink's codec: MANUAL_CONTROL in PX4's
POSCTL, ALTCTL and STABILIZED, RC_CHANNELS_OVERRIDE in ArduPilot's LOITER and ALT_HOLD, the
sticks moving the vehicle as the parameters scale them, the stick-loss failsafe with its
timing, RC_CHANNELS, and bad or unwanted input refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.vehicle.modes import Flavor, Mode

from .lockstep import M, Rig

POSCTL, ALTCTL, STABILIZED = 3, 2, 7  # PX4 main modes
LOITER, ALT_HOLD = 5, 2  # ArduCopter modes
RATES = {"RC_CHANNELS": 5.0}


def dead(v, dz=0.1):
    """The sticks' dead zone, rescaled (fcu.vehicle.sticks)."""
    return 0.0 if abs(v) <= dz else math.copysign((abs(v) - dz) / (1.0 - dz), v)


class Pilot:
    """Sticks at 20 Hz (simulated), the vehicle's path every 50 ms."""

    def __init__(self, rig):
        self.rig = rig
        self.rows: list[tuple] = []  # t, x, y, z, vx, vy, vz, roll, pitch, yaw (inside)

    def fly(self, seconds, x=0, y=0, z=500, r=0, rc=None):
        rig = self.rig
        for _ in range(int(round(seconds / 0.05))):
            if rc is None:
                rig.gcs.mav.manual_control_send(1, x, y, z, r, 0)
            else:
                rig.gcs.mav.rc_channels_override_send(1, 1, *rc, 0, 0, 0, 0)
            rig.step(0.05)
            v = rig.vehicle
            self.rows.append((v.t_s, *v.position_m, *v.velocity_m_s, *v.attitude_rad))
        return np.array(self.rows)


def engaged(rig, main, mode):
    """A pilot holding the sticks centred, then the PX4 main mode ``main`` (``mode`` inside)."""
    pilot = Pilot(rig)
    pilot.fly(0.5)
    set_mode(rig, main)
    assert rig.vehicle.commander.mode is mode
    return pilot


def set_mode(rig, main, px4=True):
    if px4:
        ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, 0)
    else:
        ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main)
    assert ack.result == M.MAV_RESULT_ACCEPTED


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    r.take_off(10.0 + 488.0)
    r.step(5.0)
    yield r
    r.close()


def test_posctl_full_stick_reaches_mpc_vel_manual_then_centred_holds(rig):
    pilot = engaged(rig, POSCTL, Mode.POSITION)
    z0 = rig.vehicle.position_m[2]
    rows = pilot.fly(8.0, x=1000)  # full forward, heading north
    v_max = rig.vehicle.params["MPC_VEL_MANUAL"]
    late = rows[rows[:, 0] > rows[-1, 0] - 1.5]
    assert late[:, 4].mean() == pytest.approx(v_max, abs=0.3)  # north at MPC_VEL_MANUAL
    assert np.abs(late[:, 5]).max() < 0.3 and np.abs(rows[:, 3] - z0).max() < 0.5
    rows = pilot.fly(6.0)  # centred: it brakes and stays
    stopped = rows[rows[:, 0] > rows[-1, 0] - 2.0]
    assert np.hypot(stopped[:, 4], stopped[:, 5]).max() < 0.1
    assert np.ptp(stopped[:, 1]) < 0.1
    # half a stick right: dead zone and rescaling, in the heading's frame (right of north is east: -y)
    rows = pilot.fly(6.0, y=500)
    late = rows[rows[:, 0] > rows[-1, 0] - 1.0]
    assert late[:, 5].mean() == pytest.approx(-dead(0.5) * v_max, abs=0.2)
    pilot.fly(4.0)
    # the throttle: full up climbs at MPC_Z_VEL_MAX_UP; the yaw stick turns at its share of MPC_MAN_Y_MAX
    rows = pilot.fly(4.0, z=1000, r=500)
    late = rows[rows[:, 0] > rows[-1, 0] - 1.0]
    assert late[:, 6].mean() == pytest.approx(rig.vehicle.params["MPC_Z_VEL_MAX_UP"], abs=0.1)
    rate = np.degrees(np.diff(np.unwrap(late[:, 9])) / np.diff(late[:, 0]))
    assert rate.mean() == pytest.approx(-dead(0.5) * rig.vehicle.params["MPC_MAN_Y_MAX"], abs=3.0)  # right: cw


def test_altctl_sticks_tilt_the_vehicle_and_the_height_holds(rig):
    pilot = engaged(rig, ALTCTL, Mode.ALTITUDE)
    z0 = rig.vehicle.position_m[2]
    rows = pilot.fly(2.0, y=500)
    late = rows[rows[:, 0] > rows[-1, 0] - 1.0]
    tilt = dead(0.5) * rig.vehicle.params["MPC_MAN_TILT_MAX"]
    assert np.degrees(late[:, 7]).mean() == pytest.approx(tilt, abs=1.0)  # rolled right
    assert late[-1, 5] < -1.0  # so it accelerates east
    assert np.abs(rows[:, 3] - z0).max() < 0.5  # the height held
    rows = pilot.fly(3.0)
    assert abs(math.degrees(rows[-1, 7])) < 0.5  # centred: level (and drifting on: no position hold)


def test_stabilized_mid_throttle_is_the_hover_thrust(rig):
    pilot = engaged(rig, STABILIZED, Mode.STABILIZED)
    rows = pilot.fly(3.0)
    assert abs(rows[-1, 6]) < 0.3  # mid stick: MPC_THR_HOVER, about a hover
    rows = pilot.fly(1.5, z=800)
    assert rows[-1, 6] > 1.0  # more throttle climbs
    rows = pilot.fly(2.0, x=500, z=500)
    tilt = dead(0.5) * rig.vehicle.params["MPC_MAN_TILT_MAX"]
    assert math.degrees(rows[-1, 8]) == pytest.approx(tilt, abs=1.0)  # forward stick: nose down (theta > 0)


def test_stick_loss_in_posctl_triggers_nav_rcl_act_after_com_rc_loss_t(rig):
    pilot = engaged(rig, POSCTL, Mode.POSITION)
    pilot.fly(1.0, x=300)
    rig.gcs.texts()
    t0 = rig.vehicle.t_s
    assert rig.until(lambda: rig.vehicle.commander.mode is not Mode.POSITION, 3.0, dt=0.01)
    assert rig.vehicle.t_s - t0 == pytest.approx(rig.vehicle.params["COM_RC_LOSS_T"], abs=0.06)
    assert rig.vehicle.commander.mode is Mode.RTL  # NAV_RCL_ACT 2
    rig.step(0.1)
    assert "failsafe: sticks lost, returning" in "".join(rig.gcs.texts())


def test_rc_channels_reports_the_sticks_and_bad_or_unwanted_input_is_refused(rig):
    pilot = Pilot(rig)
    pilot.fly(0.5, x=400, y=-200, z=700, r=100)
    msg = rig.gcs.last("RC_CHANNELS")
    assert msg.chancount == 4 and (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw) == (1400, 1300,
                                                                                                   1700, 1550)
    rig.gcs.texts()
    rig.gcs.mav.manual_control_send(1, 2000, 0, 500, 0, 0)
    rig.step(0.05)
    assert "MANUAL_CONTROL refused: x, y, z and r must be -1000..1000" in "".join(rig.gcs.texts())
    rig.vehicle.set_param("COM_RC_IN_MODE", 0)  # RC only: no joystick
    rig.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
    rig.step(0.05)
    assert "COM_RC_IN_MODE 0" in "".join(rig.gcs.texts())


def test_ardupilot_rc_override_flies_loiter_and_alt_hold_and_low_throttle_returns():
    rig = Rig(flavor=Flavor.ARDUPILOT, rates=RATES)
    try:
        rig.take_off(10.0)
        rig.step(5.0)
        pilot = Pilot(rig)
        centre = (1500, 1500, 1500, 1500)
        pilot.fly(0.5, rc=centre)
        set_mode(rig, LOITER, px4=False)
        rows = pilot.fly(8.0, rc=(1500, 1000, 1500, 1500))  # pitch low: full forward
        late = rows[rows[:, 0] > rows[-1, 0] - 1.5]
        assert late[:, 4].mean() == pytest.approx(rig.vehicle.params["MPC_VEL_MANUAL"], abs=0.3)  # LOIT_SPEED
        pilot.fly(6.0, rc=centre)
        set_mode(rig, ALT_HOLD, px4=False)
        assert rig.vehicle.commander.mode is Mode.ALTITUDE
        rows = pilot.fly(2.0, rc=(1750, 1500, 1500, 1500))
        tilt = dead(0.5) * rig.vehicle.params["MPC_MAN_TILT_MAX"]  # ANGLE_MAX
        assert math.degrees(rows[-1, 7]) == pytest.approx(tilt, abs=1.0)
        rig.gcs.texts()
        pilot.fly(0.2, rc=(1500, 1500, 950, 1500))  # throttle below FS_THR_VALUE: the radio failsafe
        assert rig.vehicle.commander.mode is Mode.RTL  # FS_THR_ENABLE 1
        assert "throttle below FS_THR_VALUE" in "".join(rig.gcs.texts())
    finally:
        rig.close()


def test_ground_link_loss_takes_nav_dll_act_after_com_dl_loss_t(rig):
    gcs = rig.gcs

    def heartbeat():
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    heartbeat()
    rig.step(12.0)  # NAV_DLL_ACT 0 (PX4's default): nothing happens
    assert rig.vehicle.commander.mode is Mode.HOLD
    rig.vehicle.set_param("NAV_DLL_ACT", 2)
    rig.vehicle.set_param("COM_DL_LOSS_T", 5.0)
    gcs.texts()
    heartbeat()
    rig.step(0.05)
    t0 = rig.vehicle.t_s
    assert rig.until(lambda: rig.vehicle.commander.mode is Mode.RTL, 8.0, dt=0.02)
    assert rig.vehicle.t_s - t0 == pytest.approx(5.0, abs=0.1)
    heartbeat()
    rig.step(0.1)
    text = "".join(gcs.texts())
    assert "failsafe: ground link lost, returning" in text and "ground link back" in text


def test_quadgcs_sticks_flies_by_keyboard_under_a_pseudo_terminal(tmp_path):
    """``quadgcs sticks`` with a real pseudo-terminal as its keyboard: W three times flies
    forward at the stick's share of MPC_VEL_MANUAL, space stops it, arrow up climbs, Q holds."""
    import os
    import pty
    import re

    from .test_quadgcs import gcs, gcs_start, vehicle

    prflt = tmp_path / "sticks.params"
    # (at --speed 5, COM_RC_LOSS_T's 0.5 s are 0.1 s of wall time: a loaded machine could lose the sticks)
    prflt.write_text("COM_DISARM_PRFLT 0\nCOM_RC_LOSS_T 5\n")
    with vehicle("--params", prflt) as (url, _):
        assert gcs("arm", "--connect", url).rc == 0
        assert gcs("takeoff", "--altitude", "3", "--wait", "--connect", url).rc == 0
        keyboard, terminal = pty.openpty()
        proc = gcs_start("sticks", "--connect", url, stdin=terminal)
        os.close(terminal)
        try:
            proc.wait_for("sticks in POSCTL")

            def state(predicate, what):
                for _ in range(200):
                    line = proc.wait_for("m/s, heading")
                    m = re.search(r"POSCTL: +(\S+) m/s, heading +(\S+) deg, +(\S+) m up", line)
                    if m and predicate(*(float(g) for g in m.groups())):
                        return line
                raise AssertionError(f"never {what}:\n{proc.stdout}")

            os.write(keyboard, b"www")  # pitch 0.6 forward
            line = state(lambda v, h, up: v > 5.0, "flying forward")
            assert "pitch +0.60" in line
            speed = float(state(lambda v, h, up: True, "a line").split("POSCTL:")[1].split("m/s")[0])
            assert speed == pytest.approx(dead(0.6) * 10.0, abs=0.3)  # its share of MPC_VEL_MANUAL
            os.write(keyboard, b" ")  # centred: it stops
            state(lambda v, h, up: v < 0.1, "stopped")
            os.write(keyboard, b"\x1b[A\x1b[A")  # throttle 0.7: climbing
            state(lambda v, h, up: up > 4.0, "climbing")
            os.write(keyboard, b"q")
            proc.finish(20)
        finally:
            os.close(keyboard)
        assert proc.rc == 0 and "sticks released: holding" in proc.stdout, proc.stderr
    r = gcs("sticks", "--connect", "udpin:127.0.0.1:9", "--timeout", "0.5")  # no terminal
    assert r.rc == 2 and "run it in a terminal" in r.stderr
