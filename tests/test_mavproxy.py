"""``quadfcu serve`` driven by a real MAVProxy, headless, through its standard input.

MAVProxy is installed without its (large, mostly GUI) dependency set::

    pip install --no-deps MAVProxy==1.8.75

It then runs on what the project already needs (pymavlink, pyserial; numpy and Pillow
only feed the ``terrain`` and ``adsb`` modules, which these tests do not load). The
tests are skipped where MAVProxy is not installed.

MAVProxy reads commands from stdin only in its interactive mode: ``--daemon`` and
``--non-interactive`` never read stdin (the main thread just sleeps), so they can only be
driven by ``--cmd`` at start-up. Interactive mode with a pipe for stdin needs no terminal
and no display (``input()`` on a pipe, no readline), so each test starts MAVProxy that way,
without console and map modules, with a small module list (``param`` then downloads the
parameters with PARAM_REQUEST_LIST instead of first trying MAVLink FTP), its state and
``$HOME`` (MAVProxy creates ``~/.mavproxy``) in a temporary folder.

Each test also listens to the vehicle on a second UDP link with pymavlink, to check what
MAVProxy prints against what the vehicle really sends.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fcu.control.params import SPECS
from fcu.frames import EARTH_RADIUS_M
from fcu.mavlink.telemetry import ARDUPILOT_GROUPS
from fcu.vehicle.ardupilot import ALIASES
from fcu.vehicle.failures import SIM_PARAMS

from .mavclient import Client, M, free_udp_port, px4_mode

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (pip install --no-deps MAVProxy)")

#: ArduPilot: with Copter's names, SITL's failure parameters (SIM_) and the stream rates (SRn_) of
#: mavproxy_session's two links
N_PARAMS = {"px4": len(SPECS), "ardupilot": len(SPECS) + len(ALIASES) + len(SIM_PARAMS) + 2 * len(ARDUPILOT_GROUPS)}
MODULES = "param,arm,mode,cmdlong,misc"  # no console, map, ftp, terrain, adsb ...
#: MAVProxy 1.8.75's default modules, less terrain and adsb (numpy / Pillow)
MAVPROXY_DEFAULT_MODULES = ("log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,"
                            "cmdlong,battery,output,layout")
PX4_AUTO_FLAGS = 29  # pymavlink's px4_map base mode for AUTO modes: CUSTOM | AUTO | GUIDED | STABILIZE
AUTO, LOITER, TAKEOFF, LAND, RTL = 4, 3, 2, 6, 5
POSCTL, OFFBOARD = 3, 6
AP_GUIDED, AP_LOITER, AP_RTL, AP_LAND, AP_POSHOLD = 4, 5, 6, 9, 16


class Divergence(AssertionError):
    """The one check of an xfail test that MAVProxy and the emulator do not agree on."""


class MavProxy:
    """A MAVProxy subprocess, fed commands on stdin, its stdout collected by a thread."""

    def __init__(self, port: int, workdir: Path, modules: str = MODULES) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, HOME=str(workdir), PYTHONUNBUFFERED="1", MPLCONFIGDIR=str(workdir / "mpl"))
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
             f"--state-basedir={workdir / 'state'}", f"--default-modules={modules}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=workdir, env=env,
        )
        self._buf = ""
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        fd = self.proc.stdout.fileno()
        while True:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                return
            if not chunk:
                return
            with self._lock:
                self._buf += chunk.decode("utf-8", "replace")

    @property
    def output(self) -> str:
        with self._lock:
            return self._buf

    def mark(self) -> int:
        return len(self.output)

    def send(self, line: str) -> int:
        """Type ``line``; returns the output position from which to look for its effect."""
        mark = self.mark()
        assert self.proc.poll() is None, f"MAVProxy exited ({self.proc.returncode}):\n{self.output[-3000:]}"
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()
        return mark

    def find(self, pattern: str, since: int = 0) -> re.Match | None:
        return re.compile(pattern).search(self.output, since)

    def expect(self, pattern: str, since: int = 0, timeout: float = 10.0) -> re.Match:
        end = time.monotonic() + timeout
        while True:
            m = self.find(pattern, since)
            if m is not None:
                return m
            if time.monotonic() > end or self.proc.poll() is not None:
                raise AssertionError(f"MAVProxy did not print /{pattern}/ within {timeout:g} s; it printed:\n"
                                     f"{self.output[since:][-3000:]}")
            time.sleep(0.05)

    def close(self) -> None:
        # `exit` only sets MAVProxy's stop event; its main thread leaves input() at end of file
        with contextlib.suppress(OSError, ValueError):
            if self.proc.poll() is None:
                self.proc.stdin.write(b"exit\n")
                self.proc.stdin.flush()
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._reader.join(timeout=5)
        self.proc.stdout.close()


def show_until(mp, name: str, pattern: str, timeout: float = 15.0) -> None:
    """``param show NAME`` until MAVProxy prints ``pattern``: it takes the vehicle's echo of
    a set in its own time, so one look straight after the set can race it."""
    end = time.monotonic() + timeout
    while True:
        at = mp.send(f"param show {name}")
        try:
            mp.expect(pattern, at, timeout=1.5)
            return
        except AssertionError:
            if time.monotonic() > end:
                raise


@contextlib.contextmanager
def mavproxy_session(tmp_path: Path, flavor: str = "px4", speed: float = 2.0, modules: str = MODULES):
    """``quadfcu serve`` sending to MAVProxy and to a pymavlink observer; yields (mavproxy, observer).

    Returns once MAVProxy has seen the vehicle and downloaded its parameters."""
    mp_port, obs_port = free_udp_port(), free_udp_port()
    observer = Client(obs_port)
    log = open(tmp_path / "serve.log", "w")  # closed in the finally below
    serve = subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{mp_port}",
         "--link", f"udpout:127.0.0.1:{obs_port}", "--speed", str(speed), "--flavor", flavor],
        stdout=log, stderr=subprocess.STDOUT,
    )
    mavproxy = None
    try:
        assert observer.heartbeat(timeout=30) is not None, "no heartbeat from quadfcu serve"
        mavproxy = MavProxy(mp_port, tmp_path / "mavproxy", modules)
        mavproxy.expect(r"online system 1", timeout=20)
        mavproxy.expect(rf"Received {N_PARAMS[flavor]} parameters", timeout=30)
        yield mavproxy, observer
    except BaseException:
        log.flush()
        print("--- quadfcu serve:\n" + (tmp_path / "serve.log").read_text()[-3000:])
        if mavproxy is not None:
            print("--- MAVProxy:\n" + mavproxy.output[-6000:])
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


def vehicle_hb(observer: Client, condition, timeout: float = 10.0):
    return observer.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() == 1 and condition(m))


def expect_mode(mp: MavProxy, name: str, since: int = 0, timeout: float = 10.0) -> re.Match:
    """MAVProxy's view of the mode: its prompt (set at once) or its "Mode X" line (at most one per 2 s)."""
    return mp.expect(rf"\b{name}> |Mode {name}\b", since, timeout)


