"""The mission microservice, vehicle side, in lock-step over real UDP with pymavlink's codec:
upload, download and clear of missions, fences and rally points, every refusal with its
MAV_MISSION_RESULT, and the transfer faults (dropped, duplicated and early items, a restart,
a cancel, a silent ground station)."""

from __future__ import annotations

import pytest

from fcu.mavlink.mission import RETRY_S, TIMEOUT_S
from fcu.vehicle.modes import Flavor
from fcu.vehicle.plans import CAPACITY, Cmd, Frame, PlanType

from .lockstep import M, Rig
from .missionlink import (
    HOME_LAT,
    NAN,
    do,
    download,
    fields,
    opaque_id,
    requests,
    said,
    same,
    send_item,
    upload,
    wp,
)


@pytest.fixture(params=[Flavor.PX4, Flavor.ARDUPILOT], ids=["px4", "ardupilot"])
def any_rig(request):
    r = Rig(flavor=request.param, rates={})  # no streams: the protocol's messages alone
    yield r
    r.close()


@pytest.fixture
def rig():
    r = Rig(rates={})
    yield r
    r.close()


MISSION = [
    wp(0, alt=5.0, command=Cmd.NAV_TAKEOFF, params=(0.0, 0.0, 0.0, NAN)),
    wp(1, 10.0, 0.0, params=(2.0, 1.5, 0.0, 90.0)),           # hold 2 s, accept 1.5 m, yaw 90 deg
    do(2, Cmd.DO_CHANGE_SPEED, 1, 3.0, -1),
    wp(3, 10.0, 10.0, params=(0.0, 0.0, 0.0, NAN)),
    do(4, Cmd.IMAGE_START_CAPTURE, 0, 2.0, 0),                 # a camera trigger: accepted
    do(5, Cmd.DO_JUMP, 1, 2),
    do(6, Cmd.NAV_RETURN_TO_LAUNCH),
]
FENCE = [
    wp(0, -50, -50, alt=0.0, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL,
       params=(4, 0, 0, 0), kind=PlanType.FENCE),
    wp(1, 50, -50, alt=0.0, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL,
       params=(4, 0, 0, 0), kind=PlanType.FENCE),
    wp(2, 50, 50, alt=0.0, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL,
       params=(4, 0, 0, 0), kind=PlanType.FENCE),
    wp(3, -50, 50, alt=0.0, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=M.MAV_FRAME_GLOBAL,
       params=(4, 0, 0, 0), kind=PlanType.FENCE),
    wp(4, 20, 20, alt=0.0, command=Cmd.NAV_FENCE_CIRCLE_EXCLUSION, frame=M.MAV_FRAME_GLOBAL,
       params=(5.0, 0, 0, 0), kind=PlanType.FENCE),
]
RALLY = [wp(0, 30, 0, alt=10.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY),
         wp(1, -30, 0, alt=12.0, command=Cmd.NAV_RALLY_POINT, params=(0, 0, 0, 0), kind=PlanType.RALLY)]
PLANS = {PlanType.MISSION: MISSION, PlanType.FENCE: FENCE, PlanType.RALLY: RALLY}


def _as_flavor(rig, kind, items):
    """In the ArduPilot flavor a mission's item 0 is home: a planner puts a placeholder there."""
    if kind is PlanType.MISSION and rig.server.flavor is Flavor.ARDUPILOT:
        home = wp(0, alt=0.0, frame=M.MAV_FRAME_GLOBAL, params=(0, 0, 0, 0))
        shifted = [home] + [(it[0] + 1, *it[1:]) for it in items]
        return [(s, f, c, cur, a, (p1 + 1 if c == Cmd.DO_JUMP else p1), p2, p3, p4, x, y, z, k)
                for (s, f, c, cur, a, p1, p2, p3, p4, x, y, z, k) in shifted]
    return items


# --- upload, download, clear --------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", list(PlanType), ids=lambda k: k.name.lower())
def test_upload_then_download_gives_the_same_plan(any_rig, kind):
    rig = any_rig
    items = _as_flavor(rig, kind, PLANS[kind])
    ack = upload(rig, items, kind)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == kind
    assert (ack.target_system, ack.target_component) == (255, 190)
    count, got = download(rig, kind)
    assert count.count == len(items) and count.mission_type == kind
    start = 1 if kind is PlanType.MISSION and rig.server.flavor is Flavor.ARDUPILOT else 0
    for want, have in zip(items[start:], got[start:]):
        assert same(fields(have), want), (fields(have), want)
    if rig.server.flavor is Flavor.PX4:  # PX4 keeps an id per plan, in the ACK and the COUNT
        assert opaque_id(ack) != 0 and opaque_id(count) == opaque_id(ack)
    else:  # ArduPilot sends none; its item 0 is home, where it is now
        assert opaque_id(ack) == 0 and opaque_id(count) == 0
        if kind is PlanType.MISSION:
            home = got[0]
            assert home.command == Cmd.NAV_WAYPOINT and home.x == round(HOME_LAT * 1e7)
            assert home.z == pytest.approx(488.0)


