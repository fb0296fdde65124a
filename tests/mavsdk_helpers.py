"""MAVSDK-Python against ``quadfcu serve``: the server as a subprocess, and one small facade over the two
MAVSDK-Python APIs that published scripts use, so that the same flight runs through both.

- ``grpc``: PyPI ``mavsdk-grpc`` (imported as ``mavsdk_grpc``), the classic MAVSDK-Python API; it starts its
  bundled ``mavsdk_server`` binary and talks to it over gRPC. ``mavsdk_server`` only opens its gRPC port once it
  has discovered a system, so the vehicle must already be sending.
- ``native``: PyPI ``mavsdk`` 4.x, ctypes bindings of the bundled ``libcmavsdk.so`` (``mavsdk.asyncio``).

Topics are named as in the gRPC API (``health``, ``flight_mode`` ...): the native API's ``subscribe_<topic>``.
Enum members are compared by name, since the two APIs have distinct enum classes.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import fcntl
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .mavclient import stop

HEALTH_FIELDS = (
    "is_gyrometer_calibration_ok",
    "is_accelerometer_calibration_ok",
    "is_magnetometer_calibration_ok",
    "is_local_position_ok",
    "is_global_position_ok",
    "is_home_position_ok",
    "is_armable",
)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def quadfcu(*args: str, speed: float = 3.0, env: dict[str, str] | None = None):
    """``quadfcu serve`` sending only to a fresh UDP port; yields that port. Its output is printed at the end,
    so that pytest shows it with a failing test. ``env``: variables added to its environment."""
    port = free_port()
    with _serve([port], args, speed, env):
        yield port


@contextlib.contextmanager
def quadfcu_observed(*args: str, speed: float = 3.0, env: dict[str, str] | None = None):
    """``quadfcu serve`` with two links: one for the client under test and one for an :class:`Observer`
    (pymavlink, ground-station rates) that records what the vehicle sends; yields (client port, observer)."""
    port, observer = free_port(), Observer()
    try:
        with _serve([port, observer.port], args, speed, env):
            yield port, observer
    finally:
        observer.close()


@contextlib.contextmanager
def _serve(ports: list[int], args: tuple[str, ...], speed: float, env: dict[str, str] | None = None):
    links = [arg for port in ports for arg in ("--link", f"udpout:127.0.0.1:{port}")]
    with tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", *links, "--speed", str(speed), *args],
            stdout=log, stderr=subprocess.STDOUT, text=True, env=None if env is None else {**os.environ, **env},
        )
        try:
            yield
        finally:
            stop(proc)
            log.seek(0)
            print(f"--- quadfcu serve (exit {proc.returncode}) ---\n{log.read()[-4000:]}")


async def first(stream: AsyncIterator[Any], condition: Callable[[Any], bool], timeout: float, what: str):
    """The first item of ``stream`` meeting ``condition``; an AssertionError naming ``what`` and the last item
    seen after ``timeout`` seconds. The stream is closed either way (that unsubscribes)."""
    last: list[Any] = []

    async def scan():
        async with contextlib.aclosing(stream) as items:
            async for item in items:
                last[:] = [item]
                if condition(item):
                    return item
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout)
    except TimeoutError:
        seen = _show(last[0]) if last else "nothing"
        raise AssertionError(f"{what}: not within {timeout} s; last seen {seen}") from None


def _show(item: Any) -> str:
    """An item of either API, its fields spelled out (the native API's types have no useful repr)."""
    if isinstance(item, enum.Enum):
        return item.name
    if isinstance(item, float):
        return f"{item:.4g}"
    fields = getattr(item, "__dict__", None)
    if not fields or isinstance(item, type):
        return repr(item)
    inner = ", ".join(f"{k}={_show(v)}" for k, v in fields.items() if not k.startswith("_"))
    return f"{type(item).__name__}({inner})"


def run(coro, limit: float = 60.0):
    """Run ``coro`` on a fresh event loop; a test failure after ``limit`` seconds of wall time (a hang guard,
    not a measurement: what is measured is measured in simulated time)."""
    async def bounded():
        try:
            return await asyncio.wait_for(coro, limit)
        except TimeoutError:
            pytest.fail(f"did not finish within {limit} s of wall time")
    return asyncio.run(bounded())


def healthy(health: Any) -> bool:
    return all(getattr(health, f) for f in HEALTH_FIELDS)


class Drone:
    """What a test needs of one connected MAVSDK vehicle, the same for both APIs."""

    def __init__(self, api: str, telemetry: Any, action: Any, offboard: Any, position_ned_yaw: type,
                 stream_prefix: str, mission_raw: Any = None, mission: Any = None, geofence: Any = None,
                 types: SimpleNamespace | None = None, follow_me: Any = None, failure: Any = None,
                 calibration: Any = None) -> None:
        self.api = api
        self.telemetry = telemetry
        self.action = action
        self.offboard = offboard
        self.mission_raw = mission_raw
        self.mission = mission
        self.geofence = geofence
        self.follow_me = follow_me
        self.failure = failure
        self.calibration = calibration
        self.types = types
        """The API's value types by one set of names: MissionItem, MissionPlan (mission plugin), RawItem
        (mission_raw's MissionItem), Point, Polygon, Circle, GeofenceData, FenceType (geofence plugin),
        Attitude, AttitudeRate (offboard plugin), FollowConfig, TargetLocation (follow_me plugin),
        FailureUnit, FailureType (failure plugin)."""
        self.PositionNedYaw = position_ned_yaw
        self._prefix = stream_prefix

    def stream(self, topic: str) -> AsyncIterator[Any]:
        return self.subscribe(self.telemetry, topic)

    def subscribe(self, plugin: Any, topic: str) -> AsyncIterator[Any]:
        """A plugin's stream by its gRPC name (``mission_progress``): the native API's ``subscribe_<topic>``."""
        return getattr(plugin, self._prefix + topic)()

    async def next(self, topic: str, condition: Callable[[Any], bool] = lambda _: True, timeout: float = 5.0,
                   what: str | None = None):
        return await first(self.stream(topic), condition, timeout, what or topic)


class ModeLog:
    """Every flight mode change seen, by name, with the wall time since the log started."""

    def __init__(self, drone: Drone) -> None:
        self.t0 = time.monotonic()
        self.changes: list[tuple[float, str]] = []
        self._task = asyncio.create_task(self._run(drone))

    async def _run(self, drone: Drone) -> None:
        async with contextlib.aclosing(drone.stream("flight_mode")) as modes:
            async for mode in modes:
                if not self.changes or self.changes[-1][1] != mode.name:
                    self.changes.append((round(time.monotonic() - self.t0, 2), mode.name))

    @property
    def names(self) -> list[str]:
        return [name for _, name in self.changes]

    async def close(self) -> None:
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task


def _value_types(package: str) -> SimpleNamespace:
    """:attr:`Drone.types` from the package whose plugin modules (``<package>.mission`` ...) hold them."""
    import importlib

    m = {name: importlib.import_module(f"{package}.{name}")
         for name in ("mission", "mission_raw", "geofence", "offboard", "follow_me", "failure")}
    return SimpleNamespace(
        MissionItem=m["mission"].MissionItem, MissionPlan=m["mission"].MissionPlan,
        RawItem=m["mission_raw"].MissionItem, Point=m["geofence"].Point, Polygon=m["geofence"].Polygon,
        Circle=m["geofence"].Circle, GeofenceData=m["geofence"].GeofenceData, FenceType=m["geofence"].FenceType,
        Attitude=m["offboard"].Attitude, AttitudeRate=m["offboard"].AttitudeRate, FollowConfig=m["follow_me"].Config,
        TargetLocation=m["follow_me"].TargetLocation, FailureUnit=m["failure"].FailureUnit,
        FailureType=m["failure"].FailureType)


@contextlib.asynccontextmanager
async def grpc_drone(port: int, timeout: float = 20.0):
    """MAVSDK-Python (gRPC, ``mavsdk_grpc``) listening on UDP ``port``, with its own ``mavsdk_server``."""
    import mavsdk_grpc

    system = mavsdk_grpc.System(port=free_port(socket.SOCK_STREAM))
    try:
        try:  # mavsdk_server opens its gRPC port only once it has discovered a system
            await asyncio.wait_for(system.connect(system_address=f"udpin://0.0.0.0:{port}"), timeout)
        except TimeoutError:
            raise AssertionError(f"mavsdk_server discovered no system within {timeout} s") from None
        await first(system.core.connection_state(), lambda s: s.is_connected, timeout, "gRPC connection_state")
        types = _value_types("mavsdk_grpc")
        yield Drone("grpc", system.telemetry, system.action, system.offboard,
                    mavsdk_grpc.offboard.PositionNedYaw, "", system.mission_raw, system.mission, system.geofence,
                    types, system.follow_me, system.failure, system.calibration)
    finally:
        system._stop_mavsdk_server()  # what System.__del__ and its atexit hook do; no public API for it


@contextlib.asynccontextmanager
async def native_drone(port: int, timeout: float = 20.0):
    """Native MAVSDK 4.x (``mavsdk.asyncio``, ctypes over libcmavsdk) listening on UDP ``port``."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.calibration import CalibrationAsync
    from mavsdk.asyncio.plugins.failure import FailureAsync
    from mavsdk.asyncio.plugins.follow_me import FollowMeAsync
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await mavsdk.first_autopilot(timeout_s=timeout)
        assert system is not None, f"native MAVSDK found no autopilot within {timeout} s"
        plugins = (TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), MissionRawAsync(system),
                   MissionAsync(system), GeofenceAsync(system), FollowMeAsync(system), FailureAsync(system),
                   CalibrationAsync(system))
        types = _value_types("mavsdk.plugins")
        try:
            yield Drone("native", *plugins[:3], PositionNedYaw, "subscribe_", *plugins[3:6], types, *plugins[6:])
        finally:
            for plugin in plugins:
                plugin.destroy()


DRONES = {"grpc": grpc_drone, "native": native_drone}


# --- what the vehicle says, seen beside the client under test -------------------------------------------------


class Observer:
    """A pymavlink listener on its own UDP port (``udpin``), reading in a thread. Every message is kept with the
    wall time it came and the vehicle's simulated time then (the last ``time_boot_ms`` heard, in s), so that
    durations can be measured in simulated time whatever the speed-up."""

    KEPT = frozenset({"HEARTBEAT", "STATUSTEXT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT",
                      "EXTENDED_SYS_STATE", "ORBIT_EXECUTION_STATUS", "MISSION_ACK", "MISSION_COUNT",
                      "COMMAND_ACK", "HOME_POSITION"})

    def __init__(self, port: int | None = None, address: str = "127.0.0.1") -> None:
        self.port = port or free_port()
        self.conn = mavutil.mavlink_connection(f"udpin:{address}:{self.port}", source_system=254,
                                               source_component=190)
        self.boot_s = 0.0
        self.log: list[tuple[float, float, Any]] = []  # (wall, simulated s, message)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if msg is None or msg.get_srcSystem() == 254:
                continue
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None:
                self.boot_s = boot_ms / 1000.0
            if msg.get_type() in self.KEPT:
                with self._lock:
                    self.log.append((time.monotonic(), self.boot_s, msg))

    def mark(self) -> int:
        with self._lock:
            return len(self.log)

    def messages(self, kind: str, since: int = 0) -> list[tuple[float, Any]]:
        """(simulated s, message) of every ``kind`` kept since ``mark()``."""
        with self._lock:
            return [(t, m) for _, t, m in self.log[since:] if m.get_type() == kind]

    def texts(self, since: int = 0) -> list[str]:
        """STATUSTEXTs since ``mark()``, chunks (id > 0, 50 characters each but the last) joined again."""
        out: list[str] = []
        pending: dict[int, list[str]] = {}
        for _, m in self.messages("STATUSTEXT", since):
            chunk_id = getattr(m, "id", 0) or 0
            if not chunk_id:
                out.append(m.text)
                continue
            pending.setdefault(chunk_id, []).append(m.text)
            if len(m.text) < 50:
                out.append("".join(pending.pop(chunk_id)))
        out.extend("".join(parts) for parts in pending.values())
        return out

    def wait(self, kind: str, condition: Callable[[Any], bool] = lambda _: True, timeout: float = 10.0,
             since: int = 0):
        """(simulated s, message) of the first ``kind`` since ``since`` meeting ``condition``, or None."""
        end = time.monotonic() + timeout
        while True:
            for t, m in self.messages(kind, since):
                if condition(m):
                    return t, m
            if time.monotonic() > end:
                return None
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()


def tlog_messages(folder: Path, kinds: set[str]) -> list:
    """The ``kinds`` messages of every tlog in ``folder`` (``quadfcu serve --log``: what came in and what went out;
    ``get_srcSystem()`` tells which), in order. The packets are walked by their headers and only ``kinds`` are
    decoded, so a tlog of a few minutes at a speed-up (tens of MB) is read in seconds."""
    codec = mavlink2.MAVLink(None)  # MAVLink 2's definitions: extension fields (mission_type ...) decoded
    ids = {getattr(mavlink2, f"MAVLINK_MSG_ID_{kind}") for kind in kinds}
    found = []
    for path in sorted(Path(folder).glob("*.tlog")):
        data = path.read_bytes()
        i = 0
        while i + 8 + 8 <= len(data):
            i += 8  # the time stamp
            magic = data[i]
            if magic == 0xFD:
                length, incompat = data[i + 1], data[i + 2]
                msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
                size = 10 + length + 2 + (13 if incompat & 1 else 0)
            elif magic == 0xFE:
                length, msgid = data[i + 1], data[i + 5]
                size = 6 + length + 2
            else:
                raise ValueError(f"{path}: no MAVLink packet at byte {i}")
            if msgid in ids:
                found.append(codec.decode(bytearray(data[i:i + size])))
            i += size
    return found


# --- published example scripts, run unchanged in a private network namespace -----------------------------------

EXAMPLE_PORT = 14540
"""The published examples connect to PX4 SITL's fixed API port (``udpin://0.0.0.0:14540``), which is
``quadfcu serve``'s default API link; the ground-station port 14550 is the observer's."""

MAVSDK_ALIAS = """\
import importlib, importlib.abc, importlib.util, runpy, sys
class Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    # 'mavsdk' and 'mavsdk.X' are the modules of mavsdk_grpc (the same module objects)
    def find_spec(self, name, path=None, target=None):
        if name == "mavsdk" or name.startswith("mavsdk."):
            return importlib.util.spec_from_loader(name, self)
    def create_module(self, spec):
        return importlib.import_module("mavsdk_grpc" + spec.name[len("mavsdk"):])
    def exec_module(self, module):
        pass
sys.meta_path.insert(0, Alias())
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""
"""Runs an example of MAVSDK-Python (written for the gRPC API when it was PyPI's ``mavsdk``, up to 3.x) with
``mavsdk`` meaning ``mavsdk_grpc``, as MAVSDK's migration guide says (``import mavsdk_grpc as mavsdk``): since
4.0 PyPI's ``mavsdk`` is the native binding, whose ``mavsdk`` package refuses the old API by design."""


def private_net_available() -> str | None:
    """None when ``unshare -rn`` (a user and network namespace) works here, else why not."""
    if shutil.which("unshare") is None:
        return "unshare (util-linux) is not installed"
    try:
        done = subprocess.run(["unshare", "-rn", "true"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"unshare -rn failed: {e}"
    return None if done.returncode == 0 else f"unshare -rn failed: {done.stderr.strip()}"


def run_example_in_private_net(example: Path, workdir: Path, *, example_args: tuple[str, ...] = (),
                               alias_grpc: bool = True, speed: float = 10.0, serve_args: tuple[str, ...] = (),
                               timeout: float = 120.0, tlog: bool = False) -> dict:
    """Run ``example`` unchanged (as a subprocess, from its own folder) against ``quadfcu serve --speed SPEED``
    with its default links, both inside a fresh network namespace (``unshare -rn``: only ``lo``, brought up
    inside), so the fixed port 14540 cannot collide with anything on this machine. An :class:`Observer` on the
    ground-station port 14550 records what the vehicle says; the example starts once it streams telemetry.
    Returns the summary written by :func:`_private_net_main`: the example's exit code, wall time and output, the
    vehicle's output, and what the observer saw; with ``tlog`` the vehicle's tlog is in ``workdir/tlog``."""
    workdir.mkdir(parents=True, exist_ok=True)
    job = dict(example=str(example), example_args=list(example_args), alias=alias_grpc, speed=speed,
               serve_args=list(serve_args), timeout=timeout, workdir=str(workdir), tlog=tlog,
               python=sys.executable)
    root = Path(__file__).resolve().parent.parent
    boot = ("import json, sys; from tests.mavsdk_helpers import _private_net_main; "
            "_private_net_main(json.loads(sys.argv[1]))")
    subprocess.run(["unshare", "-rn", sys.executable, "-c", boot, json.dumps(job)], cwd=root,
                   timeout=timeout + 60, check=True)
    return json.loads((workdir / "summary.json").read_text())


def _lo_up() -> None:
    """``ip link set lo up`` without iproute2: SIOCGIFFLAGS, then SIOCSIFFLAGS with IFF_UP."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        ifreq = struct.pack("16sH14s", b"lo", 0, b"")
        flags = struct.unpack("16sH14s", fcntl.ioctl(s, 0x8913, ifreq))[1]
        fcntl.ioctl(s, 0x8914, struct.pack("16sH14s", b"lo", flags | 0x1, b""))


def _private_net_main(job: dict) -> None:
    """Inside the namespace: ``lo`` up, the observer, ``quadfcu serve``, then the example; a summary to
    ``workdir/summary.json``."""
    _lo_up()
    workdir = Path(job["workdir"])
    observer = Observer(port=14550)
    serve_cmd = [job["python"], "-m", "fcu.cli", "serve", "--speed", str(job["speed"]), *job["serve_args"]]
    if job["tlog"]:
        serve_cmd += ["--log", str(workdir / "tlog")]
    example = Path(job["example"])
    if job["alias"]:
        example_cmd = [job["python"], "-c", MAVSDK_ALIAS, str(example), *job["example_args"]]
    else:
        example_cmd = [job["python"], str(example), *job["example_args"]]
    summary: dict[str, Any] = {}
    with open(workdir / "serve.log", "w") as serve_log, open(workdir / "example.log", "w") as example_log:
        serve = subprocess.Popen(serve_cmd, stdout=serve_log, stderr=subprocess.STDOUT)
        # as one waits for PX4 SITL to be up before starting an example: here until the vehicle streams telemetry
        # (a cold kernel cache is compiled first, heartbeats only meanwhile; its own xfail test covers that)
        summary["ready_s"] = None if observer.wait("GLOBAL_POSITION_INT", timeout=120) is None else round(
            observer.messages("GLOBAL_POSITION_INT")[0][0], 1)
        t0 = time.monotonic()
        proc = subprocess.Popen(example_cmd, cwd=example.parent, stdout=example_log, stderr=subprocess.STDOUT,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
        try:
            summary["exit"] = proc.wait(timeout=job["timeout"])
        except subprocess.TimeoutExpired:
            summary["exit"] = None  # timed out
        finally:
            summary["wall_s"] = round(time.monotonic() - t0, 1)
            with contextlib.suppress(ProcessLookupError):  # the example and what it started (mavsdk_server)
                os.killpg(proc.pid, 9)
            proc.wait()
            stop(serve)
            observer.close()
    summary["output"] = (workdir / "example.log").read_text(errors="replace")
    summary["serve"] = (workdir / "serve.log").read_text(errors="replace")[-4000:]
    summary["texts"] = observer.texts()
    summary["reached"] = [m.seq for _, m in observer.messages("MISSION_ITEM_REACHED")]
    summary["orbit_status"] = len(observer.messages("ORBIT_EXECUTION_STATUS"))
    positions = observer.messages("GLOBAL_POSITION_INT")
    summary["max_rel_alt_m"] = max((m.relative_alt / 1000.0 for _, m in positions), default=None)
    summary["last_position"] = (
        None if not positions else
        [positions[-1][1].lat * 1e-7, positions[-1][1].lon * 1e-7, positions[-1][1].relative_alt / 1000.0])
    summary["sim_s"] = observer.boot_s
    (workdir / "summary.json").write_text(json.dumps(summary))
