"""References as data: piecewise-analytic position and yaw profiles with exact derivatives.

A reference is sampled into rows laid out by :class:`sim.state.R` (world
north-west-up: position m, velocity m/s, acceleration m/s^2, yaw rad and its
derivatives). Piece ``i`` of an axis holds for ``t_(i-1) < t <= t_i`` (the paper's
convention in eqs 72-75); the first piece also holds at t = 0.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from .state import N_R, R


@dataclasses.dataclass(frozen=True)
class Const:
    value: float

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(t)
        return z + self.value, z, z


@dataclasses.dataclass(frozen=True)
class Linear:
    """``c0 + c1 t``."""

    c0: float
    c1: float

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros_like(t)
        return self.c0 + self.c1 * t, z + self.c1, z


@dataclasses.dataclass(frozen=True)
class Cos:
    """``amplitude cos(omega t)``."""

    amplitude: float
    omega: float

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, w = self.amplitude, self.omega
        return a * np.cos(w * t), -a * w * np.sin(w * t), -a * w * w * np.cos(w * t)


@dataclasses.dataclass(frozen=True)
class Sin:
    """``amplitude sin(omega t)``."""

    amplitude: float
    omega: float

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, w = self.amplitude, self.omega
        return a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t)


@dataclasses.dataclass(frozen=True)
class Exp:
    """``exp(rate t + offset)``."""

    rate: float
    offset: float

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = np.exp(self.rate * t + self.offset)
        return v, self.rate * v, self.rate * self.rate * v


Piece = Const | Linear | Cos | Sin | Exp


@dataclasses.dataclass(frozen=True)
class Axis:
    """A piecewise profile: ``pieces[i]`` holds up to ``ends[i]`` (the last one forever)."""

    pieces: tuple[Piece, ...]
    ends: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.ends) != len(self.pieces) - 1:
            raise ValueError("an axis needs one end time fewer than pieces")
        if any(b <= a for a, b in zip(self.ends, self.ends[1:])):
            raise ValueError("piece end times must increase")

    def eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        index = np.searchsorted(np.asarray(self.ends, dtype=float), t, side="left")
        p = np.empty_like(t)
        v = np.empty_like(t)
        a = np.empty_like(t)
        for i, piece in enumerate(self.pieces):
            mask = index == i
            if np.any(mask):
                p[mask], v[mask], a[mask] = piece.eval(t[mask])
        return p, v, a


def steps(values: Sequence[float], ends: Sequence[float]) -> Axis:
    """A staircase: ``values[i]`` held up to ``ends[i]``."""
    return Axis(tuple(Const(float(v)) for v in values), tuple(float(e) for e in ends))


@dataclasses.dataclass(frozen=True)
class Reference:
    """Position x, y, z and yaw profiles (world north-west-up, m and rad)."""

    x: Axis
    y: Axis
    z: Axis
    psi: Axis

    def sample(self, t: np.ndarray) -> np.ndarray:
        """Rows (layout R) at times ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        out = np.empty((t.size, N_R))
        for axis, (ip, iv, ia) in (
            (self.x, (R.X, R.VX, R.AX)),
            (self.y, (R.Y, R.VY, R.AY)),
            (self.z, (R.Z, R.VZ, R.AZ)),
            (self.psi, (R.PSI, R.DPSI, R.DDPSI)),
        ):
            out[:, ip], out[:, iv], out[:, ia] = axis.eval(t)
        return out


def hold_first_order(rows: np.ndarray, t_rows: np.ndarray, t: np.ndarray) -> np.ndarray:
    """What a controller holds between setpoints: row i (``R`` layout, any frame), sent at
    ``t_rows[i]`` (increasing), is extrapolated to each ``t`` until the next one with its own
    velocity and acceleration feed-forward (``p + v dt + a dt^2 / 2``, ``v + a dt``, ``a``),
    yaw likewise with its rates. Before the first row, the first row as it is."""
    t_rows = np.asarray(t_rows, dtype=float)
    index = np.clip(np.searchsorted(t_rows, t + 1e-9, side="right") - 1, 0, len(rows) - 1)
    base = rows[index]
    dt = np.maximum(t - t_rows[index], 0.0)
    out = base.copy()
    for ip, iv, ia in HELD_AXES:
        out[:, ip], out[:, iv] = extrapolate(base[:, ip], base[:, iv], base[:, ia], dt)
    return out


#: (value, rate, acceleration) columns of an R row that a hold extrapolates: x, y, z, psi.
HELD_AXES = ((R.X, R.VX, R.AX), (R.Y, R.VY, R.AY), (R.Z, R.VZ, R.AZ), (R.PSI, R.DPSI, R.DDPSI))


def extrapolate(p, v, a, dt):
    """First order from a setpoint ``dt`` later: ``(p + v dt + a dt^2 / 2, v + a dt)``, for
    floats or arrays alike."""
    return p + v * dt + 0.5 * a * dt * dt, v + a * dt


def tick_table(
    reference: Reference, duration_s: float, dt_s: float, setpoint_rate_hz: float | None = None
) -> np.ndarray:
    """The reference row for every control tick k (t = k dt) of a flight.

    With ``setpoint_rate_hz`` the reference is sampled as a ground station streaming
    setpoints at that rate would send it, and held to first order between samples.
    """
    n = int(round(duration_s / dt_s))
    t = np.arange(n) * dt_s
    if setpoint_rate_hz is None:
        return reference.sample(t)
    if not (math.isfinite(setpoint_rate_hz) and setpoint_rate_hz > 0.0):
        raise ValueError(f"setpoint rate must be > 0 Hz, got {setpoint_rate_hz!r}")
    period = 1.0 / setpoint_rate_hz
    n_samples = int(math.floor(duration_s / period + 1e-9)) + 1
    t_sample = np.arange(n_samples) * period
    return hold_first_order(reference.sample(t_sample), t_sample, t)