def fresh_hb(observer: Client, timeout: float = 5.0):
    """The vehicle's next heartbeat after what the observer's socket had queued (messages pile up there)."""
    end = time.monotonic() + 2.0
    while time.monotonic() < end and observer.conn.recv_match(blocking=False) is not None:
        pass
    return vehicle_hb(observer, lambda m: True, timeout)


def armed(m) -> bool:
    return bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def param_read(observer: Client, name: str, timeout: float = 5.0):
    """PARAM_VALUE of ``name``, asked for by the observer itself."""
    for _ in range(3):
        observer.mav.param_request_read_send(1, 1, name.encode(), -1)
        msg = observer.recv("PARAM_VALUE", timeout / 3, lambda m: m.param_id == name)
        if msg is not None:
            return msg
    return None


def as_int32(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


# --- PX4 ---------------------------------------------------------------------------------------


def test_px4_arm_throttle_reported_armed_then_auto_disarm(tmp_path):
    with mavproxy_session(tmp_path) as (mp, obs):
        expect_mode(mp, "LOITER")  # PX4 AUTO.LOITER (4, 3), as pymavlink's interpret_px4_mode names it
        at = mp.send("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", at)
        mp.expect(r"\bARMED\b", at)
        assert vehicle_hb(obs, lambda m: armed(m) and m.autopilot == M.MAV_AUTOPILOT_PX4
                          and px4_mode(m) == (AUTO, LOITER)) is not None
        # PX4 disarms by itself when no takeoff follows (COM_DISARM_PRFLT, 10 s simulated)
        mp.expect(r"\bDISARMED\b", at, timeout=20)
        assert vehicle_hb(obs, lambda m: not armed(m)) is not None


@pytest.mark.xfail(
    strict=True, raises=Divergence,
    reason="MAVProxy 1.8.75 bug, emulator-independent: for MAV_AUTOPILOT_PX4, mode_mapping() is pymavlink's "
           "px4_map whose values are (base_mode, main, sub) tuples; MAVProxy's `mode NAME` passes that tuple to "
           "mavutil.set_mode() -> set_mode_px4(), which only unpacks str modes, so command_long_send() gets the "
           "tuple as param1 and MAVProxy prints 'ERROR in command [...]: required argument is not a float'. "
           "Nothing is sent to the vehicle (same for a bare `POSCTL`).")
def test_px4_mode_command_by_name(tmp_path):
    with mavproxy_session(tmp_path) as (mp, obs):
        expect_mode(mp, "LOITER")
        at = mp.send("mode")
        mp.expect(r"Available modes:.*\bPOSCTL\b.*\bLAND\b", at)  # pymavlink's px4_map is in use
        at = mp.send("mode POSCTL")
        if vehicle_hb(obs, lambda m: px4_mode(m) == (POSCTL, 0), timeout=5) is None:
            raise Divergence(f"`mode POSCTL` did not change the mode; MAVProxy printed:\n{mp.output[at:][-1500:]}")
        expect_mode(mp, "POSCTL", at)


def test_px4_modes_takeoff_offboard_land_through_command_long(tmp_path):
    """The MAV_CMD_DO_SET_MODE that MAVProxy's `mode` means to send (pymavlink's px4_map), sent with `long`."""
    with mavproxy_session(tmp_path) as (mp, obs):
        expect_mode(mp, "LOITER")
        at = mp.send("long MAV_CMD_DO_SET_MODE 1 3")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (POSCTL, 0)) is not None
        expect_mode(mp, "POSCTL", at)
        at = mp.send(f"long MAV_CMD_DO_SET_MODE {PX4_AUTO_FLAGS} {AUTO} {LOITER}")
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (AUTO, LOITER)) is not None
        expect_mode(mp, "LOITER", at)
        # QGroundControl's order: takeoff (NaN: default altitude) first, then arm
        at = mp.send("long MAV_CMD_NAV_TAKEOFF 0 0 0 nan nan nan nan")
        mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", at)
        at = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", at)
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (AUTO, TAKEOFF) and armed(m)) is not None
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (AUTO, LOITER) and armed(m), timeout=15) is not None
        pos = obs.recv("LOCAL_POSITION_NED", 5)
        assert pos is not None and -pos.z == pytest.approx(2.5, abs=0.2)
        # OFFBOARD needs a setpoint stream: MAVProxy's `repeat` sends `position 0 0 0` at 10 Hz
        at = mp.send("repeat add 0.1 position 0 0 0")
        mp.expect(r"x:0\.000000, y:0\.000000, z:0\.000000[\s\S]*x:0\.0", at)
        at = mp.send(f"long MAV_CMD_DO_SET_MODE {PX4_AUTO_FLAGS} {OFFBOARD}")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (OFFBOARD, 0)) is not None
        expect_mode(mp, "OFFBOARD", at)
        at = mp.send(f"repeat clean;long MAV_CMD_DO_SET_MODE {PX4_AUTO_FLAGS} {AUTO} {RTL}")
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (AUTO, RTL)) is not None
        at = mp.send(f"long MAV_CMD_DO_SET_MODE {PX4_AUTO_FLAGS} {AUTO} {LAND}")
        assert vehicle_hb(obs, lambda m: px4_mode(m) == (AUTO, LAND)) is not None
        expect_mode(mp, "LAND", at)
        mp.expect(r"\bDISARMED\b", at, timeout=25)
        assert vehicle_hb(obs, lambda m: not armed(m)) is not None


