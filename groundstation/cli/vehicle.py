"""``quadgcs arm|disarm|takeoff|land|rtl|goto|orbit|follow|mode``: one command to the vehicle
each, optionally waiting (``--wait``) until it has got there."""

from __future__ import annotations

import argparse
import contextlib
import math

from fcu import frames

from ..client import Client, GroundStationError
from .common import (
    EXIT_OK,
    Shared,
    UsageError,
    _connected,
    _finite,
    _ned,
    _positive,
    _say,
    _wait,
    add_command,
)
from .fly import in_vehicle_time


def _distance_to(client: Client, target: tuple[float, float, float]) -> float:
    p = client.telemetry.position
    return math.inf if p is None else math.dist((p.north_m, p.east_m, p.down_m), target)


def _altitude_above_home(client: Client) -> float:
    p, home = client.telemetry.position, client.telemetry.home
    if p is None:
        return math.nan
    return -(p.down_m - (home.down_m if home is not None else 0.0))


def cmd_arm(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.arm(force=args.force)
        _say("armed" + (" (forced)" if args.force else ""))
    return EXIT_OK


def cmd_disarm(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.disarm(force=args.force)
        _say("disarmed" + (" (forced)" if args.force else ""))
    return EXIT_OK


def cmd_takeoff(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.takeoff(args.altitude)
        target = args.altitude
        if target is None:
            target = 2.5
            if client.flavor == "px4":
                with contextlib.suppress(GroundStationError):
                    target = client.get_param("MIS_TAKEOFF_ALT")
        if not client.telemetry.armed:
            _say(f"takeoff to {target:.2f} m above home accepted: the vehicle climbs when it is armed"
                 + (" (not waiting for a climb that has not begun)" if args.wait else ""))
            return EXIT_OK
        _say(f"taking off to {target:.2f} m above home")
        if args.wait:
            client.home()
            _wait(client, lambda: abs(_altitude_above_home(client) - target) < 0.1, args.wait_timeout,
                  f"the climb to {target:.2f} m", lambda: f"at {_altitude_above_home(client):.2f} m above home")
            _say(f"at {_altitude_above_home(client):.2f} m above home")
    return EXIT_OK


def _wait_disarmed(client: Client, args: argparse.Namespace, what: str) -> None:
    _wait(client, lambda: not client.telemetry.armed, args.wait_timeout, what,
          lambda: f"{client.telemetry.landed_state.lower()}, {_altitude_above_home(client):.2f} m above home")


def cmd_land(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.land()
        _say("landing")
        if args.wait:
            _wait_disarmed(client, args, "landing and disarm")
            _say("landed and disarmed")
    return EXIT_OK


def cmd_rtl(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.return_to_launch()
        _say("returning to launch")
        if args.wait:
            _wait_disarmed(client, args, "return, landing and disarm")
            _say("landed at home and disarmed")
    return EXIT_OK


def cmd_goto(args: argparse.Namespace) -> int:
    target = (args.north, args.east, args.down)
    with _connected(args) as client:
        client.goto(*target, yaw_deg=args.yaw)
        _say(f"flying to {_ned(*target)} (m, local NED)" + (f", yaw {args.yaw:g} deg" if args.yaw is not None else ""))
        if args.wait:
            _wait(client, lambda: _distance_to(client, target) < 0.2, args.wait_timeout, "the arrival",
                  lambda: f"{_distance_to(client, target):.2f} m to go")
            p = client.telemetry.position
            assert p is not None
            _say(f"arrived: {_ned(p.north_m, p.east_m, p.down_m)} ({_distance_to(client, target):.2f} m off)")
    return EXIT_OK


def cmd_orbit(args: argparse.Namespace) -> int:
    center = None
    if args.center is not None:
        try:
            lat, lon = (float(v) for v in args.center.split(","))
        except ValueError:
            raise UsageError(f"--center {args.center!r}: expected LAT,LON (degrees)") from None
        center = (lat, lon)
    with _connected(args) as client:
        client.orbit(args.radius, math.nan if args.speed is None else args.speed, args.yaw_behaviour, center,
                     math.nan if args.alt is None else args.alt)
        where = "about here" if center is None else f"about {center[0]:.7f}, {center[1]:.7f}"
        _say(f"orbiting {where}: radius {args.radius:g} m ({'clockwise' if args.radius > 0 else 'counter-clockwise'})"
             + (f", {args.speed:g} m/s" if args.speed is not None else ""))
    return EXIT_OK


def cmd_follow(args: argparse.Namespace) -> int:
    """Follow-me: a target starting --lead m ahead of the vehicle moves at --speed along
    --heading (or round a --circle), reported at --rate Hz for --duration s, the vehicle in
    its follow mode; each second the distance and bearing from the target are printed. The
    target moves in the vehicle's time (a simulator run faster than real time too)."""
    with in_vehicle_time(args) as (client, _):
        g = client.telemetry.global_position
        if g is None:
            client.advance_until(lambda: client.telemetry.global_position is not None, 3.0, "GLOBAL_POSITION_INT")
            g = client.telemetry.global_position
        assert g is not None
        here = client.position()
        heading = math.radians(args.heading)
        start = (here.north_m + args.lead * math.cos(heading), here.east_m + args.lead * math.sin(heading))
        lat0, lon0, alt0 = g.latitude_deg, g.longitude_deg, g.altitude_amsl_m

        def target(t: float) -> tuple[float, float, float, float]:
            """north, east (m, local NED) and velocity north, east of the target at ``t`` s."""
            if args.circle:
                w = args.speed / args.circle
                a = heading + w * t
                cn, ce = start[0] - args.circle * math.cos(heading), start[1] - args.circle * math.sin(heading)
                return (cn + args.circle * math.cos(a), ce + args.circle * math.sin(a),
                        -args.speed * math.sin(a), args.speed * math.cos(a))
            return (start[0] + args.speed * math.cos(heading) * t, start[1] + args.speed * math.sin(heading) * t,
                    args.speed * math.cos(heading), args.speed * math.sin(heading))

        def report(t: float) -> None:
            n, e, vn, ve = target(t)
            lat, lon, alt = frames.global_from_local_ned(n - here.north_m, e - here.east_m, 0.0, lat0, lon0, alt0)
            client.follow_target(lat, lon, alt, (vn, ve, 0.0))

        report(0.0)
        client.set_mode(client.follow_mode)
        _say(f"following a target {args.lead:g} m ahead at {args.speed:g} m/s "
             + (f"round a {args.circle:g} m circle" if args.circle else f"heading {args.heading:g} deg"))
        t0 = client.clock.now()
        boot0 = client.vehicle_time_s  # (the vehicle's time stamps say where the target was)
        next_print = 1.0
        while (t := client.clock.now() - t0) < args.duration:
            report(t)
            client.advance(1.0 / args.rate)
            p = client.telemetry.position
            if t >= next_print and p is not None:
                next_print += 1.0
                n, e, _, _ = target(p.time_s - boot0)
                dn, de = p.north_m - n, p.east_m - e
                _say(f"t {t:5.1f} s: {math.hypot(dn, de):5.2f} m from the target, bearing "
                     f"{math.degrees(math.atan2(de, dn)) % 360:5.1f} deg, {-p.down_m:.1f} m up")
        client.hold()
        _say("target stopped; holding")
    return EXIT_OK


def cmd_inject(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        if args.enable and client.get_param("SYS_FAILURE_EN") != 1:
            client.set_param("SYS_FAILURE_EN", 1)
            _say("SYS_FAILURE_EN 1")
        try:
            client.inject_failure(args.unit, args.type, args.instance)
        except GroundStationError as e:
            if "unknown" in str(e):
                raise UsageError(str(e)) from None
            raise
        _say(f"{args.unit} {args.type}" + (f" (instance {args.instance})" if args.instance else "") + ": injected")
    return EXIT_OK


def cmd_mode(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        names = client.mode_names()
        if args.name.upper() not in names:
            raise UsageError(f"mode {args.name!r} is not a {client.flavor} mode; known: {', '.join(names)}")
        client.set_mode(args.name)
        _say(f"mode {client.telemetry.mode}")
    return EXIT_OK


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    link, waits = shared.link, shared.waits
    p = add_command(sub, "arm", cmd_arm, "arm the motors", link)
    p.add_argument("--force", action="store_true", help="force it (skips the vehicle's pre-arm checks)")
    p = add_command(sub, "disarm", cmd_disarm, "disarm the motors", link)
    p.add_argument("--force", action="store_true", help="force it, even in the air (the vehicle falls)")
    p = add_command(sub, "takeoff", cmd_takeoff, "take off", link, waits,
                    description="Take off to --altitude above home. PX4 takes the command before arming and "
                                "climbs at arming; ArduPilot is switched to GUIDED and must be armed.")
    p.add_argument("--altitude", type=_positive, default=None, metavar="M",
                   help="metres above home (default: the vehicle's, PX4's MIS_TAKEOFF_ALT)")
    p.add_argument("--wait", action="store_true", help="until within 0.1 m of the altitude")
    p = add_command(sub, "land", cmd_land, "land where the vehicle is", link, waits)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add_command(sub, "rtl", cmd_rtl, "return to launch and land", link, waits)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add_command(sub, "goto", cmd_goto, "fly to a point of the local NED frame and hold there", link, waits,
                    description="Fly to NORTH EAST DOWN (m, the vehicle's LOCAL_NED frame: down is negative "
                                "above the origin) and hold there. Example: quadgcs goto 2 1 -2.5 --wait")
    p.add_argument("north", type=_finite, help="m")
    p.add_argument("east", type=_finite, help="m")
    p.add_argument("down", type=_finite, help="m (negative is up)")
    p.add_argument("--yaw", type=_finite, default=None, metavar="DEG",
                   help="heading, degrees clockwise from north (default: keep)")
    p.add_argument("--wait", action="store_true", help="until within 0.2 m of the point")
    p = add_command(sub, "orbit", cmd_orbit, "circle a point (MAV_CMD_DO_ORBIT, PX4's orbit mode)", link,
                    description="Circle a centre (default: where the vehicle is) at RADIUS m: > 0 clockwise seen "
                                "from above, < 0 counter-clockwise. Values past the vehicle's limits are capped by "
                                "it. Example: quadgcs orbit 10 --speed 2")
    p.add_argument("radius", type=_finite, help="m, signed (> 0 clockwise)")
    p.add_argument("--speed", type=_finite, default=None, metavar="M_S",
                   help="tangential speed (default: the vehicle's)")
    p.add_argument("--yaw-behaviour", type=int, default=None, choices=range(6), metavar="N",
                   help="0 nose to the centre (default), 1 initial heading, 2 free, 3 along the circle, 5 unchanged")
    p.add_argument("--center", default=None, metavar="LAT,LON", help="the centre, degrees (default: here)")
    p.add_argument("--alt", type=_finite, default=None, metavar="M", help="altitude AMSL (default: the current one)")
    p = add_command(sub, "follow", cmd_follow, "follow-me: stream a moving target (FOLLOW_TARGET) and follow it",
                    link, description="Stream a target moving in a line (or round --circle) as FOLLOW_TARGET and "
                                      "switch the vehicle to its follow mode (PX4 FOLLOWME, ArduPilot FOLLOW); the "
                                      "vehicle keeps FLW_TGT_DST at FLW_TGT_FA and FLW_TGT_HT (set them with "
                                      "quadgcs params set). Example: quadgcs follow --speed 3 --duration 30")
    p.add_argument("--speed", type=_finite, default=3.0, metavar="M_S", help="the target's speed (default 3)")
    p.add_argument("--heading", type=_finite, default=0.0, metavar="DEG", help="its course, deg from north")
    p.add_argument("--lead", type=_finite, default=10.0, metavar="M", help="how far ahead it starts (default 10)")
    p.add_argument("--circle", type=_positive, default=None, metavar="M", help="go round a circle of this radius")
    p.add_argument("--duration", type=_positive, default=30.0, metavar="S", help="seconds to stream (default 30)")
    p.add_argument("--rate", type=_positive, default=5.0, metavar="HZ", help="reports per second (default 5)")
    p = add_command(sub, "inject", cmd_inject, "inject a failure (MAV_CMD_INJECT_FAILURE, PX4's units and types)",
                    link, description="Inject a failure as PX4 SITL takes it: UNIT gps, baro, mag, motor, rc, "
                                      "mavlink (or a MAVLink FAILURE_UNIT name), --type off (default) ... or ok "
                                      "to end it. The vehicle must allow it (SYS_FAILURE_EN 1; --enable sets it). "
                                      "Example: quadgcs inject gps --enable; quadgcs inject motor --instance 1")
    p.add_argument("unit", help="gps, baro, mag, motor, rc, mavlink, or a FAILURE_UNIT name")
    p.add_argument("--type", default="off", metavar="TYPE",
                   help="off (default), stuck, garbage, wrong, slow, delayed, intermittent, or ok to end it")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="the motor, 1-4 (0: all)")
    p.add_argument("--enable", action="store_true", help="set SYS_FAILURE_EN 1 first")
    p = add_command(sub, "mode", cmd_mode, "set a flight mode by the flavor's name (LOITER, OFFBOARD, GUIDED ...)",
                    link)
    p.add_argument("name", help="PX4: LOITER, POSCTL, OFFBOARD, LAND, RTL ...; ArduPilot: GUIDED, LOITER, LAND ...")