def test_the_same_plan_keeps_its_id_another_gets_a_new_one(rig):
    first = opaque_id(upload(rig, MISSION))
    assert opaque_id(upload(rig, MISSION)) == first
    changed = [*MISSION[:-1], wp(6, 0, 0, command=Cmd.NAV_LAND, params=(0, 0, 0, NAN))]
    assert opaque_id(upload(rig, changed)) not in (0, first)
    # each plan type keeps its own id
    upload(rig, FENCE, PlanType.FENCE)
    assert rig.vehicle.commander.plans.opaque_id(PlanType.FENCE) not in (0, rig.vehicle.commander.plans.opaque_id(
        PlanType.MISSION))


def test_legacy_mission_item_upload_and_download(rig):
    """Older MAVProxy and DroneKit answer with MISSION_ITEM: the vehicle then asks with MISSION_REQUEST."""
    rig.gcs.mav.mission_count_send(1, 1, len(MISSION), 0)
    rig.step(0.01)
    assert requests(rig) == [(0, 0, "MISSION_REQUEST_INT")]
    send_item(rig, MISSION[0], legacy=True)
    rig.step(0.01)
    assert requests(rig) == [(1, 0, "MISSION_REQUEST")]
    for item in MISSION[1:]:
        send_item(rig, item, legacy=True)
        rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    _, got = download(rig, legacy=True)
    for want, have in zip(MISSION, got):  # float32 degrees: about 4e-6 deg (0.4 m) of resolution here
        assert have.x == pytest.approx(want[9] * 1e-7, abs=4e-6) and have.command == want[2]
    import numpy as np

    _, got_int = download(rig)  # stored as sent: the float32 degrees in 1e-7 deg
    assert [g.x for g in got_int] == [round(float(np.float32(w[9] * 1e-7)) * 1e7) for w in MISSION]


def test_clear_each_type_and_all(rig):
    for kind, items in PLANS.items():
        assert upload(rig, items, kind).type == M.MAV_MISSION_ACCEPTED
    rig.gcs.mav.mission_clear_all_send(1, 1, int(PlanType.FENCE))
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(rig, PlanType.FENCE)[0].count == 0
    assert download(rig, PlanType.MISSION)[0].count == len(MISSION)
    rig.gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert [download(rig, kind)[0].count for kind in PlanType] == [0, 0, 0]
    # an upload of zero items clears too
    upload(rig, RALLY, PlanType.RALLY)
    rig.gcs.mav.mission_count_send(1, 1, 0, int(PlanType.RALLY))
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(rig, PlanType.RALLY)[0].count == 0


def test_the_declared_capacity_is_held(rig):
    big = [wp(i, i * 0.5, 0.0) for i in range(CAPACITY[PlanType.MISSION])]
    assert upload(rig, big).type == M.MAV_MISSION_ACCEPTED
    rig.gcs.mav.mission_count_send(1, 1, CAPACITY[PlanType.MISSION] + 1, 0)
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    assert "at most 2000" in said(rig)
    assert download(rig)[0].count == CAPACITY[PlanType.MISSION]  # the plan in force stays


# --- every refusal: its result, a STATUSTEXT naming the item, the previous plan in force ---------------------

