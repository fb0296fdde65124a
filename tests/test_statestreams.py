"""The compiled state streams (fcu.mavlink.statestreams) give pymavlink's bytes: their
payloads are what pymavlink packs of the fields the frame conversions (fcu.frames) give,
computed here in plain Python; their packets are what fcu.mavlink.wire frames (and so what
pymavlink's encoder sends); the compiled form and the plain twin agree byte for byte; and a
server sends them framed together only on a link that neither signs nor logs packet by
packet, every packet numbered in turn."""

from __future__ import annotations

import itertools
import math
import random
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from fcu import frames
from fcu.control import closed_loop
from fcu.mavlink import statestreams as ss
from fcu.mavlink import wire
from sim.jit import plain
from sim.state import N_X, X
from sim.vehicle import PAPER_VEHICLE, VP

K = wire.KINDS
DT_S = closed_loop.DT_S


def _case(rng: random.Random) -> dict:
    """A state, the velocity a tick before, the vehicle array (a GPS fault or none), the
    geometry and the time: far from a hover too (yaw round the circle, speeds past what
    GLOBAL_POSITION_INT's cm/s carry, the time past time_boot_ms's wrap)."""
    x = np.zeros(N_X)
    x[X.PHI], x[X.THETA] = rng.uniform(-1.3, 1.3), rng.uniform(-1.3, 1.3)
    x[X.PSI] = rng.uniform(-12.0, 12.0)
    for i in (X.DPHI, X.DTHETA, X.DPSI):
        x[i] = rng.uniform(-6.0, 6.0)
    for i in (X.PX, X.PY, X.PZ):
        x[i] = rng.choice([0.0, rng.uniform(-3000.0, 3000.0)])
    for i in (X.VX, X.VY, X.VZ):
        x[i] = rng.choice([0.0, rng.uniform(-30.0, 30.0), rng.uniform(-400.0, 400.0)])
    last_v = x[[X.VX, X.VY, X.VZ]] + np.array([rng.uniform(-0.05, 0.05) for _ in range(3)])
    vp = PAPER_VEHICLE.to_array().copy()
    vp[VP.GPS_FAULT] = rng.choice([0.0, 0.0, 1.0, 2.0])
    for i in (VP.GPS_X, VP.GPS_Y, VP.GPS_VX, VP.GPS_VY):
        vp[i] = rng.uniform(-50.0, 50.0)
    geo = [rng.uniform(-20.0, 20.0), rng.uniform(-20.0, 20.0), rng.uniform(-2.0, 2.0),
           rng.uniform(-80.0, 80.0), rng.uniform(-180.0, 180.0), rng.uniform(-10.0, 3000.0), rng.uniform(-5.0, 5.0)]
    t_s = rng.choice([0.0, rng.uniform(0.0, 600.0), rng.uniform(4.0e6, 1.0e7)]) // DT_S * DT_S
    return {"x": x, "last_v": last_v, "vp": vp, "geo": geo, "t_s": t_s}


def _payloads(module, case: dict) -> bytes:
    work = np.zeros(ss.N_WORK)
    work[: ss.N_G] = case["geo"]
    out = np.zeros(ss.PAYLOAD_BYTES, dtype=np.uint8)
    module.payloads(case["x"], case["last_v"], case["vp"], work, case["t_s"], out)
    return out.tobytes()


