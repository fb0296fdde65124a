"""The metric tables both sides print: ``quadfcu fly`` (headless) and ``quadgcs`` (from a
recorded flight). A case is a label and a metrics dict as :func:`sim.metrics.summary` makes
it (a recorded flight reports rotor outputs as fractions, ``peak_rotor_output``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

AXES = ("x", "y", "z", "psi")
#: The commanded wrench's channels, as the chattering figures name them (U1 N, torques N m)
WRENCH = ("u1", "u_phi", "u_theta", "u_psi")


def case_label(uncertainty: float) -> str:
    """``nominal``, ``-30%``, ``+30%`` ..."""
    return "nominal" if uncertainty == 0.0 else f"{uncertainty:+.0%}"


def _rotor_rows(m: Mapping[str, Any]) -> list[tuple[str, Callable[[Mapping[str, Any]], str]]]:
    rows: list[tuple[str, Callable[[Mapping[str, Any]], str]]] = [
        ("time at rotor limit [s]", lambda m: f"{m['time_at_rotor_limit_s']:.2f}"),
    ]
    if "peak_rotor_speed_rad_s" in m:
        rows.append(("peak rotor speed [rad/s]", lambda m: f"{m['peak_rotor_speed_rad_s']:.0f}"))
    if "peak_rotor_output" in m:
        rows.append(("peak rotor output [0-1]", lambda m: f"{m['peak_rotor_output']:.3f}"))
    return rows


def tables(title: str, cases: Sequence[tuple[str, Mapping[str, Any]]], paper: Mapping[str, float] | None = None):
    """Two rich tables: the ISE per axis (beside the paper's where given), then the other metrics."""
    from rich.table import Table
    from rich.text import Text

    ise = Table(title=title)
    ise.add_column("axis")
    for label, _ in cases:
        ise.add_column(f"ours {label}", justify="right")
    if paper:
        ise.add_column("paper Table 3", justify="right")
    for axis in AXES:
        row = [axis] + [f"{m['ise'][axis]:.4f}" for _, m in cases]
        if paper:
            row.append(f"{paper[axis]:.4f}")
        ise.add_row(*row)
    other = Table(title="other metrics")
    other.add_column("metric")
    for label, _ in cases:
        other.add_column(label, justify="right")
    first = cases[0][1]
    rows: list[tuple[str, Callable[[Mapping[str, Any]], str]]] = [
        ("IAE x/y/z [m s]", lambda m: "/".join(f"{m['iae'][a]:.3f}" for a in ("x", "y", "z"))),
        ("IAE psi [rad s]", lambda m: f"{m['iae']['psi']:.3f}"),
        ("max tilt [deg]", lambda m: f"{math.degrees(m['max_tilt_rad']):.1f}"),
        *_rotor_rows(first),
        (f"max error after {first['settle_time_s']:.0f} s [m]",
         lambda m: f"{m['max_position_error_after_settle_m']:.3f}"),
    ]
    if "chattering" in first:  # the commanded wrench's total variation per second
        rows += [("chattering U1 [N/s]", lambda m: f"{m['chattering']['u1']:.2f}"),
                 ("chattering U_phi/U_theta/U_psi [N m/s]",
                  lambda m: "/".join(f"{m['chattering'][k]:.3f}" for k in WRENCH[1:]))]
    for name, fmt in rows:
        other.add_row(Text(name), *[fmt(m) for _, m in cases])  # plain text: "[m s]" is a unit, not markup
    return ise, other