BAD = {
    "unsupported command": (PlanType.MISSION, [wp(0), do(1, Cmd.DO_ORBIT, 5.0)], M.MAV_MISSION_UNSUPPORTED,
                            "mission item 1 (DO_ORBIT)"),
    "unknown command": (PlanType.MISSION, [wp(0), do(1, 31999)], M.MAV_MISSION_UNSUPPORTED, "command 31999"),
    "fence item in a mission": (PlanType.MISSION, [wp(0), (1, *FENCE[4][1:12], 0)], M.MAV_MISSION_UNSUPPORTED,
                                "mission item 1 (NAV_FENCE_CIRCLE_EXCLUSION)"),
    "waypoint in a rally plan": (PlanType.RALLY, [wp(0, kind=PlanType.RALLY)], M.MAV_MISSION_UNSUPPORTED,
                                 "rally item 0 (NAV_WAYPOINT)"),
    "local frame": (PlanType.MISSION, [wp(0, frame=M.MAV_FRAME_LOCAL_NED)], M.MAV_MISSION_UNSUPPORTED_FRAME,
                    "frame LOCAL_NED"),
    "position in the mission frame": (PlanType.MISSION, [wp(0, frame=M.MAV_FRAME_MISSION)],
                                      M.MAV_MISSION_UNSUPPORTED_FRAME, "needs a global frame"),
    "unknown frame": (PlanType.MISSION, [wp(0, frame=42)], M.MAV_MISSION_UNSUPPORTED_FRAME, "frame 42"),
    "latitude out of range": (PlanType.MISSION, [(*wp(0)[:9], 950_000_000, *wp(0)[10:])],
                              M.MAV_MISSION_INVALID_PARAM5_X, "latitude 95"),
    "longitude out of range": (PlanType.MISSION, [(*wp(0)[:10], 1_900_000_000, *wp(0)[11:])],
                               M.MAV_MISSION_INVALID_PARAM6_Y, "longitude 190"),
    "altitude not a number": (PlanType.MISSION, [(*wp(0)[:11], NAN, 0)], M.MAV_MISSION_INVALID_PARAM7, "altitude"),
    "polygon of two vertices": (PlanType.FENCE, [(*it[:5], 2.0, *it[6:]) for it in FENCE[:2]],
                                M.MAV_MISSION_INVALID_PARAM1, "at least 3 vertices"),
    "polygon short of its vertices": (PlanType.FENCE, FENCE[:3], M.MAV_MISSION_INVALID, "declares 4 vertices"),
    "circle of negative radius": (PlanType.FENCE, [(0, *FENCE[4][1:5], -1.0, *FENCE[4][6:])],
                                M.MAV_MISSION_INVALID_PARAM1, "radius"),
    "jump to nowhere": (PlanType.MISSION, [wp(0), do(1, Cmd.DO_JUMP, 7, 1)], M.MAV_MISSION_INVALID_PARAM1,
                        "jump target 7"),
    "negative loiter time": (PlanType.MISSION, [wp(0, command=Cmd.NAV_LOITER_TIME, params=(-3, 0, 0, 0))],
                             M.MAV_MISSION_INVALID_PARAM1, "time -3"),
    "item of another plan type": (PlanType.MISSION, [wp(0), wp(1, kind=PlanType.RALLY)], M.MAV_MISSION_ERROR,
                                  "mission type 2"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_every_refusal_has_its_result_a_reason_and_keeps_the_plan(rig, case):
    kind, items, result, needle = BAD[case]
    before = PLANS[kind]
    assert upload(rig, before, kind).type == M.MAV_MISSION_ACCEPTED
    said(rig)
    ack = upload(rig, items, kind)
    assert ack.type == result, (case, ack.type)
    assert ack.mission_type == kind
    text = said(rig)
    assert needle in text and "previous plan stays" in text, text
    count, got = download(rig, kind)
    assert count.count == len(before) and same(fields(got[-1]), before[-1])


def test_an_item_ahead_of_the_requested_one_is_an_invalid_sequence(rig):
    upload(rig, MISSION)
    rig.gcs.mav.mission_count_send(1, 1, 3, 0)
    rig.step(0.01)
    assert requests(rig) == [(0, 0, "MISSION_REQUEST_INT")]
    send_item(rig, wp(0))
    rig.step(0.01)
    send_item(rig, wp(2))  # item 1 skipped
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    assert "item 2 came where item 1 was requested" in said(rig)
    assert download(rig)[0].count == len(MISSION)


def test_a_mission_type_that_does_not_exist_is_unsupported(rig):
    rig.gcs.mav.mission_count_send(1, 1, 2, 7)
    rig.step(0.01)
    ack = rig.gcs.last("MISSION_ACK")
    assert ack.type == M.MAV_MISSION_UNSUPPORTED and ack.mission_type == 7
    assert "mission type 7" in said(rig)


# --- transfer faults -------------------------------------------------------------------------------------------

def test_a_dropped_request_is_sent_again_then_the_upload_completes(rig):
    rig.gcs.mav.mission_count_send(1, 1, 2, 0)
    rig.step(0.01)
    assert requests(rig) == [(0, 0, "MISSION_REQUEST_INT")]  # "lost": not answered
    rig.step(RETRY_S + 0.01)
    assert requests(rig) == [(0, 0, "MISSION_REQUEST_INT")]  # asked again
    send_item(rig, wp(0))
    rig.step(0.01)
    send_item(rig, wp(1, 5.0))
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED


def test_a_duplicated_item_is_ignored_and_the_expected_one_asked_for(rig):
    rig.gcs.mav.mission_count_send(1, 1, 3, 0)
    rig.step(0.01)
    send_item(rig, wp(0))
    rig.step(0.01)
    assert requests(rig) == [(0, 0, "MISSION_REQUEST_INT"), (1, 0, "MISSION_REQUEST_INT")]
    send_item(rig, wp(0))  # the same item again (its retry crossed the next request)
    rig.step(0.01)
    assert requests(rig) == [(1, 0, "MISSION_REQUEST_INT")]
    assert rig.gcs.take("MISSION_ACK") == []
    send_item(rig, wp(1))
    rig.step(0.01)
    send_item(rig, wp(2))
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert download(rig)[0].count == 3


def test_a_second_count_mid_transfer_starts_over(rig):
    upload(rig, MISSION)
    rig.gcs.mav.mission_count_send(1, 1, 4, 0)
    rig.step(0.01)
    send_item(rig, wp(0))
    rig.step(0.01)
    requests(rig)
    ack = upload(rig, [wp(0), wp(1, 3.0)])  # the ground station started over with another plan
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert download(rig)[0].count == 2


def test_a_second_upload_from_another_ground_station_is_denied(rig):
    from .lockstep import Gcs

    other = Gcs(system_id=246, component_id=190)
    try:
        rig.gcs.mav.mission_count_send(1, 1, 2, 0)
        rig.step(0.01)
        # the other station talks to the vehicle's link too (it learns the peer by the first datagram)
        other.peer = rig.gcs.peer
        other.mav.mission_count_send(1, 1, 1, 0)
        rig.step(0.01)
        assert "another upload (system 255)" in said(rig)
        send_item(rig, wp(0))
        rig.step(0.01)
        send_item(rig, wp(1))
        rig.step(0.01)
        acks = [a.type for a in rig.gcs.take("MISSION_ACK")]
        assert acks == [M.MAV_MISSION_DENIED, M.MAV_MISSION_ACCEPTED]  # both go to the link's peer
    finally:
        other.close()


def test_a_cancel_mid_transfer_keeps_the_previous_plan(rig):
    upload(rig, MISSION)
    rig.gcs.mav.mission_count_send(1, 1, 3, 0)
    rig.step(0.01)
    send_item(rig, wp(0))
    rig.step(0.01)
    rig.gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0)
    rig.step(0.01)
    assert "cancelled by the ground station at item 1" in said(rig)
    requests(rig)
    rig.step(1.0)
    assert requests(rig) == []  # no more requests
    assert download(rig)[0].count == len(MISSION)


def test_a_silent_ground_station_times_out_and_the_previous_plan_stays(rig):
    upload(rig, MISSION)
    rig.gcs.mav.mission_count_send(1, 1, 3, 0)
    rig.step(0.01)
    send_item(rig, wp(0))
    rig.step(0.01)
    requests(rig)
    rig.step(TIMEOUT_S - 0.1)
    retries = requests(rig)
    assert len(retries) == pytest.approx((TIMEOUT_S - 0.1) / RETRY_S, abs=1)
    assert {r[0] for r in retries} == {1}
    assert rig.gcs.take("MISSION_ACK") == []
    rig.step(0.2)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_OPERATION_CANCELLED
    assert "timed out waiting for item 1" in said(rig)
    rig.step(1.0)
    assert requests(rig) == []
    send_item(rig, wp(1))  # too late: ignored
    rig.step(0.01)
    assert download(rig)[0].count == len(MISSION)


def test_several_download_requests_at_once_are_all_answered(rig):
    """MAVProxy asks for several items without waiting for each."""
    upload(rig, MISSION)
    rig.gcs.mav.mission_request_list_send(1, 1, 0)
    for seq in (0, 1, 2, 3, 3):
        rig.gcs.mav.mission_request_int_send(1, 1, seq, 0)
    rig.step(0.01)
    assert [m.seq for m in rig.gcs.take("MISSION_ITEM_INT")] == [0, 1, 2, 3, 3]
    rig.gcs.mav.mission_request_int_send(1, 1, 99, 0)
    rig.step(0.01)
    assert rig.gcs.last("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    assert "item 99 requested" in said(rig)


def test_plan_numbers_are_mavlinks():
    """The vehicle's own names of MAVLink numbers (it imports no pymavlink) are pymavlink's."""
    for cmd in Cmd:
        assert getattr(M, f"MAV_CMD_{cmd.name}") == cmd.value, cmd
    for frame in Frame:
        assert getattr(M, f"MAV_FRAME_{frame.name}") == frame.value, frame
    for kind in PlanType:
        assert getattr(M, f"MAV_MISSION_TYPE_{kind.name}") == kind.value
    from fcu.mavlink.mission import RESULT

    for problem, result in RESULT.items():
        assert result == getattr(M, f"MAV_MISSION_{problem.name}")


def test_the_last_item_sent_again_gets_the_final_ack_again(rig):
    """Its MISSION_ACK was lost: the ground station repeats the last item (PX4 answers it again)."""
    assert upload(rig, MISSION).type == M.MAV_MISSION_ACCEPTED
    send_item(rig, MISSION[-1])
    rig.step(0.01)
    ack = rig.gcs.last("MISSION_ACK")
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED and opaque_id(ack) != 0
    send_item(rig, MISSION[2])  # any other item of the ended upload: nothing
    rig.step(0.01)
    assert rig.gcs.take("MISSION_ACK") == []
