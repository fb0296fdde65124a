"""The battery as the flight controller sees it: the pack's state (:mod:`sim.battery`, whose
array the compiled loop drains at the end of each commander slot), the level reported and
an injected wrong reading. SYS_STATUS and BATTERY_STATUS report it, and the commander acts
on its thresholds (``COM_LOW_BAT_ACT``). The model itself is in :mod:`sim.battery`.
"""

from __future__ import annotations

import numpy as np

from sim.battery import BAT, N_BAT, charge_left, drain

from ..control.params import ParamSet

_CONSUMED = int(BAT.CONSUMED_MAH)
_CURRENT = int(BAT.CURRENT_A)
_VOLTAGE = int(BAT.VOLTAGE_V)
_CAPACITY = int(BAT.CAPACITY_MAH)


class Battery:
    """The pack's state (``state``, layout :class:`sim.battery.BAT`: a fleet gives each
    vehicle a row of its own array) and the level it reports."""

    def __init__(self) -> None:
        self.state = np.zeros(N_BAT)
        self.state[_CAPACITY] = 5000.0
        #: a reported level in place of the true one (an injected "battery wrong" failure), 0..1
        self.reported_override: float | None = None

    def configure(self, params: ParamSet, weight_n: float, thrust_coeff_n_s2: float) -> None:
        """What the model reads: the pack's parameters, the vehicle's weight and its rotors' b."""
        cells = params["BAT1_N_CELLS"]
        self.state[BAT.CAPACITY_MAH : BAT.THRUST_COEFF + 1] = (
            params["BAT1_CAPACITY"], params["BAT_P_AVIONICS"], params["BAT_P_HOVER"],
            params["BAT1_R_INTERNAL"] * cells, cells, params["BAT1_V_EMPTY"], params["BAT1_V_CHARGED"],
            weight_n, thrust_coeff_n_s2)

    def update(self, rotor_speeds_rad_s: tuple[float, float, float, float], dt_s: float) -> None:
        """Draw ``dt_s`` of the rotors' power at these speeds (the compiled loop does so itself
        at the end of each slot)."""
        drain(self.state, *rotor_speeds_rad_s, dt_s)

    @property
    def consumed_mah(self) -> float:
        return self.state.item(_CONSUMED)

    @property
    def current_a(self) -> float:
        return self.state.item(_CURRENT)

    @property
    def voltage_v(self) -> float:
        return self.state.item(_VOLTAGE)

    @property
    def capacity_mah(self) -> float:
        return self.state.item(_CAPACITY)

    @property
    def state_of_charge(self) -> float:
        s = self.state  # (Python floats: numpy's scalars cost more than the arithmetic)
        return charge_left(s.item(_CONSUMED), s.item(_CAPACITY))

    @property
    def remaining(self) -> float:
        """The level reported (0..1): the state of charge, or an injected wrong level."""
        return self.state_of_charge if self.reported_override is None else self.reported_override


def hover_time_s(params: ParamSet, down_to: float) -> float:
    """The model's time (s) from full to the state of charge ``down_to`` at a steady hover
    (no internal resistance: ``dq/dt = P / OCV(s)``, integrated in closed form)."""
    power = params["BAT_P_HOVER"] + params["BAT_P_AVIONICS"]
    n, ve, vc = params["BAT1_N_CELLS"], params["BAT1_V_EMPTY"], params["BAT1_V_CHARGED"]
    charge_c = params["BAT1_CAPACITY"] * 3.6  # mAh -> coulombs
    energy_per_soc = n * (ve * (1.0 - down_to) + (vc - ve) * (1.0 - down_to ** 2) / 2.0)
    return charge_c * energy_per_soc / power


__all__ = ["Battery", "hover_time_s"]
