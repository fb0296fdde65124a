"""Many simulated vehicles on one clock, flown by one compiled call per step.

Each :class:`~fcu.vehicle.simvehicle.SimVehicle` keeps its own commander, parameters,
battery and failures; only the arrays the compiled loop flies move into rows of the
fleet's arrays (:meth:`SimVehicle.bind`). At the start of each of its slots (10 ms, or
what the fleet's ``slot_ticks`` says) a vehicle's commander gives its target (Python, once
per vehicle), then :func:`fcu.control.closed_loop.fly_targets` flies the chunk for all of
them in one call, then each vehicle whose slot ended books it. A lock-step fleet flies
each vehicle exactly as it would alone: the same kernel, the same order of operations.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..control import closed_loop
from ..control.params import DEFAULTS, ParamSet
from . import simvehicle
from .simvehicle import DT_S, KERNEL_ARRAYS, Clock, SimVehicle


class VehicleFleet:
    """``vehicles`` stepped together (they must share the clock: all at the same tick).

    ``stagger``: the vehicles' grids are spread over the ticks of a slot (vehicle i's
    slots start i % slot_ticks ticks after the clock's), so that the per-vehicle work of a
    real-time fleet comes a little at a time rather than all at once, and a message waits
    at most a tick for its vehicle. Lock-step fleets leave every grid on the clock's (each
    vehicle then flies exactly as it would alone) and fly 10 ticks a call.

    ``slot_ticks``: the commanders' period, 10 (100 Hz, as one vehicle's) or a multiple of
    10 (20: 50 Hz, PX4's position-control rate), for fleets too large for 100 Hz; the
    streams keep their 10 ms grid (:class:`fcu.mavlink.fleet.FleetServer`).
    """

    def __init__(self, vehicles: Sequence[SimVehicle], stagger: bool = False, slot_ticks: int = 10) -> None:
        if not vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        if slot_ticks < 10 or slot_ticks % 10:
            raise ValueError(f"slot_ticks {slot_ticks}: the commander's slot is a whole number of 10 ms")
        ticks = {v.ticks for v in vehicles}
        if len(ticks) != 1:
            raise ValueError(f"the vehicles of a fleet share one clock; they are at ticks {sorted(ticks)}")
        self.vehicles = list(vehicles)
        self.clock = Clock(ticks.pop())  # every vehicle's from here on
        self.slot_ticks = slot_ticks
        for i, vehicle in enumerate(self.vehicles):
            vehicle.slot_ticks = slot_ticks
            if stagger:
                vehicle.phase_ticks = i % slot_ticks
        #: the vehicles whose commander slots start at each tick of the clock's slot (tick % slot_ticks)
        self.starting: list[list[SimVehicle]] = [[] for _ in range(slot_ticks)]
        for vehicle in self.vehicles:
            self.starting[vehicle.phase_ticks % slot_ticks].append(vehicle)
        # the ticks where some vehicle's commander slot or 10 ms stream slot ends, and from
        # each tick of the slot the ticks to the next of them
        ends = {(v.phase_ticks + j) % slot_ticks for v in self.vehicles for j in range(0, slot_ticks, 10)}
        self._run = [min((p - k - 1) % slot_ticks + 1 for p in ends) for k in range(slot_ticks)]
        first = self.vehicles[0].kernel_arrays()
        # one C-contiguous array per kernel argument, a row per vehicle
        self._arrays = {name: np.empty((len(self.vehicles), *a.shape), dtype=a.dtype) for name, a in first.items()}
        for i, vehicle in enumerate(self.vehicles):
            vehicle.bind({name: arrays[i] for name, arrays in self._arrays.items()}, self.clock)
        self._args = [self._arrays[name] for name in KERNEL_ARRAYS]
        #: per vehicle, how long the compiled loop drains its battery at the end of a chunk (-1: none)
        self._books = np.full(len(self.vehicles), -1.0)
        row = {id(vehicle): i for i, vehicle in enumerate(self.vehicles)}
        self._starting_rows = [[row[id(v)] for v in starting] for starting in self.starting]

    def __len__(self) -> int:
        return len(self.vehicles)

    @property
    def ticks(self) -> int:
        return self.clock.ticks

    @property
    def t_s(self) -> float:
        return self.clock.t_s

    def ticks_to_slot_end(self) -> int:
        """Ticks from now to the next tick where some vehicle's 10 ms slot ends."""
        return self._run[self.ticks % self.slot_ticks]

    def advance(self, seconds: float) -> None:
        """Fly every vehicle ``seconds`` of simulated time (whole 1 ms ticks), each
        commander updating on its vehicle's 10 ms grid and at the next tick after a poke."""
        n_total = int(round(seconds / DT_S))
        xs, vps, dps, cps, css, shs, targets, lims, refs, last_vs, statuses, bats = self._args
        books = self._books
        clock = self.clock
        while n_total > 0:
            k = clock.ticks % self.slot_ticks
            n = min(n_total, self._run[k])  # chunks end where some vehicle's slot does
            starting = self.starting[k]
            for vehicle in starting:
                vehicle.before_ticks()
            poked = clock.poked
            if poked:  # the others only when poked (a setpoint, a command arrived)
                for vehicle in poked:
                    if vehicle.poked:  # (not if its slot began here)
                        vehicle.before_ticks()
                poked.clear()
            ending = (clock.ticks + n) % self.slot_ticks  # the vehicles whose slots end where the next begin
            rows = self._starting_rows[ending]
            for vehicle, i in zip(self.starting[ending], rows):
                books[i] = vehicle.booking_s(n)
            closed_loop.fly_targets(xs, vps, dps, cps, css, shs, targets, lims, clock.ticks * DT_S, DT_S, n, refs,
                                    last_vs, statuses, bats, books)
            for i in rows:
                books[i] = -1.0
            clock.ticks += n
            for vehicle in self.starting[ending]:
                vehicle.after_ticks()
            n_total -= n


def warm_up(params: ParamSet = DEFAULTS) -> None:
    """:func:`fcu.vehicle.simvehicle.warm_up`, and the fleet's kernel on a scratch fleet."""
    simvehicle.warm_up(params)
    VehicleFleet([SimVehicle(params=params)]).advance(10 * DT_S)
