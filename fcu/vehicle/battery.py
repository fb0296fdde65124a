"""The battery: a stated model of the pack, drained by the rotors' power. Plain Python on
simulated time (``dt_s`` is handed in); SYS_STATUS and BATTERY_STATUS report it, and the
commander acts on its thresholds (``COM_LOW_BAT_ACT``).

The model (parameters as PX4 names them):

* ``BAT1_N_CELLS`` cells in series of ``BAT1_CAPACITY`` mAh;
* the open-circuit voltage of a cell is linear in the state of charge ``s`` (0..1) between
  ``BAT1_V_EMPTY`` and ``BAT1_V_CHARGED``: ``OCV(s) = n (V_empty + (V_charged - V_empty) s)``
  (the curve PX4's own estimator assumes), behind ``BAT1_R_INTERNAL`` ohm per cell;
* the electrical power is the rotors' by momentum theory, scaled from the stated hover power
  ``BAT_P_HOVER`` (W, the whole vehicle at its weight): each rotor of thrust ``T_i`` draws
  ``P_hover / 4 (T_i / (W / 4))^(3/2)``, plus ``BAT_P_AVIONICS`` (W) whenever the battery
  is connected;
* the current solves ``P = I (OCV - I R)``; the charge is counted (coulombs), and the
  state of charge reported is the charge left over the capacity.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from ..control.params import ParamSet


@dataclasses.dataclass
class Battery:
    """The pack's state: the charge drawn, and the last current and terminal voltage."""

    consumed_mah: float = 0.0
    current_a: float = 0.0
    voltage_v: float = 0.0
    capacity_mah: float = 5000.0
    #: a reported level in place of the true one (an injected "battery wrong" failure), 0..1
    reported_override: float | None = None
    _params: ParamSet | None = dataclasses.field(default=None, repr=False, compare=False)
    #: the parameters update() reads: capacity, avionics and hover power, pack resistance, cells, cell voltages
    _constants: tuple[float, ...] = dataclasses.field(default=(0.0,) * 7, repr=False, compare=False)

    def open_circuit_v(self, params: ParamSet) -> float:
        s = self.state_of_charge
        return params["BAT1_N_CELLS"] * (params["BAT1_V_EMPTY"]
                                         + (params["BAT1_V_CHARGED"] - params["BAT1_V_EMPTY"]) * s)

    @property
    def state_of_charge(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def remaining(self) -> float:
        """The level reported (0..1): the state of charge, or an injected wrong level."""
        return self.state_of_charge if self.reported_override is None else self.reported_override

    def update(self, rotor_thrusts_n: Sequence[float], weight_n: float, params: ParamSet, dt_s: float) -> None:
        """Draw ``dt_s`` of the power of rotors giving ``rotor_thrusts_n`` (N each)."""
        if self._params is not params:  # read once per parameter set, not every 10 ms
            self._params = params
            self._constants = (params["BAT1_CAPACITY"], params["BAT_P_AVIONICS"], params["BAT_P_HOVER"],
                               params["BAT1_R_INTERNAL"] * params["BAT1_N_CELLS"], params["BAT1_N_CELLS"],
                               params["BAT1_V_EMPTY"], params["BAT1_V_CHARGED"])
        capacity, p_avionics, p_hover, r, cells, v_empty, v_charged = self._constants
        self.capacity_mah = capacity
        share = weight_n / len(rotor_thrusts_n)
        per_rotor = p_hover / len(rotor_thrusts_n)
        power = p_avionics
        for t in rotor_thrusts_n:
            if t > 0.0:
                power += per_rotor * (t / share) ** 1.5
        # open_circuit_v, with the parameters read above
        ocv = cells * (v_empty + (v_charged - v_empty) * max(0.0, 1.0 - self.consumed_mah / capacity))
        disc = ocv * ocv - 4.0 * r * power
        if r <= 0.0:
            current = power / ocv if ocv > 0 else 0.0
        elif disc >= 0.0:
            current = (ocv - math.sqrt(disc)) / (2.0 * r)
        else:  # more than the pack can give: it gives its most (half the open-circuit voltage)
            current = ocv / (2.0 * r)
        self.current_a = current
        self.voltage_v = max(0.0, ocv - current * r)
        self.consumed_mah += current * dt_s / 3.6


def hover_time_s(params: ParamSet, down_to: float) -> float:
    """The model's time (s) from full to the state of charge ``down_to`` at a steady hover
    (no internal resistance: ``dq/dt = P / OCV(s)``, integrated in closed form)."""
    power = params["BAT_P_HOVER"] + params["BAT_P_AVIONICS"]
    n, ve, vc = params["BAT1_N_CELLS"], params["BAT1_V_EMPTY"], params["BAT1_V_CHARGED"]
    charge_c = params["BAT1_CAPACITY"] * 3.6  # mAh -> coulombs
    energy_per_soc = n * (ve * (1.0 - down_to) + (vc - ve) * (1.0 - down_to ** 2) / 2.0)
    return charge_c * energy_per_soc / power


__all__ = ["Battery", "hover_time_s"]
