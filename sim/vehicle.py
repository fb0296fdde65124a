"""The airframe: the paper's Table 1 as a frozen, documented parameter set.

Frame and units: SI throughout. The world frame is north-west-up (z up, gravity along
-z, as in the paper); the body frame is forward-left-up. Rotor layout is the paper's
"+" configuration of eq 9:

    rotor 1  front  (+x_body)  spins counter-clockwise seen from above
    rotor 2  left   (+y_body)  spins clockwise
    rotor 3  rear   (-x_body)  spins counter-clockwise
    rotor 4  right  (-y_body)  spins clockwise

so that ``U_phi = b l (w2^2 - w4^2)``, ``U_theta = b l (w3^2 - w1^2)`` and
``U_psi = d (w2^2 + w4^2 - w1^2 - w3^2)``.

Table 1's values are stored rounded to float32 (relative change below 6e-8), so that
the controller's copy of the airframe, which travels as MAVLink float32 parameters, is
bit-identical to the plant's nominal airframe.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from .errors import ConfigError
from .units import f32


class VP(enum.IntEnum):
    """Layout of the plant's vehicle array (what the compiled plant reads)."""

    M = 0
    JX = 1
    JY = 2
    JZ = 3
    L = 4
    B = 5
    D = 6
    JR = 7
    G = 8
    W_MIN = 9
    W_MAX = 10
    TAU_MOTOR = 11
    NOISE_POS = 12
    NOISE_VEL = 13
    NOISE_ATT = 14
    NOISE_RATE = 15
    GROUND_Z = 16
    MOTOR_OK1 = 17  # 1: rotor 1 works; 0: it has failed (no thrust, no torque: it spins down)
    MOTOR_OK2 = 18
    MOTOR_OK3 = 19
    MOTOR_OK4 = 20
    GPS_FAULT = 21  # 0 none; 1 stuck: the horizontal position and velocity are GPS_X .. GPS_VY;
    #                 2 wrong: the horizontal position is off by GPS_X, GPS_Y (m)
    GPS_X = 22
    GPS_Y = 23
    GPS_VX = 24
    GPS_VY = 25