def test_px4_parameters(tmp_path):
    with mavproxy_session(tmp_path) as (mp, obs):
        at = mp.send("param fetch")
        mp.expect(r"Requested parameter list", at)
        mp.expect(rf"Received {N_PARAMS['px4']} parameters", at, timeout=20)
        at = mp.send("param show MPC_XY_CRUISE")
        mp.expect(r"MPC_XY_CRUISE\s+5\.0\b", at)
        # an INT32 in PX4's bytewise encoding, which MAVProxy decodes for MAV_AUTOPILOT_PX4
        at = mp.send("param show SYS_AUTOSTART")
        mp.expect(r"SYS_AUTOSTART\s+10016(?![\d.])", at)
        # set: the vehicle's PARAM_VALUE echo is what `param show` shows afterwards
        mp.send("param set MPC_XY_CRUISE 4")
        assert obs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "MPC_XY_CRUISE" and m.param_value == 4.0) \
            or param_read(obs, "MPC_XY_CRUISE").param_value == 4.0
        show_until(mp, "MPC_XY_CRUISE", r"MPC_XY_CRUISE\s+4\.0\b")
        # an INT32 set: MAVProxy encodes it bytewise (the type it learned from the download)
        mp.send("param set SYS_AUTOSTART 4001")
        msg = obs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "SYS_AUTOSTART" and as_int32(m.param_value) == 4001)
        msg = msg or param_read(obs, "SYS_AUTOSTART")
        assert msg.param_type == M.MAV_PARAM_TYPE_INT32 and as_int32(msg.param_value) == 4001
        show_until(mp, "SYS_AUTOSTART", r"SYS_AUTOSTART\s+4001(?![\d.])")
        # out of range: refused, the echo keeps 4.0 and MAVProxy gives up after its retries
        at = mp.send("param set MPC_XY_CRUISE 500")
        mp.expect(r"AP: param set refused: .*MPC_XY_CRUISE", at)
        mp.expect(r"Failed to set MPC_XY_CRUISE to 500 \(invalid returned value 4\.0\)", at, timeout=15)
        assert param_read(obs, "MPC_XY_CRUISE").param_value == 4.0
        assert not mp.find(r"Failed to set (SYS_AUTOSTART|MPC_XY_CRUISE to 4\b)")


