"""The battery pack the rotors draw: its state and the model, in one array the compiled loop
books at the end of each commander slot (:func:`fcu.control.closed_loop.fly_target`).

The model (parameters as PX4 names them):

* ``BAT1_N_CELLS`` cells in series of ``BAT1_CAPACITY`` mAh;
* the open-circuit voltage of a cell is linear in the state of charge ``s`` (0..1) between
  ``BAT1_V_EMPTY`` and ``BAT1_V_CHARGED``: ``OCV(s) = n (V_empty + (V_charged - V_empty) s)``
  (the curve PX4's own estimator assumes), behind ``BAT1_R_INTERNAL`` ohm per cell;
* the electrical power is the rotors' by momentum theory, scaled from the stated hover power
  ``BAT_P_HOVER`` (W, the whole vehicle at its weight): each rotor of thrust ``T_i = b w_i^2``
  draws ``P_hover / 4 (T_i / (W / 4))^(3/2)``, plus ``BAT_P_AVIONICS`` (W) whenever the
  battery is connected;
* the current solves ``P = I (OCV - I R)``; the charge is counted (coulombs), and the
  state of charge reported is the charge left over the capacity.

:func:`drain` is ``@jitable``: the compiled loop compiles it in, a Python caller runs it as it is.
"""

from __future__ import annotations

import enum
import math

from .jit import jitable


class BAT(enum.IntEnum):
    """The battery array: the pack's state, then what the model reads (written when the
    parameters change: :meth:`fcu.vehicle.battery.Battery.configure`)."""

    CONSUMED_MAH = 0  # the charge drawn
    CURRENT_A = 1  # at the last booking
    VOLTAGE_V = 2  # the terminal voltage at the last booking
    CAPACITY_MAH = 3
    P_AVIONICS_W = 4
    P_HOVER_W = 5
    R_PACK_OHM = 6  # the cells' internal resistance in series
    CELLS = 7
    V_EMPTY = 8  # a cell's open-circuit voltage, empty and charged (V)
    V_CHARGED = 9
    WEIGHT_N = 10  # the vehicle's weight: the thrust of a hover
    THRUST_COEFF = 11  # b: a rotor's thrust over its speed squared (N s^2)


N_BAT = len(BAT)
_CONSUMED = int(BAT.CONSUMED_MAH)
_CURRENT = int(BAT.CURRENT_A)
_VOLTAGE = int(BAT.VOLTAGE_V)
_CAPACITY = int(BAT.CAPACITY_MAH)
_P_AVIONICS = int(BAT.P_AVIONICS_W)
_P_HOVER = int(BAT.P_HOVER_W)
_R_PACK = int(BAT.R_PACK_OHM)
_CELLS = int(BAT.CELLS)
_V_EMPTY = int(BAT.V_EMPTY)
_V_CHARGED = int(BAT.V_CHARGED)
_WEIGHT = int(BAT.WEIGHT_N)
_B = int(BAT.THRUST_COEFF)


@jitable
def _rotor_power_w(per_rotor_w: float, share_n: float, b: float, w: float) -> float:
    """One rotor's electrical power at speed ``w`` (rad/s): its share of the hover power
    scaled by (thrust over its share of the weight)^(3/2); none without thrust."""
    t = b * w * w
    if t > 0.0:
        return per_rotor_w * (t / share_n) ** 1.5
    return 0.0


@jitable
def charge_left(consumed_mah: float, capacity_mah: float) -> float:
    """The charge left over the capacity (0..1), of the charge drawn and the capacity."""
    return max(0.0, 1.0 - consumed_mah / capacity_mah)


@jitable
def state_of_charge(bat) -> float:
    """The pack's charge left over its capacity (0..1)."""
    return charge_left(bat[_CONSUMED], bat[_CAPACITY])


@jitable
def drain(bat, w1: float, w2: float, w3: float, w4: float, dt_s: float) -> None:
    """Draw ``dt_s`` of the power of the rotors at speeds ``w1``..``w4`` (rad/s) from the
    pack: its current, terminal voltage and charge drawn in ``bat`` (layout :class:`BAT`)."""
    r = bat[_R_PACK]
    share = bat[_WEIGHT] / 4
    per_rotor = bat[_P_HOVER] / 4
    b = bat[_B]
    power = bat[_P_AVIONICS]
    power += _rotor_power_w(per_rotor, share, b, w1)
    power += _rotor_power_w(per_rotor, share, b, w2)
    power += _rotor_power_w(per_rotor, share, b, w3)
    power += _rotor_power_w(per_rotor, share, b, w4)
    ocv = bat[_CELLS] * (bat[_V_EMPTY] + (bat[_V_CHARGED] - bat[_V_EMPTY]) * state_of_charge(bat))
    disc = ocv * ocv - 4.0 * r * power
    if r <= 0.0:
        current = power / ocv if ocv > 0 else 0.0
    elif disc >= 0.0:
        current = (ocv - math.sqrt(disc)) / (2.0 * r)
    else:  # more than the pack can give: it gives its most (half the open-circuit voltage)
        current = ocv / (2.0 * r)
    bat[_CURRENT] = current
    bat[_VOLTAGE] = max(0.0, ocv - current * r)
    bat[_CONSUMED] += current * dt_s / 3.6


__all__ = ["BAT", "N_BAT", "charge_left", "drain", "state_of_charge"]
