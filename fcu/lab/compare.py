"""The comparison: every controller of the table flown on the same scenario, uncertainty
cases and disturbance, side by side (``quadfcu compare``). Each flight is the same lock-step
flight ``quadfcu fly`` makes, its parameters the same but for ``CTL_TYPE``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from sim.report import WRENCH
from sim.scenarios import Scenario

from ..control.controller import Status
from ..control.params import ParamSet
from .flight import FlightResult, fly_cases


@dataclasses.dataclass(frozen=True)
class Flown:
    controller: str
    result: FlightResult


def compare(scenario: Scenario, controllers: Sequence[str], cases: Sequence[float],
            params_for: Callable[[str], ParamSet], *, log_every: int = 10, setpoint_rate_hz: float | None = None,
            duration_s: float | None = None, noise_seed: int = 0) -> list[Flown]:
    """Every controller on every uncertainty case, in that order (every flight with sensor-noise
    seed ``noise_seed``)."""
    return [Flown(name, result) for name in controllers
            for result in fly_cases(scenario, cases, params_for(name), log_every=log_every,
                                    setpoint_rate_hz=setpoint_rate_hz, duration_s=duration_s,
                                    noise_seed=noise_seed)]


def tables(title: str, flown: Sequence[Flown], paper: dict[str, dict[str, float]] | None):
    """Two rich tables: the ISE per axis by controller and case, the paper's Table 3 rows
    under them where it has them; then the chattering, the largest tilt and the failsafe."""
    from rich.table import Table

    from sim.report import AXES, case_label

    ise = Table(title=title)
    other = Table(title="chattering (the commanded wrench's total variation per second), tilt, failsafe")
    for t in (ise, other):
        t.add_column("controller")
        t.add_column("case")
    for a in AXES:
        ise.add_column(a, justify="right")
    for column in ("U1 [N/s]", "U_phi/U_theta/U_psi [N m/s]", "max tilt [deg]", "failsafe"):
        other.add_column(column, justify="right")
    for f in flown:
        m = f.result.metrics
        c = m["chattering"]
        label = case_label(f.result.uncertainty)
        ise.add_row(f.controller, label, *(f"{m['ise'][a]:.4f}" for a in AXES))
        torques = "/".join(f"{c[k]:.3f}" for k in WRENCH[1:])
        other.add_row(f.controller, label, f"{c['u1']:.2f}", torques, f"{math.degrees(m['max_tilt_rad']):.1f}",
                      "yes" if Status.FAILSAFE in f.result.status_seen else "no")
    for name, figures in (paper or {}).items():
        ise.add_row(f"paper {name}", "Table 3", *(f"{figures[a]:.4f}" for a in AXES))
    return ise, other


__all__ = ["Flown", "compare", "tables"]
