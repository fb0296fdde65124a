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
from fcu.vehicle.ardupilot import ALIASES

from .mavclient import Client, M, free_udp_port, px4_mode

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (pip install --no-deps MAVProxy)")

N_PARAMS = {"px4": len(SPECS), "ardupilot": len(SPECS) + len(ALIASES)}  # ArduPilot: with Copter's names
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
