"""Disturbance models, as data the compiled plant reads.

All disturbances act as accelerations (m/s^2 and rad/s^2), added to the accelerations
of eq 12, not divided by m or J (the units of eqs 77-78 say so). Frame: world
north-west-up for the translational terms, the Euler-angle axes for the rotational ones.

Models:

* ``none``:  nothing.
* ``paper``: eqs 77-78, ``D_phi = D_theta = D_psi = 1.5 cos(pi t)`` rad/s^2 and
  ``D_x = D_y = D_z = 0.01 cos(pi t)`` m/s^2.
* ``wind``:  a constant wind velocity; the air pushes the vehicle through a linear drag
  ``a = k (v_wind - v)`` (k in 1/s, drag force over mass).
* ``gusts``: the wind plus seeded random gusts, a sum of sinusoids per axis whose
  frequencies span 0.05-2 Hz with amplitudes falling as 1/f (a von-Karman-like spectrum,
  deterministic for a given seed).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from .errors import ConfigError

N_GUST = 6  # sinusoids per axis


class DP(enum.IntEnum):
    """Layout of the disturbance array."""

    PAPER_ON = 0
    PAPER_TRANS = 1
    PAPER_ROT = 2
    PAPER_OMEGA = 3
    WIND_X = 4
    WIND_Y = 5
    WIND_Z = 6
    DRAG = 7
    GUST_ON = 8
    GUST0 = 9  # then N_GUST * 3 axes * (amplitude m/s, omega rad/s, phase rad)


N_DP = int(DP.GUST0) + N_GUST * 3 * 3

KINDS = ("none", "paper", "wind", "gusts")


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """One disturbance model with its parameters (see the module text)."""

    kind: str = "none"
    paper_trans_m_s2: float = 0.01
    paper_rot_rad_s2: float = 1.5
    paper_omega_rad_s: float = math.pi
    wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_per_s: float = 0.25
    gust_rms_m_s: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(
                f"disturbance.kind must be one of {', '.join(KINDS)}; got {self.kind!r}"
            )
        for name in ("paper_trans_m_s2", "paper_rot_rad_s2", "paper_omega_rad_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"disturbance.{name} must be finite")
        if len(self.wind_m_s) != 3 or not all(math.isfinite(w) for w in self.wind_m_s):
            raise ConfigError(f"disturbance.wind_m_s must be three finite numbers, got {self.wind_m_s!r}")
        if not (math.isfinite(self.drag_per_s) and self.drag_per_s >= 0.0):
            raise ConfigError(f"disturbance.drag_per_s must be >= 0, got {self.drag_per_s!r}")
        if not (math.isfinite(self.gust_rms_m_s) and self.gust_rms_m_s >= 0.0):
            raise ConfigError(f"disturbance.gust_rms_m_s must be >= 0, got {self.gust_rms_m_s!r}")

    def to_array(self) -> np.ndarray:
        """The flat float64 array the compiled plant reads (layout :class:`DP`)."""
        a = np.zeros(N_DP)
        if self.kind == "paper":
            a[DP.PAPER_ON] = 1.0
            a[DP.PAPER_TRANS] = self.paper_trans_m_s2
            a[DP.PAPER_ROT] = self.paper_rot_rad_s2
            a[DP.PAPER_OMEGA] = self.paper_omega_rad_s
        if self.kind in ("wind", "gusts"):
            a[DP.WIND_X : DP.WIND_Z + 1] = self.wind_m_s
            a[DP.DRAG] = self.drag_per_s
        if self.kind == "gusts":
            a[DP.GUST_ON] = 1.0
            rng = np.random.default_rng(self.seed)
            freqs_hz = np.geomspace(0.05, 2.0, N_GUST)
            weights = 1.0 / freqs_hz
            # amplitude of sum of sines with random phases: rms = sqrt(sum a^2 / 2)
            amps = weights * (self.gust_rms_m_s * math.sqrt(2.0) / np.sqrt(np.sum(weights**2)))
            base = int(DP.GUST0)
            for axis in range(3):
                jitter = rng.uniform(0.8, 1.25, N_GUST)
                phases = rng.uniform(0.0, 2.0 * math.pi, N_GUST)
                scale = 0.5 if axis == 2 else 1.0  # vertical gusts are weaker
                for k in range(N_GUST):
                    i = base + 3 * (axis * N_GUST + k)
                    a[i] = amps[k] * scale
                    a[i + 1] = 2.0 * math.pi * freqs_hz[k] * jitter[k]
                    a[i + 2] = phases[k]
        return a


NONE = Disturbance()
PAPER = Disturbance(kind="paper")
