"""Flying scenarios headless, lock-step: the Python face of the compiled closed loop."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from types import ModuleType

import numpy as np

from sim import metrics as metrics_mod
from sim.dynamics import initial_state
from sim.jit import plain
from sim.reference import tick_table
from sim.scenarios import Scenario
from sim.state import N_S

from ..control import closed_loop, controller
from ..control.controller import Status
from ..control.params import DEFAULTS, ParamSet

DT_S = closed_loop.DT_S


@dataclasses.dataclass
class FlightResult:
    scenario: Scenario
    params: ParamSet
    uncertainty: float
    log: np.ndarray  # rows laid out by closed_loop.L
    metrics: dict[str, object]
    status_seen: Status
    final_state: np.ndarray
    final_controller: np.ndarray

    @property
    def ise(self) -> dict[str, float]:
        return self.metrics["ise"]  # type: ignore[return-value]


def _kernels(compiled: bool) -> tuple[ModuleType, ModuleType, ModuleType]:
    if compiled:
        from sim import dynamics

        return closed_loop, controller, dynamics
    return plain("fcu.control.closed_loop"), plain("fcu.control.controller"), plain("sim.dynamics")


def prepare(scenario: Scenario, params: ParamSet, noise_seed: int = 0):
    """Plant state, vehicle and disturbance arrays and an armed controller state."""
    vehicle = scenario.plant_vehicle
    x = initial_state(
        position_m=scenario.initial_position_m,
        attitude_rad=scenario.initial_attitude_rad,
        noise_seed=noise_seed,
    )
    vp = vehicle.to_array()
    dp = scenario.disturbance.to_array()
    cp = params.to_array()
    cs = controller.new_state()
    return x, vp, dp, cp, cs


def fly_scenario(
    scenario: Scenario,
    params: ParamSet = DEFAULTS,
    *,
    setpoint_rate_hz: float | None = None,
    log_every: int = 1,
    compiled: bool = True,
    settle_s: float = 5.0,
    duration_s: float | None = None,
    noise_seed: int = 0,
) -> FlightResult:
    """Fly one scenario (its own uncertainty) and return the log and the metrics."""
    loop, ctl, dyn = _kernels(compiled)
    duration = scenario.duration_s if duration_s is None else duration_s
    refs = tick_table(scenario.reference, duration, DT_S, setpoint_rate_hz)
    x, vp, dp, cp, cs = prepare(scenario, params, noise_seed)
    sample = np.empty(N_S)
    dyn.sense(x, vp, sample)
    ctl.arm(cp, cs, sample, scenario.vehicle.ground_z_m, scenario.starts_landed)
    m = metrics_mod.new_metrics(settle_s)
    n_log = (len(refs) + log_every - 1) // log_every
    log = np.zeros((n_log, closed_loop.N_L))
    seen = np.zeros(1, dtype=np.int64)
    loop.fly(x, vp, dp, cp, cs, refs, DT_S, m, log, log_every, seen)
    return FlightResult(
        scenario=scenario,
        params=params,
        uncertainty=scenario.uncertainty,
        log=log,
        metrics=metrics_mod.summary(m),
        status_seen=Status(int(seen[0])),
        final_state=x,
        final_controller=cs,
    )


def fly_cases(
    scenario: Scenario, uncertainties: Sequence[float], params: ParamSet = DEFAULTS, **options
) -> list[FlightResult]:
    """One flight per uncertainty fraction (the +-30% cases of flight test 2)."""
    return [fly_scenario(scenario.replace(uncertainty=u), params, **options) for u in uncertainties]


@dataclasses.dataclass
class BatchResult:
    metrics: list[dict[str, object]]
    raw: np.ndarray
    final_states: np.ndarray
    status_seen: list[Status]  # per vehicle, every status bit its controller returned


def fly_batch(
    scenarios: Sequence[Scenario],
    params: ParamSet | Sequence[ParamSet] = DEFAULTS,
    *,
    setpoint_rate_hz: float | None = None,
    settle_s: float = 5.0,
    duration_s: float | None = None,
    compiled: bool = True,
    noise_seeds: Sequence[int] | None = None,
) -> BatchResult:
    """Fly many vehicles at once on all cores. They share the reference of the first
    scenario (and its duration); each keeps its own airframe, uncertainty, disturbance
    and parameters, and its sensor-noise seed (``noise_seeds``, else its place in the batch)."""
    loop = _kernels(compiled)[0]
    xs, vps, dps, cps, css, refs, ms, seen = prepare_batch(
        scenarios, params, setpoint_rate_hz=setpoint_rate_hz, settle_s=settle_s, duration_s=duration_s,
        compiled=compiled, noise_seeds=noise_seeds)
    loop.fly_batch(xs, vps, dps, cps, css, refs, DT_S, ms, seen)
    return BatchResult([metrics_mod.summary(m) for m in ms], ms, xs, [Status(int(v)) for v in seen[:, 0]])


def prepare_batch(
    scenarios: Sequence[Scenario],
    params: ParamSet | Sequence[ParamSet] = DEFAULTS,
    *,
    setpoint_rate_hz: float | None = None,
    settle_s: float = 5.0,
    duration_s: float | None = None,
    compiled: bool = True,
    noise_seeds: Sequence[int] | None = None,
) -> tuple[np.ndarray, ...]:
    """:func:`fly_batch`'s arrays, the batch kernel's arguments but ``dt``: the per-vehicle
    plant states, vehicle, disturbance and parameter arrays, the armed controller states,
    the shared reference table, the metrics and the status words."""
    if not scenarios:
        raise ValueError("fly_batch needs at least one scenario")
    _, ctl, dyn = _kernels(compiled)
    first = scenarios[0]
    duration = first.duration_s if duration_s is None else duration_s
    refs = tick_table(first.reference, duration, DT_S, setpoint_rate_hz)
    n = len(scenarios)
    param_list = [params] * n if isinstance(params, ParamSet) else list(params)
    if len(param_list) != n:
        raise ValueError("give one ParamSet, or one per scenario")
    seeds = list(range(n)) if noise_seeds is None else [int(v) for v in noise_seeds]
    if len(seeds) != n:
        raise ValueError("give one noise seed per scenario")
    parts = [prepare(s, p, noise_seed=k) for k, s, p in zip(seeds, scenarios, param_list)]
    xs, vps, dps, cps, css = (np.array([p[i] for p in parts]) for i in range(5))
    sample = np.empty(N_S)
    for i, s in enumerate(scenarios):
        dyn.sense(xs[i], vps[i], sample)
        ctl.arm(cps[i], css[i], sample, s.vehicle.ground_z_m, s.starts_landed)
    ms = np.array([metrics_mod.new_metrics(settle_s) for _ in range(n)])
    seen = np.zeros((n, 1), dtype=np.int64)
    return xs, vps, dps, cps, css, refs, ms, seen
