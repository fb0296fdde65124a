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
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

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
def quadfcu(*args: str, speed: float = 3.0):
    """``quadfcu serve`` sending only to a fresh UDP port; yields that port. Its output is printed at the end,
    so that pytest shows it with a failing test."""
    port = free_port()
    with tempfile.TemporaryFile("w+") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{port}",
             "--speed", str(speed), *args],
            stdout=log, stderr=subprocess.STDOUT, text=True,
        )
        try:
            yield port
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


def healthy(health: Any) -> bool:
    return all(getattr(health, f) for f in HEALTH_FIELDS)


class Drone:
    """What a test needs of one connected MAVSDK vehicle, the same for both APIs."""

    def __init__(self, api: str, telemetry: Any, action: Any, offboard: Any, position_ned_yaw: type,
                 stream_prefix: str, mission_raw: Any = None) -> None:
        self.api = api
        self.telemetry = telemetry
        self.action = action
        self.offboard = offboard
        self.mission_raw = mission_raw
        self.PositionNedYaw = position_ned_yaw
        self._prefix = stream_prefix

    def stream(self, topic: str) -> AsyncIterator[Any]:
        return getattr(self.telemetry, self._prefix + topic)()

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
        yield Drone("grpc", system.telemetry, system.action, system.offboard,
                    mavsdk_grpc.offboard.PositionNedYaw, "", system.mission_raw)
    finally:
        system._stop_mavsdk_server()  # what System.__del__ and its atexit hook do; no public API for it


@contextlib.asynccontextmanager
async def native_drone(port: int, timeout: float = 20.0):
    """Native MAVSDK 4.x (``mavsdk.asyncio``, ctypes over libcmavsdk) listening on UDP ``port``."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await mavsdk.first_autopilot(timeout_s=timeout)
        assert system is not None, f"native MAVSDK found no autopilot within {timeout} s"
        plugins = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system), MissionRawAsync(system)
        try:
            yield Drone("native", *plugins[:3], PositionNedYaw, "subscribe_", plugins[3])
        finally:
            for plugin in plugins:
                plugin.destroy()


DRONES = {"grpc": grpc_drone, "native": native_drone}