def test_px4_parameters_with_mavproxy_default_modules(tmp_path):
    """MAVProxy's default module list: `param` first tries MAVLink FTP (@PARAM/param.pck); the PX4 flavor
    serves no such file and answers the open at once with a NAK (FileNotFound), so MAVProxy falls back to
    PARAM_REQUEST_LIST without waiting for its FTP timeout (about 12 s)."""
    with mavproxy_session(tmp_path, speed=5.0, modules=MAVPROXY_DEFAULT_MODULES) as (mp, _obs):
        at = mp.send("param show MPC_XY_CRUISE")
        mp.expect(r"MPC_XY_CRUISE\s+5\.0\b", at)
        assert not mp.find(r"Failed to load module")


# --- ArduPilot ---------------------------------------------------------------------------------------


def test_ardupilot_modes_on_the_ground(tmp_path):
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        expect_mode(mp, "LOITER")  # custom_mode 5 in ArduCopter's numbering
        at = mp.send("mode")
        mp.expect(r"Available modes:.*\bGUIDED\b.*\bLOITER\b.*\bPOSHOLD\b", at)  # ArduCopter's map (MAV_TYPE 2)
        for name, number in (("POSHOLD", AP_POSHOLD), ("GUIDED", AP_GUIDED), ("LOITER", AP_LOITER)):
            at = mp.send(f"mode {name}")
            mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
            assert vehicle_hb(obs, lambda m, n=number: m.custom_mode == n) is not None, name
            expect_mode(mp, name, at)
        # ArduCopter refuses to arm in RTL
        at = mp.send("mode RTL")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_RTL) is not None
        at = mp.send("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: DENIED", at)
        assert not mp.find(r"\bARMED\b")


def test_ardupilot_guided_arm_takeoff_rtl_land(tmp_path):
    """MAVProxy's usual ArduCopter flow: `mode GUIDED`, `arm throttle`, `takeoff N`."""
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        at = mp.send("mode GUIDED")
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_GUIDED) is not None
        expect_mode(mp, "GUIDED", at)
        at = mp.send("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", at)
        mp.expect(r"\bARMED\b", at)
        assert vehicle_hb(obs, armed) is not None
        at = mp.send("takeoff 3")
        mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", at)
        assert obs.recv("GLOBAL_POSITION_INT", 15, lambda m: m.relative_alt > 2900) is not None
        glob = obs.recv("GLOBAL_POSITION_INT", 5)
        assert glob.relative_alt == pytest.approx(3000, abs=150)
        at = mp.send("mode RTL")
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_RTL) is not None
        at = mp.send("mode LAND")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_LAND) is not None
        expect_mode(mp, "LAND", at)
        mp.expect(r"\bDISARMED\b", at, timeout=25)
        assert obs.recv("GLOBAL_POSITION_INT", 10, lambda m: abs(m.relative_alt) < 150) is not None


