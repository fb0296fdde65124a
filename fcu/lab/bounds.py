"""What no controller can beat: the least ISE a yaw step can cost, given the yaw torque the
four rotors can give while they carry the vehicle's weight (and, the same way, the least a
climb from rest can cost, given the rotors' most thrust: :func:`climb_ise_lower_bound`).

The yaw torque is the mixer's (eq 9): ``U_psi = d (w1^2 - w2^2 + w3^2 - w4^2)`` while
``b (w1^2 + w2^2 + w3^2 + w4^2) = m g`` holds the height. With each ``w_i^2`` between
``w_min^2`` and ``w_max^2`` the most is with one pair as slow as it may be and the other
carrying the rest: with ``T = m g / b`` and ``A = min(2 w_max^2, T - 2 w_min^2)`` (what the
fast pair can take), ``U_psi,max = d (2 A - T)``; without limits ``d m g / b``. Level and at
rest, ``J_z psi'' = U_psi`` (eq 4, no gyroscopic term), so ``|psi''| <= a = U_psi,max / J_z``.

For a step of ``theta`` from rest, ``psi(t) <= a t^2 / 2``, so the error is at least
``theta - a t^2 / 2`` until ``t* = sqrt(2 theta / a)`` and

    ISE >= integral_0^t* (theta - a t^2 / 2)^2 dt = (8 / 15) theta^2 sqrt(2 theta / a),

whatever the controller (:func:`step_ise_lower_bound`). It ignores the braking a real
manoeuvre needs; the time-optimal rest-to-rest manoeuvre (full torque, then full reverse
torque from half way) costs ``(23 / 30) theta^2 sqrt(theta / a)`` (:func:`bang_bang_step_ise`),
1.7 % more; the true optimum (Fuller's problem, with ever faster switching) lies between.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sim.vehicle import Vehicle


def max_yaw_torque_nm(vehicle: Vehicle) -> float:
    """The largest yaw torque (N m) the rotors give while carrying the weight (see above)."""
    b, d = vehicle.thrust_coeff_n_s2, vehicle.drag_coeff_n_m_s2
    total = vehicle.mass_kg * vehicle.gravity_m_s2 / b  # sum of w_i^2
    lo = vehicle.omega_min_rad_s ** 2
    hi = vehicle.omega_max_rad_s ** 2  # (a Vehicle's limits always let it hover: sim.vehicle checks)
    fast_pair = min(2 * hi, total - 2 * lo)
    return d * (2 * fast_pair - total)


def step_ise_lower_bound(step_rad: float, max_accel_rad_s2: float) -> float:
    """No controller's ISE for a step of ``step_rad`` from rest is below this."""
    theta = abs(step_rad)
    return 8.0 / 15.0 * theta ** 2 * math.sqrt(2.0 * theta / max_accel_rad_s2)


def bang_bang_step_ise(step_rad: float, max_accel_rad_s2: float) -> float:
    """The ISE of the time-optimal rest-to-rest step (full acceleration, then full braking)."""
    theta = abs(step_rad)
    return 23.0 / 30.0 * theta ** 2 * math.sqrt(theta / max_accel_rad_s2)


def yaw_ise_bounds(vehicle: Vehicle, steps_rad: Sequence[float]) -> tuple[float, float]:
    """(the lower bound, the time-optimal manoeuvre's ISE) of yaw steps, each from rest."""
    accel = max_yaw_torque_nm(vehicle) / vehicle.jz_kg_m2
    return (sum(step_ise_lower_bound(s, accel) for s in steps_rad),
            sum(bang_bang_step_ise(s, accel) for s in steps_rad))


def climb_ise_lower_bound(vehicle: Vehicle, climb_m: float) -> float:
    """No controller's z ISE for a climb of ``climb_m`` from rest is below this: the same
    bound as a yaw step's, with the most upward acceleration the rotors give,
    ``a = 4 b w_max^2 / m - g`` (all the thrust vertical); 0 for unlimited rotors. A
    reference that keeps rising (flight test 2's) only adds to it."""
    b = vehicle.thrust_coeff_n_s2
    accel = 4.0 * b * vehicle.omega_max_rad_s ** 2 / vehicle.mass_kg - vehicle.gravity_m_s2
    return 0.0 if math.isinf(accel) else step_ise_lower_bound(climb_m, accel)


__all__ = ["bang_bang_step_ise", "climb_ise_lower_bound", "max_yaw_torque_nm", "step_ise_lower_bound",
           "yaw_ise_bounds"]
