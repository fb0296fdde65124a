"""The battery: a simple pack whose current follows the thrust (SYS_STATUS and
BATTERY_STATUS report it). Plain Python on simulated time: ``dt_s`` is handed in."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass
class Battery:
    """A simple pack: 4S, 5 Ah; the current follows the thrust."""

    capacity_mah: float = 5000.0
    full_v: float = 16.8
    empty_v: float = 14.0
    consumed_mah: float = 0.0
    current_a: float = 0.0

    def update(self, thrust_over_weight: float, armed: bool, dt_s: float) -> None:
        self.current_a = (2.0 + 14.0 * max(thrust_over_weight, 0.0) ** 1.5) if armed else 0.3
        self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        return self.empty_v + (self.full_v - self.empty_v) * self.remaining