def test_ardupilot_stays_guided_after_takeoff(tmp_path):
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        at = mp.send("mode GUIDED")
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_GUIDED) is not None
        at = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", at)
        at = mp.send("takeoff 3")
        mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", at)
        assert obs.recv("GLOBAL_POSITION_INT", 15, lambda m: m.relative_alt > 2900) is not None
        time.sleep(1.0)  # 5 s simulated at 3 m
        hb = fresh_hb(obs)
        if hb.custom_mode != AP_GUIDED:
            raise Divergence(f"custom_mode {hb.custom_mode} after the takeoff; MAVProxy printed:\n"
                             f"{mp.output[at:][-1500:]}")


def test_ardupilot_stays_in_land_after_disarming(tmp_path):
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        at = mp.send("arm throttle")
        mp.expect(r"\bARMED\b", at)
        at = mp.send("takeoff 2")
        assert obs.recv("GLOBAL_POSITION_INT", 15, lambda m: m.relative_alt > 1900) is not None
        at = mp.send("mode LAND")
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_LAND) is not None
        mp.expect(r"\bDISARMED\b", at, timeout=25)
        assert vehicle_hb(obs, lambda m: not armed(m)) is not None
        time.sleep(0.5)
        hb = fresh_hb(obs)
        if hb.custom_mode != AP_LAND:
            raise Divergence(f"custom_mode {hb.custom_mode} after landing; MAVProxy printed:\n"
                             f"{mp.output[at:][-1500:]}")


def test_ardupilot_land_mode_while_disarmed(tmp_path):
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        at = mp.send("mode LAND")
        ack = mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: (\w+)", at)
        if ack.group(1) != "ACCEPTED" or vehicle_hb(obs, lambda m: m.custom_mode == AP_LAND, timeout=5) is None:
            raise Divergence(f"`mode LAND` refused on the ground; MAVProxy printed:\n{mp.output[at:][-1500:]}")


def test_ardupilot_parameters_c_cast(tmp_path):
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=5.0) as (mp, obs):
        # integers are plain float values (C cast); MAVProxy shows them as floats for ArduPilot
        at = mp.send("param show SYS_AUTOSTART")
        mp.expect(r"SYS_AUTOSTART\s+10016\.0\b", at)
        at = mp.send("param show CAL_GYRO0_ID")
        mp.expect(r"CAL_GYRO0_ID\s+1310988\.0\b", at)
        at = mp.send("param show MPC_XY_CRUISE")
        mp.expect(r"MPC_XY_CRUISE\s+5\.0\b", at)
        msg = param_read(obs, "SYS_AUTOSTART")
        assert msg.param_type == M.MAV_PARAM_TYPE_INT32 and msg.param_value == 10016.0
        # MAVProxy keeps no type for ArduPilot parameters and sends the set as REAL32 4001.0
        mp.send("param set SYS_AUTOSTART 4001")
        msg = obs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "SYS_AUTOSTART" and m.param_value == 4001.0)
        msg = msg or param_read(obs, "SYS_AUTOSTART")
        assert msg.param_type == M.MAV_PARAM_TYPE_INT32 and msg.param_value == 4001.0
        show_until(mp, "SYS_AUTOSTART", r"SYS_AUTOSTART\s+4001\.0\b")
        at = mp.send("param set MPC_XY_CRUISE 500")
        mp.expect(r"Failed to set MPC_XY_CRUISE to 500 \(invalid returned value 5\.0\)", at, timeout=15)
        assert not mp.find(r"Failed to set SYS_AUTOSTART")


# --- ArduPilot: the manual modes flown by MAVProxy's `rc` -----------------------------------------
#
# MAVProxy's rc module (MAVProxy/modules/mavproxy_rc.py, 1.8.75) keeps the 18 channels of
# `rc N PWM` and, besides sending RC_CHANNELS_OVERRIDE at once, re-sends them from its idle task
# every 1/override_hz s of wall time (`rc set override_hz`, default 10 Hz) for as long as any
# channel is non-zero (and 10 times more after the last change), so a MAVProxy user's
# override never lapses by itself. `rc N 0` releases channel N (0 is "release" on channels
# 1-8). The rc module is not in MODULES: these tests load it. The figures are measured on the
# vehicle's clock (GLOBAL_POSITION_INT's time_boot_ms), so they do not depend on --speed.