def _expected(case: dict) -> list[bytes]:
    """The five payloads packed by pymavlink's layout (wire.Kind) from fields worked out here."""
    x, vp = case["x"].tolist(), case["vp"]
    ox, oy, oz, lat0, lon0, alt0, home_z = case["geo"]
    t = case["t_s"]
    boot_ms, usec = int(t * 1000.0) & 0xFFFFFFFF, int(t * 1e6)
    phi, theta, psi = x[X.PHI], x[X.THETA], x[X.PSI]
    roll, pitch, yaw = frames.frd_euler_from_flu(phi, theta, psi)
    p, q, r = frames.body_rates_frd(phi, theta, psi, x[X.DPHI], x[X.DTHETA], x[X.DPSI])
    px, py, vx, vy = x[X.PX], x[X.PY], x[X.VX], x[X.VY]
    if vp[VP.GPS_FAULT] == 1.0:  # stuck
        px, py, vx, vy = (float(vp[i]) for i in (VP.GPS_X, VP.GPS_Y, VP.GPS_VX, VP.GPS_VY))
    elif vp[VP.GPS_FAULT] == 2.0:  # off by
        px, py = px + float(vp[VP.GPS_X]), py + float(vp[VP.GPS_Y])
    n, e, d = frames.ned_from_nwu(px - ox, py - oy, x[X.PZ] - oz)
    vn, ve, vd = frames.ned_from_nwu(vx, vy, x[X.VZ])
    lat, lon, alt = frames.global_from_local_ned(n, e, d, lat0, lon0, alt0)

    def clip16(value: float) -> int:
        return max(-32768, min(32767, int(round(value))))

    accel = [(x[i] - case["last_v"][k]) / DT_S for k, i in enumerate((X.VX, X.VY, X.VZ))]
    fx, fy, fz = frames.specific_force_frd(phi, theta, psi, *accel, float(vp[VP.G]))
    alt_amsl = alt0 + (x[X.PZ] - oz)
    pressure = 1013.25 * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588
    return [
        K.ATTITUDE(boot_ms, roll, pitch, yaw, p, q, r).payload,
        K.ATTITUDE_QUATERNION(boot_ms, *frames.quaternion_frd(roll, pitch, yaw), p, q, r, [0.0] * 4).payload,
        K.LOCAL_POSITION_NED(boot_ms, n, e, d, vn, ve, vd).payload,
        K.GLOBAL_POSITION_INT(boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                              int(round((x[X.PZ] - home_z) * 1000)), clip16(vn * 100), clip16(ve * 100),
                              clip16(vd * 100), int(round(frames.heading_ned_deg(psi) * 100.0)) % 36000).payload,
        K.HIGHRES_IMU(usec, fx, fy, fz, p, q, r, 0.21, 0.0, 0.42, pressure, 0.0, alt_amsl, 25.0, 0x1FFF, 0).payload,
    ]


def test_the_layout_is_pymavlinks():
    assert ss.NAMES == tuple(c.msgname for c in ss.CLASSES)
    assert [b - a for a, b in ss.SPANS] == [c.unpacker.size for c in ss.CLASSES]
    assert ss.SPANS[0][0] == 0 and all(ss.SPANS[k][1] == ss.SPANS[k + 1][0] for k in range(len(ss.SPANS) - 1))


def test_the_compiled_payloads_are_what_pymavlink_packs_of_the_frames_fields():
    rng = random.Random(3)
    faults = set()
    for _ in range(400):
        case = _case(rng)
        faults.add(float(case["vp"][VP.GPS_FAULT]))
        blob = _payloads(ss, case)
        got = [blob[a:b] for a, b in ss.SPANS]
        assert got == _expected(case), case
    assert faults == {0.0, 1.0, 2.0}


def test_the_compiled_form_and_the_plain_twin_agree_byte_for_byte():
    twin = plain("fcu.mavlink.statestreams")
    assert twin.payloads is not ss.payloads and not hasattr(twin.payloads, "py_func")
    rng = random.Random(4)
    for _ in range(200):
        case = _case(rng)
        blob = _payloads(ss, case)
        assert _payloads(twin, case) == blob
        payload = np.frombuffer(blob, dtype=np.uint8)
        mask, seq = rng.randrange(1, 1 << ss.N_KINDS), rng.randrange(256)
        outs = [np.zeros(ss.FRAMES_BYTES, dtype=np.uint8) for _ in range(2)]
        n = ss.frame(payload, mask, seq, 7, 1, outs[0])
        assert twin.frame(payload, mask, seq, 7, 1, outs[1]) == n
        assert outs[0][:n].tobytes() == outs[1][:n].tobytes()


