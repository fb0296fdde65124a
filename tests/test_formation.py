"""``quadgcs fly --fleet`` / ``--formation``: a formation flown over real UDP against a real
``quadfcu serve --count 2`` (a subprocess at 2x real time, its vehicles spawned 3 m apart),
and bad formations refused with a message."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from groundstation import analysis
from groundstation.cli import main

from .mavclient import free_udp_port, stop
from .test_quadgcs import gcs_start

SPEED = 2.0
#: climb to 1 m, rest, then 1.5 m north (linear: the rest at the top is exact)
ROUTE = "t_s,north_m,east_m,down_m\n0,0,0,0\n2,0,0,-1\n3,0,0,-1\n5,1.5,0,-1\n"


def test_bad_formations_are_refused_before_connecting(tmp_path, capsys):
    nobody = f"udpin:127.0.0.1:{free_udp_port()}"
    (tmp_path / "route.csv").write_text(ROUTE)
    (tmp_path / "close.toml").write_text('[[vehicle]]\nsystem = 1\neast_m = 0.0\n\n[[vehicle]]\nsystem = 2\n'
                                         'east_m = 0.5\n')
    (tmp_path / "typo.toml").write_text('[[vehicle]]\nsystem = 1\neast = 2.0\n')
    (tmp_path / "nan.json").write_text('{"vehicle": [{"system": 1, "north_m": "far"}]}')
    route = str(tmp_path / "route.csv")
    cases = {
        "overlap": (["fly", route, "--formation", tmp_path / "close.toml"], "slots 0.50 m apart"),
        "typo": (["fly", route, "--formation", tmp_path / "typo.toml"], "vehicle 1: unknown key 'east'"),
        "bad offset": (["fly", route, "--formation", tmp_path / "nan.json"], "north_m must be a finite number"),
        "bad ids": (["fly", route, "--fleet", "1-x"], "'1-x' is not a number or a range"),
        "spacing alone": (["fly", route, "--offset-spacing", "2"], "give --fleet IDS too"),
        "zero spacing": (["fly", route, "--fleet", "1-2", "--offset-spacing", "0"], "must be a number > 0"),
        "no trajectory": (["fly", "--fleet", "1-2"], "give the trajectory"),
        "assigning a file's slots": (["fly", route, "--formation", tmp_path / "close.toml", "--assign-slots",
                                      "nearest"], "--assign-slots is for --offset-spacing"),
        "assigning no slots": (["fly", route, "--fleet", "1-2", "--assign-slots", "nearest"],
                               "give --offset-spacing M too"),
        "assigning one vehicle": (["fly", route, "--assign-slots", "nearest"], "give --fleet IDS and"),
    }
    for name, (args, message) in cases.items():  # in process: the command line's own entry point
        try:
            rc = main([*map(str, args), "--connect", nobody, "--timeout", "0.5", "--out", str(tmp_path / "o")])
        except SystemExit as exc:  # argparse's own refusal (exit 2, usage on stderr)
            rc = exc.code
        err = capsys.readouterr().err
        assert rc == 2, (name, err)
        assert message in err and "no heartbeat" not in err, (name, err)


def test_two_vehicles_fly_a_formation_in_one_frame(tmp_path):
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    (tmp_path / "route.csv").write_text(ROUTE)
    route = str(tmp_path / "route.csv")
    # slots swapped: the vehicles would meet head-on in the join
    (tmp_path / "swap.toml").write_text('[[vehicle]]\nsystem = 1\neast_m = 3.0\n\n[[vehicle]]\nsystem = 2\n'
                                        'east_m = 0.0\n')
    fleet = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--count", "2", "--speed", str(SPEED),
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        swap = gcs_start("fly", route, "--formation", tmp_path / "swap.toml", "--relative", "--connect", url,
                         "--timeout", "60", "--out", tmp_path / "s").finish(90)
        swap.check_clean()
        assert swap.rc == 2, swap.stderr
        assert "systems 1 and 2 come" in swap.stderr and "in the join" in swap.stderr
        unknown = gcs_start("fly", route, "--fleet", "1,7", "--connect", url, "--timeout", "3",
                            "--out", tmp_path / "u").finish(60)
        unknown.check_clean()
        assert unknown.rc == 3, unknown.stderr
        assert "no heartbeat from system 7" in unknown.stderr and "heard: systems 1, 2" in unknown.stderr

        # vehicle 2 spawned 3 m east of vehicle 1; its slot is 2 m east of it: it joins, then both fly
        out = tmp_path / "flight"
        proc = gcs_start("fly", route, "--fleet", "1-2", "--offset-spacing", "2", "--relative", "--rate", "25",
                         "--interpolation", "linear", "--connect", url, "--out", out,
                         "--json", out / "f.json").finish(120)
        proc.check_clean()
        assert proc.rc == 0, (proc.stdout, proc.stderr)
        assert "minimum separation flown" in proc.stdout and "ISE per vehicle" in proc.stdout

        # led by system 2 (3 m east of system 1), slots 2 m apart: in the order of --fleet system 1
        # would fly through system 2 in the join (refused); given by distance, both move east
        crossing = gcs_start("fly", route, "--fleet", "2,1", "--offset-spacing", "2", "--relative", "--connect", url,
                             "--timeout", "60", "--out", tmp_path / "c").finish(60)
        crossing.check_clean()
        assert crossing.rc == 2 and "in the join" in crossing.stderr, crossing.stderr
        assert "--assign-slots nearest" in crossing.stderr  # the way out, named
        near = tmp_path / "nearest"
        nearest = gcs_start("fly", route, "--fleet", "2,1", "--offset-spacing", "2", "--assign-slots", "nearest",
                            "--relative", "--rate", "25", "--interpolation", "linear", "--connect", url, "--out", near,
                            "--json", near / "n.json").finish(120)
        nearest.check_clean()
        assert nearest.rc == 0, (nearest.stdout, nearest.stderr)
        assert "system 2 to the slot at north/east/down 0/2/0 m" in nearest.stdout, nearest.stdout
    finally:
        stop(fleet)
    flown_apart = json.loads((near / "n.json").read_text())["min_separation_m"]["flown"]["distance_m"]
    assert flown_apart > 1.5, flown_apart
    summary = json.loads((out / "f.json").read_text())
    assert "origin of system 1" in summary["frame"] and "HOME_POSITION" in summary["frame"]
    v1, v2 = summary["vehicles"]
    np.testing.assert_allclose(v2["origin_ned_m"], [0.0, 3.0, 0.0], atol=0.05)  # its spawn point
    assert summary["join_s"] > 1.0  # vehicle 2 moved 1 m west to its slot first
    for v in (v1, v2):
        ise = v["metrics"]["ise"]
        assert all(math.isfinite(ise[a]) and ise[a] < 0.05 for a in ("x", "y", "z")), ise
    flown, planned = summary["min_separation_m"]["flown"], summary["min_separation_m"]["planned"]
    assert abs(planned["distance_m"] - 2.0) < 0.05
    assert 1.7 < flown["distance_m"] < 2.3 and flown["systems"] == [1, 2]
    # where each vehicle ended, in its own LOCAL_NED: the route's end shifted into its slot
    for v, east_m in ((v1, 0.0), (v2, -1.0)):
        rec = analysis.read_tlog(v["tlog"])
        end = rec.position[-1, 1:4]
        np.testing.assert_allclose(end, [1.5, east_m, -1.0], atol=0.2)


def test_a_ground_start_without_a_straight_climb_is_joined_in_the_air():
    """A trajectory that climbs away diagonally from the ground, flown by two vehicles on the
    ground whose slots are away from them: the join ends where the trajectory is first
    JOIN_ALTITUDE_M up (it skips the part below), so no vehicle lands at its start to take
    off again; with a straight climb the join still ends at the top of the climb."""
    from groundstation.formation import JOIN_ALTITUDE_M, Member, plan
    from groundstation.trajectory import waypoints

    diagonal = waypoints([0.0, 4.0, 6.0], [(0.0, 0.0, 0.0), (2.0, 0.0, -2.0), (2.0, 1.0, -2.0)], [0.0] * 3,
                         interpolation="linear")
    members = [Member(1, diagonal, (0.0, 0.0, 0.0)), Member(2, diagonal, (0.0, 2.0, 0.0))]
    present = {1: (0.0, 0.0, 0.0), 2: (0.0, 0.0, 0.0)}  # each on the ground at its home
    origins = {1: (0.0, 0.0, 0.0), 2: (0.0, 3.0, 0.0)}  # vehicle 2 spawned 3 m east
    plans = plan(members, present, origins, relative=True)
    for p in plans:
        assert p.join_s > 1.0 and p.skip_s == pytest.approx(2.0, abs=0.011)  # 1 m up at t = 2 s
        t = np.arange(0.0, p.join_s + p.scored_s, 0.01)
        height = -p.formation_positions(t)[:, 2]
        up = np.flatnonzero(height >= 0.5 * JOIN_ALTITUDE_M)[0]
        assert height[up:].min() >= 0.5 * JOIN_ALTITUDE_M - 1e-6, p.system_id  # never back on the ground
        # the trajectory after the join is the given one from its skip on, in the slot
        after = p.formation_positions(np.array([p.join_s, p.join_s + 2.0]))
        slot = np.add(p.shift_ned_m, p.origin_ned_m)
        np.testing.assert_allclose(after, diagonal.sample(np.array([2.0, 4.0])).position_ned_m + slot, atol=1e-6)
    straight = waypoints([0.0, 2.0, 3.0, 5.0], [(0, 0, 0), (0, 0, -1), (0, 0, -1), (1.5, 0, -1)], [0.0] * 4,
                         interpolation="linear")
    climbing = plan([Member(1, straight, (0.0, 0.0, 0.0)), Member(2, straight, (0.0, 2.0, 0.0))], present, origins,
                    relative=True)
    assert all(p.skip_s == pytest.approx(2.0, abs=0.011) for p in climbing)  # the top of the climb


def test_a_vehicle_silent_when_the_formation_ends_is_a_lost_link(tmp_path):
    """fly_formation: one vehicle of two stops answering as the trajectories end (its MAVLink
    handling turned off; a fleet at 4x real time): the hold asked of it gets no answer, and
    the outcome is a lost link naming it, with a warning, not a LinkTimeout out of the
    flight; the other vehicle is still asked to hold, and holds."""
    from groundstation.formation import Member, fly_formation, origins_from_homes, plan
    from groundstation.sitl import SitlFleet
    from groundstation.trajectory import waypoints

    climb = waypoints([0.0, 2.0, 3.0], [(0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, -1.0)], [0.0] * 3,
                      interpolation="linear")
    warnings: list[str] = []
    with SitlFleet(2, speed=4.0) as fleet:
        clients = {m.system_id: m.client for m in fleet}
        for c in clients.values():
            c.advance_until(lambda c=c: c.telemetry.home is not None, 10.0, "home")
        origins = origins_from_homes({s: c.telemetry.home for s, c in clients.items()}, 1)
        present = {s: (0.0, 0.0, 0.0) for s in clients}
        plans = plan([Member(s, climb) for s in clients], present, origins, relative=True)

        def deaf_at_the_end(t: float, total: float) -> None:
            if t >= total:
                fleet[1].server.handle = lambda link, msg: None  # system 2 hears nothing from now on

        outcome = fly_formation(clients, plans, tmp_path, on_progress=deaf_at_the_end, on_warning=warnings.append)
        held = clients[1].telemetry.mode
    assert outcome.reason == "link lost" and not outcome.completed and outcome.lost == [2]
    assert any("link lost to system 2 at the end" in w and "no answer to hold" in w for w in warnings), warnings
    assert held == clients[1].hold_mode, held


def test_slots_given_by_distance_keep_the_joins_apart():
    """--assign-slots nearest (CAPT's assignment: the least sum of squared distances): system 2
    spawned 3 m east of system 1 leads a line 2 m apart (``--fleet 2,1``). In the order of
    --fleet system 1 takes the slot 2 m east of system 2 and crosses it in the join, which
    the plan refuses; given by distance, system 2 moves 2 m east and system 1 takes its place,
    and the two stay 2 m apart throughout. With three vehicles in a column the assignment is
    the one of least cost among all six."""
    import itertools

    from groundstation.formation import FormationError, Member, assign_slots, check_plan, layout_offsets, plan
    from groundstation.trajectory import waypoints

    route = waypoints([0.0, 2.0, 3.0, 5.0], [(0, 0, 0), (0, 0, -1), (0, 0, -1), (1.5, 0, -1)], [0.0] * 4,
                      interpolation="linear")
    origins = {2: (0.0, 0.0, 0.0), 1: (0.0, -3.0, 0.0)}  # the leader's origin is the formation frame's
    present = {2: (0.0, 0.0, 0.0), 1: (0.0, 0.0, 0.0)}  # each on the ground at its home
    in_order = [Member(s, route, o) for s, o in zip([2, 1], layout_offsets(2, 2.0))]
    with pytest.raises(FormationError, match=r"come .* close in the join"):
        check_plan(plan(in_order, present, origins, relative=True), 1.0)
    given = assign_slots(in_order, present, origins, relative=True)
    assert [(m.system_id, m.offset_ned_m) for m in given] == [(2, (0.0, 2.0, 0.0)), (1, (0.0, 0.0, 0.0))]
    closest = check_plan(plan(given, present, origins, relative=True), 1.0)
    assert closest[0] == pytest.approx(2.0, abs=0.05)

    # a column of three to the south, the vehicles spawned along it out of order (system 3 between
    # 1 and 2, a metre aside): in the order of --fleet 2 and 3 would cross; given by distance,
    # the assignment of least cost of all six
    origins3 = {1: (0.0, 0.0, 0.0), 2: (-5.0, 0.0, 0.0), 3: (-2.5, 1.0, 0.0)}
    present3 = {s: (0.0, 0.0, 0.0) for s in origins3}
    offsets = layout_offsets(3, 2.5, "column")
    members = [Member(s, route, o) for s, o in zip([1, 2, 3], offsets)]

    def cost(ms: list[Member]) -> float:
        return sum((o[0] + 0.0 - origins3[m.system_id][0]) ** 2 + (o[1] - origins3[m.system_id][1]) ** 2
                   for m in ms for o in [m.offset_ned_m])

    costs = sorted(cost([Member(m.system_id, route, o) for m, o in zip(members, p)])
                   for p in itertools.permutations(offsets))
    assert costs[0] < costs[1]  # one best
    with pytest.raises(FormationError, match="systems 2 and 3 come"):
        check_plan(plan(members, present3, origins3, relative=True), 1.0)
    given3 = assign_slots(members, present3, origins3, relative=True)
    assert sorted(m.offset_ned_m for m in given3) == sorted(offsets)  # every slot taken once
    assert cost(given3) == pytest.approx(costs[0])
    check_plan(plan(given3, present3, origins3, relative=True), 1.0)
