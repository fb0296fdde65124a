"""Scenarios as data: a reference plus the initial state, disturbance and uncertainty.

Names are shared by the vehicle side (``quadfcu fly``, ``quadfcu serve --scenario``)
and the ground side.

* ``paper-test1``: flight test 1, the square path. The paper gives no equations; here:
  a 1 m square at 1 m altitude, corners (0,0) -> (1,0) -> (1,1) -> (0,1) -> (0,0),
  each held 10 s (position steps), psi_d = 0, start at rest on the ground at the
  origin (eq 71), no disturbance, 50 s.
* ``paper-test2``: flight test 2, eqs 72-76 with eqs 77-78 as disturbance. The fourth
  x piece is printed ``-2.5 - 0.1 t``, which jumps from 1 m to -6 m at t = 35 s; the
  continuous ``4.5 - 0.1 t`` is used (``literal=True`` keeps the printed one). psi_d is
  0 for t <= 15 s (eq 75 leaves it undefined) and in rad (the paper writes m). The
  vehicle starts at rest on the ground at (-0.2, -0.2, 0) (eq 76). 60 s.
* ``hover``: take off from the origin to 1 m and hold it, 20 s.
* ``yaw``: take off to 1 m, then psi_d steps 0 -> 90 deg (t = 5 s) -> 180 deg (15 s)
  -> -170 deg (25 s, a 10 deg turn the short way), 35 s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from .disturbance import NONE, PAPER, Disturbance
from .errors import ConfigError
from .reference import Axis, Const, Cos, Exp, Linear, Reference, Sin, steps
from .vehicle import PAPER_VEHICLE, Vehicle

#: The paper's Table 3, proposed BSMC-ANFTSMC column (ISE over 0-60 s of flight test 2).
PAPER_TABLE3 = {"x": 0.0924, "y": 0.0187, "z": 0.0272, "psi": 0.0575}
#: Table 3 whole: ISE of flight test 2 for the proposed controller and the two the paper compares it with
PAPER_TABLE3_ALL = {
    "proposed": PAPER_TABLE3,
    "2-SMC": {"x": 0.3051, "y": 0.1127, "z": 3.2724, "psi": 0.2618},
    "GFTSMC": {"x": 0.1837, "y": 0.0941, "z": 0.1132, "psi": 0.2890},
}


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    reference: Reference
    initial_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_attitude_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    starts_landed: bool = True
    disturbance: Disturbance = NONE
    uncertainty: float = 0.0
    vehicle: Vehicle = PAPER_VEHICLE
    #: The paper's figures to print beside ours, where it has some.
    paper_ise: dict[str, float] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ConfigError(f"scenario.duration_s must be > 0, got {self.duration_s!r}")
        for name in ("initial_position_m", "initial_attitude_rad"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ConfigError(f"scenario.{name} must be three finite numbers, got {value!r}")
        if abs(self.initial_attitude_rad[0]) >= math.pi / 2 or abs(self.initial_attitude_rad[1]) >= math.pi / 2:
            raise ConfigError("scenario.initial_attitude_rad: roll and pitch must lie in (-90, 90) deg")
        if self.initial_position_m[2] < self.vehicle.ground_z_m:
            raise ConfigError("scenario.initial_position_m: the vehicle cannot start below the ground")
        self.vehicle.with_uncertainty(self.uncertainty)  # validates the fraction

    @property
    def plant_vehicle(self) -> Vehicle:
        """The airframe the plant flies: the nominal one with m and J scaled."""
        return self.vehicle.with_uncertainty(self.uncertainty)

    def replace(self, **changes: object) -> Scenario:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]


def paper_test1() -> Scenario:
    return Scenario(
        name="paper-test1",
        description="flight test 1: 1 m square at 1 m, corners held 10 s, no disturbance",
        duration_s=50.0,
        reference=Reference(
            x=steps((0.0, 1.0, 1.0, 0.0, 0.0), (10.0, 20.0, 30.0, 40.0)),
            y=steps((0.0, 0.0, 1.0, 1.0, 0.0), (10.0, 20.0, 30.0, 40.0)),
            z=Axis((Const(1.0),)),
            psi=Axis((Const(0.0),)),
        ),
    )


def paper_test2(literal: bool = False) -> Scenario:
    w = 2.0 * math.pi / 15.0
    x4 = Linear(-2.5, -0.1) if literal else Linear(4.5, -0.1)
    return Scenario(
        name="paper-test2",
        description="flight test 2: eqs 72-78, cyclic disturbance"
        + (" (x piece 4 as printed)" if literal else " (x piece 4 made continuous)"),
        duration_s=60.0,
        reference=Reference(
            x=Axis((Cos(0.25, w), Linear(-0.875, 0.075), Const(1.0), x4, Linear(-3.0015, 0.0667)),
                   (15.0, 25.0, 35.0, 45.0)),
            y=Axis((Sin(0.25, w), Const(0.0), Linear(-2.5, 0.1), Const(1.0)), (15.0, 25.0, 35.0)),
            z=Axis((Linear(0.4, 0.04), Const(1.0), Exp(-0.2, 9.0)), (15.0, 45.0)),
            psi=steps((0.0, 0.5, 0.0), (15.0, 35.0)),
        ),
        initial_position_m=(-0.2, -0.2, 0.0),
        disturbance=PAPER,
        paper_ise=dict(PAPER_TABLE3),
    )


def hover() -> Scenario:
    return Scenario(
        name="hover",
        description="take off to 1 m and hold it",
        duration_s=20.0,
        reference=Reference(
            x=Axis((Const(0.0),)), y=Axis((Const(0.0),)), z=Axis((Const(1.0),)), psi=Axis((Const(0.0),))
        ),
    )


def yaw() -> Scenario:
    d = math.radians
    return Scenario(
        name="yaw",
        description="hover at 1 m; yaw 0 -> 90 -> 180 -> -170 deg",
        duration_s=35.0,
        reference=Reference(
            x=Axis((Const(0.0),)),
            y=Axis((Const(0.0),)),
            z=Axis((Const(1.0),)),
            psi=steps((0.0, d(90.0), d(180.0), d(-170.0)), (5.0, 15.0, 25.0)),
        ),
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper-test1": paper_test1,
    "paper-test2": paper_test2,
    "hover": hover,
    "yaw": yaw,
}


def get(name: str) -> Scenario:
    """The scenario called ``name``; a clear error listing the known ones otherwise."""
    factory = SCENARIOS.get(name)
    if factory is None:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    return factory()
