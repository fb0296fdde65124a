"""Shared helpers of the closed-loop tests: documented figures and small scenarios."""

from __future__ import annotations

import json
import math
from pathlib import Path

from sim.reference import Axis, Const, Linear, Reference, steps
from sim.scenarios import Scenario

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def documented(name: str) -> dict:
    """The figures the results page documents, as ``quadfcu fly --json`` wrote them."""
    return json.loads((RESULTS / f"{name}.json").read_text())


def documented_ise(name: str, uncertainty: float, controller: str | None = None) -> dict[str, float]:
    """A documented case's ISE; of one ``controller`` where the file compares several."""
    for case in documented(name)["cases"]:
        if math.isclose(case["uncertainty"], uncertainty, abs_tol=1e-12) and controller in (None, case["controller"]):
            return case["ise"]
    raise KeyError(f"{name}: no documented case for uncertainty {uncertainty} (controller {controller})")


def verdict(
    result, expected_ise: dict[str, float], tolerance: float = 0.05, max_late_error_m: float | None = 0.1
) -> list[str]:
    """What is wrong with a flight, measured against its documented figures (empty: all good)."""
    problems = []
    m = result.metrics
    if not m["state_finite"]:
        problems.append("the state stopped being finite")
    for axis, want in expected_ise.items():
        got = m["ise"][axis]
        if not (abs(got - want) <= tolerance * want):
            problems.append(f"ISE {axis} = {got:.5f}, documented {want:.5f} (more than {tolerance:.0%} off)")
    late = m["max_position_error_after_settle_m"]
    if max_late_error_m is not None and not late < max_late_error_m:
        problems.append(f"position error after {m['settle_time_s']:.0f} s reached {late:.3f} m")
    return problems


def switching_scenario(duration_s: float = 5.0) -> Scenario:
    """A short flight that lifts off, steps in position and yaw: the mixer saturates and
    the attitude errors cross the nonsingular branch threshold."""
    return Scenario(
        name="switching",
        description="lift-off, position and yaw steps",
        duration_s=duration_s,
        reference=Reference(
            x=steps((0.0, 0.6), (2.0,)),
            y=steps((0.0, -0.4), (3.0,)),
            z=Axis((Const(0.0), Linear(0.3, 0.2)), (0.5,)),
            psi=steps((0.0, 0.8), (2.5,)),
        ),
        initial_position_m=(-0.1, 0.1, 0.0),
    )


def ground_then_climb(wait_s: float, duration_s: float) -> Scenario:
    """Armed on the ground for ``wait_s``, then a step to 1 m."""
    z = Axis((Const(0.0), Const(1.0)), (wait_s,)) if wait_s > 0 else Axis((Const(1.0),))
    return Scenario(
        name="ground-wait",
        description="armed on the ground, then a climb",
        duration_s=duration_s,
        reference=Reference(x=Axis((Const(0.0),)), y=Axis((Const(0.0),)), z=z, psi=Axis((Const(0.0),))),
    )
