"""``quadgcs sticks``: fly the vehicle by keyboard, as a joystick would: MANUAL_CONTROL at
``--rate`` Hz (in the vehicle's time), the sticks set by keys, the vehicle beside them.

Keys (a terminal gives no key-up events, so each press moves a stick by a step and the
stick stays there): W / S pitch forward / back, A / D roll left / right, arrow up / down
the throttle, arrow left / right the yaw; space centres every stick (the throttle at mid,
where the height holds); Q (or Ctrl-C) switches the vehicle to hold and quits.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import select
import sys
import termios
import tty
from collections.abc import Iterator

from ..client import Client
from .common import EXIT_OK, Shared, UsageError, _console, _positive, _say, add_command
from .fly import in_vehicle_time

STEP = 0.2  # a press moves pitch, roll or yaw by this much of the full stick
THROTTLE_STEP = 0.1

#: key (bytes as the terminal sends them) -> (axis, change)
KEYS = {
    b"w": ("pitch", STEP), b"s": ("pitch", -STEP), b"a": ("roll", -STEP), b"d": ("roll", STEP),
    b"\x1b[A": ("throttle", THROTTLE_STEP), b"\x1b[B": ("throttle", -THROTTLE_STEP),
    b"\x1b[D": ("yaw", -STEP), b"\x1b[C": ("yaw", STEP),
}


class Sticks:
    """The four sticks: pitch, roll, yaw in -1..1 (forward, right, right), throttle 0..1."""

    def __init__(self) -> None:
        self.pitch = self.roll = self.yaw = 0.0
        self.throttle = 0.5

    def press(self, key: bytes) -> bool:
        """Apply one key; False for the quit key."""
        key = key.lower() if len(key) == 1 else key
        if key == b"q":
            return False
        if key == b" ":
            self.pitch = self.roll = self.yaw = 0.0
            self.throttle = 0.5
        elif key in KEYS:
            axis, change = KEYS[key]
            lo = 0.0 if axis == "throttle" else -1.0
            setattr(self, axis, round(min(1.0, max(lo, getattr(self, axis) + change)), 3))
        return True

    def manual_control(self) -> tuple[int, int, int, int]:
        """MANUAL_CONTROL's x, y, z, r."""
        return (int(round(self.pitch * 1000)), int(round(self.roll * 1000)), int(round(self.throttle * 1000)),
                int(round(self.yaw * 1000)))

    def describe(self) -> str:
        return (f"pitch {self.pitch:+.2f} roll {self.roll:+.2f} throttle {self.throttle:.2f} "
                f"yaw {self.yaw:+.2f}")


@contextlib.contextmanager
def _keyboard() -> Iterator[int]:
    """The terminal on standard input in cbreak mode (keys one by one, no echo)."""
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield fd
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _keys(fd: int) -> list[bytes]:
    """The keys pressed since the last look (escape sequences kept whole)."""
    data = b""
    while select.select([fd], [], [], 0.0)[0]:
        chunk = os.read(fd, 64)
        if not chunk:
            break
        data += chunk
    keys = []
    i = 0
    while i < len(data):
        if data[i:i + 2] == b"\x1b[" and i + 2 < len(data):
            keys.append(data[i:i + 3])
            i += 3
        else:
            keys.append(data[i:i + 1])
            i += 1
    return keys


def _state(client: Client) -> str:
    t = client.telemetry
    p, a = t.position, t.attitude
    if p is None or a is None:
        return f"{t.mode}"
    speed = math.hypot(p.north_m_s, p.east_m_s)
    return (f"{t.mode}: {speed:4.1f} m/s, heading {math.degrees(a.yaw_rad) % 360:5.1f} deg, "
            f"{-p.down_m:5.1f} m up")


def cmd_sticks(args: argparse.Namespace) -> int:
    if not sys.stdin.isatty():
        raise UsageError("quadgcs sticks reads the keyboard: run it in a terminal (standard input is not one)")
    sticks = Sticks()
    with in_vehicle_time(args) as (client, _), _keyboard() as fd:
        mode = args.mode or ("POSCTL" if client.flavor == "px4" else "LOITER")
        stream = client.stream_message(
            lambda: client.mav.manual_control_encode(client.target_system, *sticks.manual_control(), 0), args.rate)
        client.set_mode(mode)
        console = _console()
        _say(f"sticks in {mode}: W/S pitch, A/D roll, arrows throttle and yaw, space centres, Q quits")
        t0 = client.clock.now()
        next_line = 0.0
        live = None
        if console.is_terminal:
            from rich.live import Live

            live = Live("", console=console, refresh_per_second=10)
            live.start()
        try:
            while True:
                if not all(sticks.press(key) for key in _keys(fd)):
                    break
                client.advance(0.05)
                t = client.clock.now() - t0
                line = f"t {t:6.1f} s  {sticks.describe()}  |  {_state(client)}"
                if live is not None:
                    live.update(line)
                elif t >= next_line:
                    next_line += 1.0
                    _say(line)
        finally:
            if live is not None:
                live.stop()
        client.hold()
        stream.stop()
        _say("sticks released: holding")
    return EXIT_OK


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "sticks", cmd_sticks, "fly by keyboard (MANUAL_CONTROL), the vehicle beside the sticks",
                    shared.link, description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    p.add_argument("--mode", default=None, metavar="NAME",
                   help="the mode to fly (default: POSCTL on PX4, LOITER on ArduPilot; ALTCTL, STABILIZED, "
                        "ALT_HOLD, STABILIZE ...)")
    p.add_argument("--rate", type=_positive, default=20.0, metavar="HZ", help="MANUAL_CONTROL rate (default 20)")