RC_MODULES = MODULES + ",rc"
AP_ALT_HOLD = 2
RC_SPEED = 5.0  # --speed of these tests, as the other ArduPilot ones (their figures are the same at 2 and 10)


def drain(observer: Client) -> None:
    """Forget what the observer's socket had queued (its STATUSTEXTs kept)."""
    while (msg := observer.conn.recv_match(blocking=False)) is not None:
        if msg.get_type() == "STATUSTEXT":
            observer.texts.append(msg.text)


def flown(observer: Client, span_s: float, speed: float = RC_SPEED) -> list[tuple[float, float, float, float]]:
    """The vehicle's path over the next ``span_s`` of its own time (GLOBAL_POSITION_INT's
    time_boot_ms): (t s, north m, east m, up m), north and east from the first sample's latitude
    and longitude, up the relative altitude."""
    drain(observer)
    rows: list[tuple[float, float, float, float]] = []
    end = time.monotonic() + span_s / speed + 10.0
    origin = None
    while not rows or rows[-1][0] - rows[0][0] < span_s - 1e-6:
        msg = observer.recv("GLOBAL_POSITION_INT", max(0.1, end - time.monotonic()),
                            lambda m: m.get_srcSystem() == 1)
        assert msg is not None, f"GLOBAL_POSITION_INT stopped after {len(rows)} samples"
        lat, lon = math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7)
        origin = origin or (lat, lon)
        rows.append((msg.time_boot_ms / 1000.0, (lat - origin[0]) * EARTH_RADIUS_M,
                     (lon - origin[1]) * math.cos(origin[0]) * EARTH_RADIUS_M, msg.relative_alt / 1000.0))
    return rows


def rate(rows, axis: int) -> float:
    """Mean speed (m/s) along ``axis`` (1 north, 2 east, 3 up) over ``rows``."""
    return (rows[-1][axis] - rows[0][axis]) / (rows[-1][0] - rows[0][0])


def share(pwm_offset_us: float, dead_zone: float) -> float:
    """The part of full stick that a stick ``pwm_offset_us`` (of 500) from centre gives past the
    dead zone (fcu.vehicle.sticks: MPC_HOLD_DZ of the half travel, rescaled)."""
    v = abs(pwm_offset_us) / 500.0
    return 0.0 if v <= dead_zone else (v - dead_zone) / (1.0 - dead_zone)


def param_value(mp: MavProxy, name: str) -> float:
    """``param show NAME`` as MAVProxy prints it."""
    at = mp.send(f"param show {name}")
    return float(mp.expect(rf"\b{name}\s+(-?[\d.]+)", at).group(1))


def guided_takeoff(mp: MavProxy, obs: Client, alt_m: float = 3.0) -> None:
    at = mp.send("mode GUIDED")
    assert vehicle_hb(obs, lambda m: m.custom_mode == AP_GUIDED) is not None
    expect_mode(mp, "GUIDED", at)
    at = mp.send("arm throttle")
    mp.expect(r"\bARMED\b", at)
    at = mp.send(f"takeoff {alt_m:g}")
    mp.expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", at)
    mp.expect(r"AP: takeoff complete", at, timeout=15)  # (hovering in GUIDED, no longer climbing)
    drain(obs)
    glob = obs.recv("GLOBAL_POSITION_INT", 5)
    assert glob.relative_alt == pytest.approx(alt_m * 1000, abs=150)


def set_mode(mp: MavProxy, obs: Client, name: str, number: int) -> None:
    at = mp.send(f"mode {name}")
    mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", at)
    assert vehicle_hb(obs, lambda m: m.custom_mode == number) is not None, name
    expect_mode(mp, name, at)


