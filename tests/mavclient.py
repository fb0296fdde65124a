"""A small pymavlink ground-station client for the tests, and a launcher for
``quadfcu serve`` as a real subprocess on real UDP sockets."""

from __future__ import annotations

import contextlib
import math
import socket
import subprocess
import sys
import time

from pymavlink import mavutil

M = mavutil.mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Client:
    """A ground station listening on a UDP port the vehicle sends to."""

    def __init__(self, port: int, system_id: int = 255, component_id: int = 190) -> None:
        self.port = port
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=system_id, source_component=component_id
        )
        self.texts: list[str] = []

    @property
    def mav(self):
        """The connection's codec (pymavlink replaces it when it sees MAVLink 2)."""
        return self.conn.mav

    def recv(self, types=None, timeout: float = 5.0, condition=None):
        """The next message of ``types`` satisfying ``condition`` (None on timeout)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=min(0.2, max(0.01, end - time.monotonic())))
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)
            if types is not None and msg.get_type() not in ([types] if isinstance(types, str) else types):
                continue
            if condition is None or condition(msg):
                return msg
        return None

    def heartbeat(self, timeout: float = 30.0):
        return self.recv("HEARTBEAT", timeout, lambda m: m.get_srcSystem() != 255)

    def command(self, command: int, *params: float, target_system: int = 1, confirmation: int = 0,
                timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(target_system, 1, command, confirmation, *p)
        return self.recv("COMMAND_ACK", timeout, lambda m: m.command == command)

    def gcs_heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait_text(self, needle: str, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(needle in t for t in self.texts):
                return True
            self.recv("STATUSTEXT", timeout=min(0.5, end - time.monotonic()))
        return any(needle in t for t in self.texts)

    def close(self) -> None:
        self.conn.close()


@contextlib.contextmanager
def served(*args: str, speed: float = 10.0):
    """``quadfcu serve`` sending only to a fresh port, with a client listening there."""
    port = free_udp_port()
    client = Client(port)
    proc = subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{port}",
         "--speed", str(speed), *args],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        hb = client.heartbeat()
        assert hb is not None, "no heartbeat from quadfcu serve"
        yield client, proc
    finally:
        stop(proc)
        client.close()


def stop(proc: subprocess.Popen) -> None:
    """End a subprocess: terminate, and kill it if it does not go within 10 s."""
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def px4_mode(msg) -> tuple[int, int]:
    return (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF


NAN = math.nan
