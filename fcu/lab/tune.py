"""The tuner (``quadfcu tune CONTROLLER SCENARIO``): the paper's method, a controller's gains
searched by ant colony optimisation for continuous domains (ACO_R; differential evolution
as the second optimiser) on the paper's cost, ISE plus the maximum overshoot, over the
uncertainty cases of the scenario with its disturbance.

The paper gives neither the weights of its cost nor which gains it searched, so both are
declared here:

* a candidate's cost is ``sum over x, y, z, psi of w_a max over the cases of (ISE_a +
  OS_a)`` (ISE in m^2 s or rad^2 s, the overshoot in m or rad:
  :func:`sim.metrics.summary`'s ``overshoot``): per axis its worst case, as a robust design
  must hold in every case (a sum over the cases let the tuner buy the nominal case with the
  -30 % one). The axis weights ``w_a`` are Table 3's x figure over its figure for the axis
  (x 1, y 4.94, z 3.40, psi 1.61), so that each axis counts alike where the paper's
  controller stands; with equal weights the x axis, whose ISE is the largest, buys its
  gains with z and psi;
* constraints count: a flight that enters the failsafe, tilts beyond ``tilt_max_rad``
  (50 deg), stops being finite, ends more than ``diverged_m`` (5 m) from its reference or
  holds a rotor at a limit for more than ``saturated_max_s`` (3 s) is infeasible, and so is
  one of the same cases flown again with sensor noise (``noise``: those flights count as
  constraints only); so is a noise-free flight whose commanded wrench chatters beyond
  ``chatter_max`` (total variation per second of U1 and of each torque); an infeasible
  candidate costs twice :data:`PENALTY` plus its flights' costs (capped), so that every
  feasible candidate ranks before every infeasible one;
* requirements (``require``, none by default; ``--require paper`` for the shipped
  presets): an ISE per axis that no noise-free case may exceed, a specification the search
  must meet before it minimises the cost (a candidate that flies but misses one costs
  :data:`PENALTY` more), as hard requirements are in optimisation-based control design.
  The cost reported is the paper's alone;
* the rotors are limited (1.8x hover unless told), as a real airframe's are;
* each controller's search space (:data:`SPACES`) ties the gains of x to y and of roll to
  pitch, as Table 2 does, and searches each gain as its logarithm within a box around its
  declared value (integral gains, which may be 0, linearly).

A generation is flown at once, all its candidates and cases through the batch kernel
(``evaluate`` replaces it, e.g. by the campaign engine's workers); a seed makes a run
repeatable.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sim.report import AXES, WRENCH
from sim.scenarios import PAPER_TABLE3, Scenario

from ..control.controller import CONTROLLERS, Status
from ..control.params import SPEC_BY_NAME, ParamSet
from . import optimise
from .flight import fly_batch

#: Added to the cost of a candidate any of whose flights broke a constraint
PENALTY = 1e4
#: ACO_R's first archive is drawn about the starting gains, this fraction of each searched
#: coordinate's range (a log range for most) its standard deviation
START_SPREAD = 0.1
#: The cost's axis weights: Table 3's x over Table 3's axis (each axis alike at the paper's figures)
AXIS_WEIGHTS = tuple(round(PAPER_TABLE3["x"] / PAPER_TABLE3[a], 4) for a in AXES)
#: ``--require paper``: Table 3's column for the proposed controller, psi at 0.070 (two 0.5 rad
#: yaw steps cost at least about 0.058 at hover thrust: :mod:`fcu.lab.bounds`), the
#: specification the issue of the comparison sets the proposed controller's tuned preset
PAPER_REQUIREMENT = (("x", PAPER_TABLE3["x"]), ("y", PAPER_TABLE3["y"]), ("z", PAPER_TABLE3["z"]), ("psi", 0.070))
#: A candidate's standing: it meets everything; it flies but misses a requirement; it broke a constraint
FEASIBLE, MISSES, INFEASIBLE = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class Gain:
    """One searched coordinate: the parameters set to its value (tied), its bounds, and
    whether it is searched as its logarithm."""

    names: tuple[str, ...]
    lower: float
    upper: float
    log: bool = True

    @property
    def label(self) -> str:
        return "=".join(self.names)


def _tied(fmt: str, keys: Sequence[str], lower: float, upper: float, log: bool = True) -> Gain:
    return Gain(tuple(fmt.format(k) for k in keys), lower, upper, log)


def _law_space(prefix: str, fields: Sequence[tuple[str, float, float, bool]]) -> tuple[Gain, ...]:
    return tuple(Gain((f"{prefix}_{group}_{field}",), lo, hi, log)
                 for group in ("XY", "Z", "RP", "YAW") for field, lo, hi, log in fields)


#: What the tuner searches for every controller: the shared parts' settings (the
#: hover-thrust estimator of eq 66, which all six use)
SHARED_SPACE = (Gain(("HTE_WN",), 0.0, 100.0, log=False),)

#: What the tuner searches, per controller (each with :data:`SHARED_SPACE` after its own)
SPACES: dict[str, tuple[Gain, ...]] = {
    "anftsmc": (
        *(_tied("POS_{}_" + g, "XY", lo, hi) for g, lo, hi in (("K1", 0.5, 60.0), ("K2", 0.01, 60.0),
                                                                ("XI", 0.1, 60.0))),
        *(Gain((f"POS_Z_{g}",), lo, hi) for g, lo, hi in (("K1", 0.5, 60.0), ("K2", 0.01, 60.0), ("XI", 0.1, 60.0))),
        Gain(("POS_Z_KI",), 0.0, 50.0, log=False), Gain(("POS_EPS",), 0.01, 10.0),
        *(_tied("ATT_{}_" + g, "RP", lo, hi) for g, lo, hi in (("ALPHA", 1.0, 200.0), ("BETA", 0.1, 200.0),
                                                                ("NU", 0.3, 200.0))),
        *(Gain((f"ATT_Y_{g}",), lo, hi) for g, lo, hi in (("ALPHA", 1.0, 200.0), ("BETA", 0.1, 200.0),
                                                          ("NU", 0.3, 200.0))),
        Gain(("ATT_Y_GAM1",), 0.01, 100.0), Gain(("ATT_Y_A1_MAX",), 1.0, 1000.0), Gain(("ATT_Y_RHO",), 0.001, 1.0),
    ),
    "px4": (
        Gain(("MPC_XY_P",), 0.2, 8.0), Gain(("MPC_Z_P",), 0.2, 8.0),
        Gain(("MPC_XY_VEL_P_ACC",), 0.3, 15.0), Gain(("MPC_XY_VEL_I_ACC",), 0.02, 15.0),
        Gain(("MPC_XY_VEL_D_ACC",), 0.005, 1.5),
        Gain(("MPC_Z_VEL_P_ACC",), 0.3, 25.0), Gain(("MPC_Z_VEL_I_ACC",), 0.05, 25.0),
        _tied("MC_{}_P", ("ROLL", "PITCH"), 1.0, 20.0), _tied("MC_{}RATE_P", ("ROLL", "PITCH"), 2.0, 450.0),
        _tied("MC_{}RATE_I", ("ROLL", "PITCH"), 0.5, 450.0),
        Gain(("MC_YAW_P",), 0.5, 20.0), Gain(("MC_YAWRATE_P",), 1.0, 450.0), Gain(("MC_YAWRATE_I",), 0.2, 450.0),
    ),
    "bs": _law_space("BS", (("C1", 0.3, 150.0, True), ("C2", 0.3, 150.0, True), ("LAM", 0.0, 100.0, False))),
    "ismc": _law_space("ISM", (("LAM", 0.3, 100.0, True), ("ETA", 0.1, 300.0, True), ("K", 0.01, 300.0, True),
                               ("PHI", 0.01, 20.0, True))),
    "2smc": _law_space("SM2", (("C", 0.3, 150.0, True), ("LAM", 0.3, 300.0, True), ("K1", 0.3, 500.0, True),
                               ("K2", 0.01, 2000.0, True), ("PHI", 0.01, 200.0, True))),
    "gftsmc": _law_space("GFT", (("ALPHA", 0.3, 150.0, True), ("BETA", 0.01, 100.0, True),
                                 ("PHI", 0.3, 300.0, True), ("GAMMA", 0.01, 300.0, True))),
}
SPACES = {name: (*space, *SHARED_SPACE) for name, space in SPACES.items()}


@dataclasses.dataclass(frozen=True)
class Cost:
    """The paper's cost with its weights declared, and the constraints."""

    weights: tuple[float, float, float, float] = AXIS_WEIGHTS
    tilt_max_rad: float = math.radians(50.0)
    diverged_m: float = 5.0
    #: the most time a flight may spend with a rotor at a limit (s): 5 % of flight test 2; its
    #: take-off takes about 0.5 s. Gains that slam the rotors between their limits on sensor
    #: noise are not fit to fly, however well they track
    saturated_max_s: float = 3.0
    #: every case is flown a second time with this sensor noise (the scale of ``--noise``:
    #: 1 cm, 2 cm/s, 0.2 deg, 1 deg/s at 1); those flights must keep the constraints too,
    #: their ISE does not count (0: no such flights)
    noise: float = 1.0
    #: the most chattering a noise-free flight may have, the total variation per second of
    #: U1 (N/s) and of U_phi, U_theta, U_psi (N m/s): ten times what the smooth laws' tuned
    #: presets need on flight test 2 (U1 0.5-1.0 N/s, torques 0.04-0.6 N m/s). A law switching
    #: its thrust at the tick rate tracks well on rotors that follow at once and on no real
    #: ones. The noisy flights' chattering is the noise's (hundreds of N/s for every law) and
    #: is not bounded
    chatter_max: tuple[float, float, float, float] = (10.0, 2.0, 2.0, 2.0)
    #: (axis, the most ISE any noise-free case may have) pairs: hard requirements (none: the
    #: paper's search)
    require: tuple[tuple[str, float], ...] = ()

    def flight(self, metrics: dict, status_seen: Status, noise_free: bool = True) -> tuple[list[float], str]:
        """One flight's weighted ISE plus overshoot per axis, and what constraint it broke
        ('' for none); ``noise_free``: the chattering bound applies."""
        broken = ""
        if not metrics["state_finite"]:
            broken = "not finite"
        elif Status.FAILSAFE in status_seen:
            broken = "failsafe"
        elif metrics["max_tilt_rad"] > self.tilt_max_rad:
            broken = f"tilt {math.degrees(metrics['max_tilt_rad']):.0f} deg"
        elif metrics["max_position_error_after_settle_m"] > self.diverged_m:
            broken = "diverged"
        elif metrics["time_at_rotor_limit_s"] > self.saturated_max_s:
            broken = f"rotors at a limit for {metrics['time_at_rotor_limit_s']:.1f} s"
        elif noise_free and (over := [k for k, most in zip(WRENCH, self.chatter_max)
                                      if metrics["chattering"][k] > most]):
            broken = f"{over[0]} chatters at {metrics['chattering'][over[0]]:.1f}/s"
        if not metrics["state_finite"]:
            return [PENALTY] * len(AXES), broken
        values = [w * (metrics["ise"][a] + metrics["overshoot"][a]) for w, a in zip(self.weights, AXES)]
        return [min(v, PENALTY) if math.isfinite(v) else PENALTY for v in values], broken

    def judge(self, flights: Sequence[tuple[dict, Status]], scored: int | None = None) -> tuple[float, int]:
        """A candidate's cost over its flights (the uncertainty cases), per axis the worst
        case summed over the axes, and its standing (:data:`FEASIBLE`, :data:`MISSES` a
        requirement, :data:`INFEASIBLE`). Only the first ``scored`` flights (all by default)
        count towards the sum and the requirements; the rest (the noisy ones) are
        constraints only."""
        n = len(flights) if scored is None else scored
        costs = [self.flight(m, s, noise_free=i < n) for i, (m, s) in enumerate(flights)]
        total = sum(max(c[i] for c, _ in costs[:n]) for i in range(len(AXES)))
        if any(b for _, b in costs):
            return total, INFEASIBLE
        if any(m["ise"][axis] > most for m, _ in flights[:n] for axis, most in self.require):
            return total, MISSES
        return total, FEASIBLE

    def candidate(self, flights: Sequence[tuple[dict, Status]], scored: int | None = None) -> float:
        """What the search minimises: :meth:`judge`'s cost, PENALTY more per step of standing
        below feasible (twice for a broken constraint), so that it ranks first."""
        total, standing = self.judge(flights, scored)
        return total + standing * PENALTY

    def cases(self, cases: Sequence[Scenario]) -> list[Scenario]:
        """The flights of one candidate: the cases, then (with ``noise``) each again with
        sensor noise."""
        noisy = [c.replace(vehicle=c.vehicle.with_sensor_noise(self.noise)) for c in cases] if self.noise else []
        return [*cases, *noisy]