N_VP = len(VP)


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """A quadrotor airframe (SI units). Defaults: the paper's Table 1."""

    mass_kg: float = f32(0.5)
    jx_kg_m2: float = f32(0.00485)
    jy_kg_m2: float = f32(0.00485)
    jz_kg_m2: float = f32(0.00881)
    arm_m: float = f32(0.24)
    thrust_coeff_n_s2: float = f32(2.92e-6)
    drag_coeff_n_m_s2: float = f32(1.12e-7)
    rotor_inertia_kg_m2: float = f32(6e-5)
    gravity_m_s2: float = f32(9.81)
    #: Rotor speed limits. 0 and inf: the paper's unlimited rotors.
    omega_min_rad_s: float = 0.0
    omega_max_rad_s: float = math.inf
    #: First-order motor time constant; 0 means rotors follow their command at once.
    motor_tau_s: float = 0.0
    #: Standard deviations of the seeded sensor noise (0: the true state).
    noise_pos_m: float = 0.0
    noise_vel_m_s: float = 0.0
    noise_att_rad: float = 0.0
    noise_rate_rad_s: float = 0.0
    ground_z_m: float = 0.0

    def __post_init__(self) -> None:
        positive = (
            "mass_kg",
            "jx_kg_m2",
            "jy_kg_m2",
            "jz_kg_m2",
            "arm_m",
            "thrust_coeff_n_s2",
            "drag_coeff_n_m_s2",
            "gravity_m_s2",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"vehicle.{name} must be a finite number > 0, got {value!r}")
        non_negative = (
            "rotor_inertia_kg_m2",
            "omega_min_rad_s",
            "motor_tau_s",
            "noise_pos_m",
            "noise_vel_m_s",
            "noise_att_rad",
            "noise_rate_rad_s",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"vehicle.{name} must be a finite number >= 0, got {value!r}")
        if not (self.omega_max_rad_s > self.omega_min_rad_s):
            raise ConfigError(
                "vehicle.omega_max_rad_s must exceed vehicle.omega_min_rad_s, got "
                f"{self.omega_max_rad_s!r} <= {self.omega_min_rad_s!r}"
            )
        if self.omega_max_rad_s < self.hover_omega_rad_s:
            raise ConfigError(
                f"vehicle.omega_max_rad_s = {self.omega_max_rad_s:.1f} rad/s is below the hover "
                f"speed {self.hover_omega_rad_s:.1f} rad/s: this vehicle cannot fly"
            )
        if not math.isfinite(self.ground_z_m):
            raise ConfigError(f"vehicle.ground_z_m must be finite, got {self.ground_z_m!r}")

    @property
    def hover_omega_rad_s(self) -> float:
        """Rotor speed at which the four rotors carry the weight: sqrt(m g / (4 b))."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_s2))

    def with_uncertainty(self, fraction: float) -> Vehicle:
        """This airframe with m, J_x, J_y, J_z scaled by ``1 + fraction`` (the +-30% cases)."""
        if not (isinstance(fraction, (int, float)) and math.isfinite(fraction)):
            raise ConfigError(f"uncertainty must be a finite fraction, got {fraction!r}")
        if fraction <= -1.0:
            raise ConfigError(
                f"uncertainty {fraction:+.0%} is at or below -100%: mass and inertia would "
                "vanish or turn negative"
            )
        k = 1.0 + fraction
        return dataclasses.replace(
            self,
            mass_kg=self.mass_kg * k,
            jx_kg_m2=self.jx_kg_m2 * k,
            jy_kg_m2=self.jy_kg_m2 * k,
            jz_kg_m2=self.jz_kg_m2 * k,
        )

    def with_rotor_limits(self, max_over_hover: float, min_over_hover: float = 0.15) -> Vehicle:
        """This airframe with rotor limits given as multiples of the nominal hover speed."""
        hover = self.hover_omega_rad_s
        return dataclasses.replace(
            self,
            omega_min_rad_s=f32(min_over_hover * hover),
            omega_max_rad_s=f32(max_over_hover * hover),
        )

    def with_sensor_noise(self, scale: float) -> Vehicle:
        """This airframe with seeded sensor noise ``scale`` x (1 cm, 2 cm/s, 0.2 deg, 1 deg/s)
        standard deviations (position, velocity, attitude, rates); 0: the true state."""
        return dataclasses.replace(
            self,
            noise_pos_m=0.01 * scale,
            noise_vel_m_s=0.02 * scale,
            noise_att_rad=math.radians(0.2) * scale,
            noise_rate_rad_s=math.radians(1.0) * scale,
        )

    def to_array(self) -> np.ndarray:
        """The flat float64 array the compiled plant reads (layout :class:`VP`)."""
        a = np.empty(N_VP)
        a[VP.M] = self.mass_kg
        a[VP.JX] = self.jx_kg_m2
        a[VP.JY] = self.jy_kg_m2
        a[VP.JZ] = self.jz_kg_m2
        a[VP.L] = self.arm_m
        a[VP.B] = self.thrust_coeff_n_s2
        a[VP.D] = self.drag_coeff_n_m_s2
        a[VP.JR] = self.rotor_inertia_kg_m2
        a[VP.G] = self.gravity_m_s2
        a[VP.W_MIN] = self.omega_min_rad_s
        a[VP.W_MAX] = self.omega_max_rad_s
        a[VP.TAU_MOTOR] = self.motor_tau_s
        a[VP.NOISE_POS] = self.noise_pos_m
        a[VP.NOISE_VEL] = self.noise_vel_m_s
        a[VP.NOISE_ATT] = self.noise_att_rad
        a[VP.NOISE_RATE] = self.noise_rate_rad_s
        a[VP.GROUND_Z] = self.ground_z_m
        a[VP.MOTOR_OK1 : VP.MOTOR_OK4 + 1] = 1.0  # (failures are injected into the array, not the model)
        a[VP.GPS_FAULT : VP.GPS_VY + 1] = 0.0
        return a


#: The paper's Table 1, exactly the paper's model: no rotor limits, no motor lag.
PAPER_VEHICLE = Vehicle()
