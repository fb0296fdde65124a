"""PNG plots of one or more flights (the cases of one scenario overlaid).

A flight is given as a mapping from log column name (``T``, ``X``, ``REF_X`` ... as in
the flight log) to an array; angles in rad are shown in degrees.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

Flight = Mapping[str, np.ndarray]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return path


def _lines(ax, flights, labels, column, scale=1.0):
    for label, f in zip(labels, flights):
        ax.plot(f["T"], f[column] * scale, lw=1.1, label=label)


_DEG = float(np.degrees(1.0))


def _stacked(flights, labels, path, title, rows, dashed_label="reference") -> Path:
    """One panel per row ``(column, y label, scale, dashed column or None)``."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.25 * len(rows)), sharex=True, layout="constrained")
    for ax, (col, name, scale, dashed) in zip(axes, rows):
        _lines(ax, flights, labels, col, scale)
        if dashed is not None and dashed in flights[0]:
            ax.plot(flights[0]["T"], flights[0][dashed] * scale, "k--", lw=1.0, label=dashed_label)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return _finish(fig, path)


def plot_position(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    rows = [("X", "x [m]", 1.0, "REF_X"), ("Y", "y [m]", 1.0, "REF_Y"), ("Z", "z [m]", 1.0, "REF_Z"),
            ("PSI", "psi [deg]", _DEG, "REF_PSI")]
    return _stacked(flights, labels, path, "Position and heading tracking (world north-west-up)", rows)


def plot_attitude(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    rows = [("PHI", "phi [deg]", _DEG, "PHI_C"), ("THETA", "theta [deg]", _DEG, "THETA_C"),
            ("PSI", "psi [deg]", _DEG, "PSI_D")]
    title = "Attitude and its command (command filter output; psi_d unwrapped)"
    return _stacked(flights, labels, path, title, rows, dashed_label="command")


def plot_wrench(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    rows = [("U1_ACH", "U1 [N]", 1.0, None), ("U_PHI_ACH", "U_phi [N m]", 1.0, None),
            ("U_THETA_ACH", "U_theta [N m]", 1.0, None), ("U_PSI_ACH", "U_psi [N m]", 1.0, None)]
    return _stacked(flights, labels, path, "Thrust and torques delivered by the mixer", rows)


def plot_rotors(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    rows = [(f"W{i}", f"w{i} [rad/s]", 1.0, None) for i in range(1, 5)]
    return _stacked(flights, labels, path, "Rotor speeds (1 front, 2 left, 3 rear, 4 right)", rows)


def plot_outputs(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    rows = [(f"OUT{i}", f"out {i} [0-1]", 1.0, None) for i in range(1, 5)]
    return _stacked(flights, labels, path, "Rotor outputs as reported (1 front, 2 left, 3 rear, 4 right)", rows)


def plot_adaptive(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 3, figsize=(11, 7.5), sharex=True, layout="constrained")
    for r, axis in enumerate(("PHI", "THETA", "PSI")):
        for c in range(3):
            ax = axes[r, c]
            _lines(ax, flights, labels, f"A{c + 1}_{axis}")
            ax.set_title(f"a{c + 1}_hat ({axis.lower()})", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=7)
    for c in range(3):
        axes[-1, c].set_xlabel("t [s]")
    fig.suptitle("Adaptive gains (eq 52)")
    return _finish(fig, path)


def plot_path(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    plt = _plt()
    fig = plt.figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    for label, f in zip(labels, flights):
        ax.plot(f["X"], f["Y"], f["Z"], lw=1.1, label=label)
    f = flights[0]
    ax.plot(f["REF_X"], f["REF_Y"], f["REF_Z"], "k--", lw=1.0, label="reference")
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y west [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title("3D path")
    return _finish(fig, path)


def plot_errors(flights: Sequence[Flight], labels: Sequence[str], path: Path) -> Path:
    """The tracking errors (reference minus flown; psi wrapped), as the paper's Fig. 6 shows them."""
    rows = []
    for col, name, scale in (("X", "e_x [m]", 1.0), ("Y", "e_y [m]", 1.0), ("Z", "e_z [m]", 1.0),
                             ("PSI", "e_psi [deg]", _DEG)):
        rows.append((f"E_{col}", name, scale, None))
    errors = []
    for f in flights:
        e = dict(f)
        for col in ("X", "Y", "Z"):
            e[f"E_{col}"] = f[f"REF_{col}"] - f[col]
        e["E_PSI"] = (f["REF_PSI"] - f["PSI"] + np.pi) % (2.0 * np.pi) - np.pi
        errors.append(e)
    return _stacked(errors, labels, path, "Tracking errors (reference - flown)", rows)


PLOTS = {
    "position": plot_position,
    "errors": plot_errors,
    "attitude": plot_attitude,
    "thrust_torques": plot_wrench,
    "rotor_speeds": plot_rotors,
    "rotor_outputs": plot_outputs,
    "adaptive_gains": plot_adaptive,
    "path_3d": plot_path,
}

#: The columns each plot needs (a flight without them skips that plot).
NEEDS = {
    "position": ("X", "Y", "Z", "PSI"),
    "errors": ("X", "REF_X", "Y", "REF_Y", "Z", "REF_Z", "PSI", "REF_PSI"),
    "attitude": ("PHI", "THETA", "PSI"),
    "thrust_torques": ("U1_ACH",),
    "rotor_speeds": ("W1",),
    "rotor_outputs": ("OUT1",),
    "adaptive_gains": ("A1_PHI",),
    "path_3d": ("X", "REF_X"),
}


def plot_all(flights: Sequence[Flight], labels: Sequence[str], out_dir: Path, prefix: str) -> list[Path]:
    """Every plot of :data:`PLOTS` whose columns the flights have, into ``out_dir`` as
    ``<prefix>_<name>.png`` (a flight flown headless has them all; one recorded over
    MAVLink has position, attitude, rotor outputs and the path)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [fn(flights, labels, out_dir / f"{prefix}_{name}.png") for name, fn in PLOTS.items()
            if all(col in flights[0] for col in NEEDS[name])]