#: candidates' parameters and the cases' scenarios in; per candidate, per case: (metrics, status)
Evaluate = Callable[[Sequence[ParamSet], Sequence[Scenario]], list[list[tuple[dict, Status]]]]


def evaluate_batch(candidates: Sequence[ParamSet], cases: Sequence[Scenario],
                   duration_s: float | None = None) -> list[list[tuple[dict, Status]]]:
    """Every candidate on every case, all in one call of the batch kernel (both cores). Case
    ``j`` has sensor-noise seed ``j`` for every candidate (common random numbers: candidates
    differ by their gains alone, wherever they are flown)."""
    n = len(cases)
    flown = fly_batch([s for _ in candidates for s in cases], [p for p in candidates for _ in cases],
                      duration_s=duration_s, noise_seeds=[j for _ in candidates for j in range(n)])
    pairs = list(zip(flown.metrics, flown.status_seen))
    return [pairs[i * n:(i + 1) * n] for i in range(len(candidates))]


def dask_evaluator(client, duration_s: float | None = None) -> Evaluate:
    """Generations flown on the campaign engine's Dask workers: the candidates split into
    one run per worker, each run one batch-kernel call there."""

    def evaluate(candidates: Sequence[ParamSet], cases: Sequence[Scenario]) -> list[list[tuple[dict, Status]]]:
        k = max(1, len(client.scheduler_info()["workers"]))
        size = -(-len(candidates) // k)
        parts = [list(candidates[i:i + size]) for i in range(0, len(candidates), size)]
        futures = [client.submit(evaluate_batch, part, list(cases), duration_s, pure=False) for part in parts]
        return [row for part in client.gather(futures) for row in part]

    return evaluate


@dataclasses.dataclass
class TuneResult:
    controller: str
    method: str
    seed: int
    space: tuple[Gain, ...]
    start: ParamSet
    start_cost: float
    best: ParamSet
    best_cost: float
    history: list[tuple[int, float]]
    evaluations: int
    best_flights: list[tuple[dict, Status]]
    start_flights: list[tuple[dict, Status]]
    #: :meth:`Cost.judge`'s standing of the start and of the best (FEASIBLE, MISSES, INFEASIBLE)
    start_standing: int = FEASIBLE
    best_standing: int = FEASIBLE

    @property
    def improvement(self) -> float:
        """The fraction of the starting cost the tuner took off."""
        return 1.0 - self.best_cost / self.start_cost if self.start_cost > 0 else 0.0

    def tuned_values(self) -> dict[str, float]:
        return {name: self.best[name] for gain in self.space for name in gain.names}


def _box(space: Sequence[Gain]) -> optimise.Box:
    for gain in space:
        for name in gain.names:
            spec = SPEC_BY_NAME[name]
            if not (spec.minimum <= gain.lower and gain.upper <= spec.maximum):
                raise ValueError(f"{name}: the search bounds {gain.lower:g} .. {gain.upper:g} leave its range "
                                 f"{spec.minimum:g} .. {spec.maximum:g}")
    return optimise.Box(tuple(g.lower for g in space), tuple(g.upper for g in space), tuple(g.log for g in space))


def _apply(base: ParamSet, space: Sequence[Gain], point: np.ndarray) -> ParamSet:
    return base.replace(**{name: float(v) for gain, v in zip(space, point) for name in gain.names})


def tune(controller: str, cases: Sequence[Scenario], base: ParamSet, *, method: str = "aco-r", budget: int = 3000,
         seed: int = 0, cost: Cost = Cost(), evaluate: Evaluate | None = None, duration_s: float | None = None,
         progress: Callable[[int, float], None] | None = None) -> TuneResult:
    """Search ``controller``'s gains (:data:`SPACES`) from ``base`` on ``cases`` (one scenario
    per uncertainty case) in at most about ``budget`` candidates, each flown on every case."""
    if controller not in SPACES:
        raise ValueError(f"no tuning space for controller {controller!r} (one of: {', '.join(SPACES)})")
    if method not in optimise.METHODS:
        raise ValueError(f"unknown method {method!r} (one of: {', '.join(optimise.METHODS)})")
    space = SPACES[controller]
    box = _box(space)
    base = base.replace(CTL_TYPE=CONTROLLERS[controller])
    x0 = np.clip([base[g.names[0]] for g in space], box.lower, box.upper)
    run_all = evaluate or (lambda candidates, scenarios: evaluate_batch(candidates, scenarios, duration_s))
    flown = cost.cases(cases)
    n = len(cases)

    def run(candidates: Sequence[ParamSet]) -> list[tuple[float, list[tuple[dict, Status]]]]:
        """Each candidate's search cost (:meth:`Cost.candidate`) and its flights."""
        return [(cost.candidate(f, n), f) for f in run_all(candidates, flown)]

    spent = 0

    def cost_batch(points: np.ndarray) -> np.ndarray:
        nonlocal spent
        costs = np.array([c for c, _ in run([_apply(base, space, p) for p in points])])
        spent += len(points)
        if progress is not None:
            progress(spent, float(costs.min()))
        return costs

    start = _apply(base, space, x0)
    start_search, start_flights = run([start])[0]
    options = {"start_spread": START_SPREAD} if method == "aco-r" else {}
    found = optimise.METHODS[method](cost_batch, box, budget, seed=seed, x0=x0, **options)
    best = _apply(base, space, found.x)
    best_search, best_flights = run([best])[0]
    if best_search > start_search:  # nothing better found: the start stands
        best, best_flights = start, start_flights
    start_cost, start_standing = cost.judge(start_flights, n)
    best_cost, best_standing = cost.judge(best_flights, n)
    return TuneResult(controller, method, seed, space, start, start_cost, best, best_cost, found.history,
                      found.evaluations, best_flights[:n], start_flights[:n], start_standing, best_standing)


def params_text(result: TuneResult, comments: Sequence[str] = ()) -> str:
    """The tuned gains (and CTL_TYPE) as a QGroundControl ``.params`` file."""
    from ..paramfile import params_file_text

    names = ["CTL_TYPE", *result.tuned_values()]
    rows = [(n, result.best[n], 6 if SPEC_BY_NAME[n].integer else 9) for n in names]  # MAV_PARAM_TYPE INT32, REAL32
    return params_file_text(rows, 1, 1, comments)


def plot_convergence(results: Sequence[TuneResult], path: Path) -> Path:
    """The best cost against the evaluations spent, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for r in results:
        n, c = (np.array(v) for v in zip(*r.history))
        standing = np.minimum(c // PENALTY, INFEASIBLE)  # the search cost's penalty steps
        line = ax.step(n, c - standing * PENALTY, where="post", ls=":", lw=0.8)[0]
        ok = standing == FEASIBLE  # solid where the best so far meets every constraint and requirement
        if ok.any():
            ax.step(n[ok], c[ok], where="post", color=line.get_color())
        line.set_label(f"{r.controller} ({r.method}, seed {r.seed}; dotted: not yet feasible)")
        ax.axhline(r.start_cost, ls=":", lw=0.8, color=line.get_color())
    ax.set_xlabel("candidates evaluated")
    ax.set_ylabel("best cost (weighted worst-case ISE + overshoot)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["FEASIBLE", "INFEASIBLE", "MISSES", "PAPER_REQUIREMENT", "PENALTY", "SPACES", "Cost", "Gain", "TuneResult",
           "dask_evaluator", "evaluate_batch", "params_text", "plot_convergence", "tune"]