def test_framed_together_they_are_the_packets_wire_frames_one_by_one():
    assert ss.PACKET_OVERHEAD == wire.PACKET_OVERHEAD  # (both read from pymavlink: the kernel does not import wire)
    rng = random.Random(5)
    for _ in range(300):
        case = _case(rng)
        if rng.random() < 0.2:  # payloads mostly zero: the truncation keeps one byte
            case["x"][:] = 0.0
            case["last_v"][:] = 0.0
            case["t_s"] = 0.0
        blob = _payloads(ss, case)
        mask, seq = rng.randrange(1, 1 << ss.N_KINDS), rng.randrange(256)
        system, component = rng.randrange(1, 256), rng.randrange(256)
        out = np.zeros(ss.FRAMES_BYTES, dtype=np.uint8)
        n = ss.frame(np.frombuffer(blob, dtype=np.uint8), mask, seq, system, component, out)
        expected = b""
        for k, (a, b) in enumerate(ss.SPANS):
            if mask >> k & 1:
                expected += wire.frame_with(system, component, seq % 256, None,
                                            wire.Packed(getattr(K, ss.NAMES[k]), blob[a:b]))
                seq += 1
        assert out[:n].tobytes() == expected


def _parsed(sock: socket.socket) -> list:
    codec = apm.MAVLink(None)
    msgs = []
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return msgs
        msgs.extend(codec.parse_buffer(data) or [])


@pytest.mark.parametrize("how", ["plain", "signed", "logged"])
def test_a_link_gets_the_state_streams_framed_together_only_where_it_takes_frames(tmp_path, how):
    """On a plain link, and on one whose packets a flight log records, the state streams go
    framed together (the log records each packet of them as sent); a signing link gets them
    one by one. Either way every packet parses, the sequence numbers run on without a gap,
    and the state streams are all there."""
    from fcu.mavlink import flightlog
    from fcu.mavlink.links import UdpOutLink
    from fcu.mavlink.server import MavlinkServer
    from fcu.mavlink.telemetry import RATES_ONBOARD
    from fcu.vehicle.simvehicle import SimVehicle

    ground = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ground.bind(("127.0.0.1", 0))
    ground.setblocking(False)
    link = UdpOutLink("127.0.0.1", ground.getsockname()[1], 1, 1)
    log = None
    if how == "signed":
        link.codec.signing.secret_key = bytes(range(32))
        link.codec.signing.sign_outgoing = True
    elif how == "logged":
        log = flightlog.FlightLog(tmp_path)
        flightlog.attach(link, log, received=False)
    assert link.takes_frames is (how != "signed")
    framed: list[int] = []
    send_frames = link.send_frames
    link.send_frames = lambda data, count: (framed.append(count), send_frames(data, count))  # type: ignore[method-assign]
    server = MavlinkServer(SimVehicle(), [(link, dict(RATES_ONBOARD))], system_id=1)
    try:
        server.step(0.5)
        msgs = _parsed(ground)
        assert len(msgs) == link.stats.sent > 100
        seqs = [m.get_seq() for m in msgs]
        assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
        kinds = [m.get_type() for m in msgs]
        assert kinds.count("ATTITUDE") == 50 and all(name in kinds for name in ss.NAMES)
        assert {m.get_msgbuf()[2] & 1 for m in msgs} == {1 if how == "signed" else 0}  # (incompat flags: signed)
        assert (sum(framed) > 0) is (how != "signed")
        if log is not None:  # every packet sent, each its own record, the bytes as the ground got them
            log.close()
            records = flightlog.read_tlog(log.tlog_path).records
            assert [bytes(m.get_msgbuf()) for m in msgs] == [packet for _, packet in records]
            assert log.packets_out == link.stats.sent
        att = [m for m in msgs if m.get_type() == "ATTITUDE"]
        assert [m.time_boot_ms for m in att] == sorted(m.time_boot_ms for m in att)
        assert all(math.isfinite(m.roll) for m in att)
    finally:
        server.close()
        ground.close()
        if log is not None:
            log.close()