def test_ardupilot_rc_alt_hold_climbs_at_pilot_speed_up_then_loiter_flies_at_loit_speed(tmp_path):
    """`rc 3 1900` in ALT_HOLD climbs at its share of PILOT_SPEED_UP, `rc 3 1500` holds the height;
    `rc 2 1100` in LOITER flies north at its share of LOIT_SPEED, `rc 2 0` brakes to a stop."""
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=RC_SPEED, modules=RC_MODULES) as (mp, obs):
        speed_up = param_value(mp, "PILOT_SPEED_UP") / 100.0  # cm/s
        loit_speed = param_value(mp, "LOIT_SPEED") / 100.0  # cm/s
        dz = param_read(obs, "MPC_HOLD_DZ").param_value
        guided_takeoff(mp, obs)
        mp.send("rc 3 1500")  # the throttle centred before the mode that flies it
        set_mode(mp, obs, "ALT_HOLD", AP_ALT_HOLD)
        mp.send("rc 3 1900")
        flown(obs, 1.0)  # (the climb rate reached)
        climb = rate(flown(obs, 2.0), 3)  # 2.33 m/s: 0.78 of 300 cm/s
        assert climb == pytest.approx(share(400, dz) * speed_up, rel=0.1), f"PILOT_SPEED_UP {speed_up} m/s"
        mp.send("rc 3 1500")
        flown(obs, 1.0)
        held = flown(obs, 2.0)
        assert abs(rate(held, 3)) < 0.1 and max(r[3] for r in held) - min(r[3] for r in held) < 0.2
        set_mode(mp, obs, "LOITER", AP_LOITER)
        drain(obs)
        glob = obs.recv("GLOBAL_POSITION_INT", 5)
        assert min(glob.hdg, 36000 - glob.hdg) < 300, f"heading {glob.hdg / 100} deg, not north"
        mp.send("rc 2 1100")  # pitch low: forward
        flown(obs, 3.0)  # (the speed reached)
        cruise = flown(obs, 1.5)
        north, east, up = rate(cruise, 1), rate(cruise, 2), rate(cruise, 3)  # 7.77 m/s: 0.78 of 1000 cm/s
        assert north == pytest.approx(share(400, dz) * loit_speed, rel=0.1), f"LOIT_SPEED {loit_speed} m/s"
        assert abs(east) < 0.3 and abs(up) < 0.3, (east, up)
        # released while the throttle is still overridden: the pitch back to the idle radio's 1500, centred
        mp.send("rc 2 0")
        braking = flown(obs, 4.0)
        speeds = [(b[1] - a[1]) / (b[0] - a[0]) for a, b in itertools.pairwise(braking)]
        stopped = next((b[0] - braking[0][0] for b, v in zip(braking[1:], speeds) if abs(v) < 0.5), None)
        run_on = max(r[1] for r in braking) - braking[0][1]  # 11.5 m from 7.6 m/s, under 0.5 m/s after 2.6 s
        assert speeds[0] > 5.0 and stopped is not None and run_on < 20.0, (speeds, run_on)


def test_ardupilot_rc_loiter_holds_where_it_stops_after_the_sticks_centre(tmp_path):
    """LOITER flown north by `rc 2 1100`, then centred: it brakes (its braking distance on) and holds
    where it stopped, as ArduCopter's loiter does, not flying back to where the sticks centred."""
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=RC_SPEED, modules=RC_MODULES) as (mp, obs):
        guided_takeoff(mp, obs)
        mp.send("rc 3 1500")
        set_mode(mp, obs, "LOITER", AP_LOITER)
        mp.send("rc 2 1100")
        assert rate(flown(obs, 2.5)[-4:], 1) > 3.0  # flying north
        mp.send("rc 2 1500")  # centred (not released)
        path = flown(obs, 6.0)
        farthest = max(r[1] for r in path)
        assert farthest - path[0][1] > 1.0, "no run-on after centring"
        back = farthest - path[-1][1]  # (before the fix: 16 m on from 7.5 m/s, then 8.5-9 m back)
        assert back < 1.0, (f"after stopping {farthest - path[0][1]:.1f} m on, LOITER flew {back:.1f} m back "
                            "towards where the sticks were centred")
        assert abs(rate(path[-5:], 1)) < 0.1, "not stopped 6 s after centring"


def test_ardupilot_param_set_pilot_speed_up_changes_the_climb_of_the_throttle_stick(tmp_path):
    """`param set PILOT_SPEED_UP 100` in flight: the same `rc 3 1900` in ALT_HOLD climbs at a third of
    the rate of the default 300 cm/s."""
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=RC_SPEED, modules=RC_MODULES) as (mp, obs):
        dz = param_read(obs, "MPC_HOLD_DZ").param_value
        default = param_value(mp, "PILOT_SPEED_UP") / 100.0
        guided_takeoff(mp, obs)
        mp.send("rc 3 1500")
        set_mode(mp, obs, "ALT_HOLD", AP_ALT_HOLD)
        mp.send("rc 3 1900")
        flown(obs, 1.0)
        before = rate(flown(obs, 1.5), 3)
        mp.send("param set PILOT_SPEED_UP 100")
        assert obs.recv("PARAM_VALUE", 5, lambda m: m.param_id == "PILOT_SPEED_UP" and m.param_value == 100.0) \
            or param_read(obs, "PILOT_SPEED_UP").param_value == 100.0
        show_until(mp, "PILOT_SPEED_UP", r"PILOT_SPEED_UP\s+100\.0\b")
        assert param_read(obs, "MPC_Z_VEL_MAX_UP").param_value == pytest.approx(1.0)  # its PX4 name
        flown(obs, 1.0)
        after = rate(flown(obs, 2.0), 3)  # 2.33 m/s before, 0.78 m/s after
        assert before == pytest.approx(share(400, dz) * default, rel=0.1)
        assert after == pytest.approx(share(400, dz) * 1.0, rel=0.1)


def test_ardupilot_rc_overrides_no_longer_refreshed_lapse_after_rc_override_time_into_the_radio_failsafe(tmp_path):
    """ALT_HOLD on `rc 3 1500`. While MAVProxy re-sends the override by itself (override_hz, 10 Hz of
    wall time) nothing lapses, however long after the last `rc` typed; with `rc set override_hz 0.01`
    (one re-send per 100 s: `rc` then sends only when typed) the last override lapses after
    RC_OVERRIDE_TIME and the radio failsafe takes FS_THR_ENABLE (1: RTL, here at home: a landing).
    (`rc set override_hz 0` would stop the re-sends too, but only because mavutil.periodic_event then
    divides by zero in the rc module's idle task on every loop, an exception MAVProxy swallows.)"""
    with mavproxy_session(tmp_path, flavor="ardupilot", speed=RC_SPEED, modules=RC_MODULES) as (mp, obs):
        timeout_s = param_value(mp, "RC_OVERRIDE_TIME")
        assert param_value(mp, "FS_THR_ENABLE") == 1.0
        land_speed = param_value(mp, "LAND_SPEED") / 100.0
        guided_takeoff(mp, obs)
        mp.send("rc 3 1500")
        set_mode(mp, obs, "ALT_HOLD", AP_ALT_HOLD)
        at = mp.mark()
        held = flown(obs, timeout_s + 2.0)  # MAVProxy's own re-sends keep the override fresh
        assert fresh_hb(obs).custom_mode == AP_ALT_HOLD and not mp.find(r"failsafe", at)
        assert max(r[3] for r in held) - min(r[3] for r in held) < 0.2
        at = mp.send("rc set override_hz 0.01")
        mp.expect(r"override_hz\s+0\.01\b", mp.send("rc set override_hz"))
        ack = obs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50_000)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # 20 Hz to the observer: the timing
        drain(obs)
        mp.send("rc 3 1500")  # the last override: sent once, at once
        t_sent = t_seen = None
        while True:
            msg = obs.recv(["GLOBAL_POSITION_INT", "STATUSTEXT"], 10)
            assert msg is not None, f"no failsafe; MAVProxy printed:\n{mp.output[at:][-1500:]}"
            if msg.get_type() == "GLOBAL_POSITION_INT":
                t_seen = msg.time_boot_ms / 1000.0
                t_sent = t_sent if t_sent is not None else t_seen
            elif "failsafe" in msg.text:
                break
        assert msg.text == "failsafe: sticks lost, returning"
        assert t_seen - t_sent == pytest.approx(timeout_s, abs=0.3)  # 2.95-3.0 s
        mp.expect(r"AP: failsafe: sticks lost, returning", at)
        assert vehicle_hb(obs, lambda m: m.custom_mode == AP_RTL) is not None
        expect_mode(mp, "RTL", at)
        flown(obs, 1.0)
        descent = flown(obs, 2.0)  # RTL within a metre of home: the landing straight away
        assert -rate(descent, 3) == pytest.approx(land_speed, rel=0.15)  # 0.70 m/s
        assert math.hypot(descent[-1][1] - descent[0][1], descent[-1][2] - descent[0][2]) < 0.2
        mp.expect(r"\bDISARMED\b", at, timeout=20)
        assert obs.recv("GLOBAL_POSITION_INT", 10, lambda m: abs(m.relative_alt) < 150) is not None
