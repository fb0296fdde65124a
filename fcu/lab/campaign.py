"""Monte Carlo campaigns (``quadfcu campaign SPEC``): thousands of flights drawn over
controllers, scenarios, mass and inertia uncertainty, disturbances, initial states, rotor
limits and motor lag, flown in chunks through the batch kernel on Dask workers, one row per
flight (its inputs and every metric) written as Parquet.

Determinism: flight ``i`` draws its inputs from its own generator, seeded by ``(seed, i)``,
and its sensor-noise and gust seeds are ``i``, so a flight's row depends on the spec and
``i`` alone: neither on the chunk it falls in, nor on the worker, nor on how many there are.
A chunk is a pure function of the spec and its flight numbers: a worker that dies mid-chunk
has its chunk run again elsewhere (Dask reschedules it) and the chunk's rows are written
once, when its result arrives, so no flight is lost or written twice. Chunks are written as
they arrive (``parts/``), so an interrupted campaign keeps what it flew and a second run
with the same spec and output flies only the chunks that are missing.

The spec is a TOML file (or the same keys as options):

    flights = 10000          # how many
    seed = 1
    chunk = 250              # flights per Dask task (one batch-kernel call)
    duration_s = 60          # optional: fly only the first seconds of the scenario
    gains = "paper"          # or "tuned" (fcu.presets)

    [draw]                   # each value: a number, a list (one drawn uniformly), or a
    controller = ["anftsmc", "px4"]              # table {dist = "uniform", low, high} /
    scenario = "paper-test2"                     # {dist = "normal", mean, sd} /
    mass = {dist = "uniform", low = -0.3, high = 0.3}      # {dist = "choice", values, weights}
    inertia = {dist = "normal", mean = 0.0, sd = 0.1}      # fractions of the nominal
    disturbance = ["paper", "none", "gusts"]
    wind_m_s = {dist = "uniform", low = 0.0, high = 3.0}   # wind speed, direction drawn
    initial_offset_m = {dist = "uniform", low = 0.0, high = 0.5}  # horizontal, direction drawn
    initial_yaw_rad = 0.0
    rotor_limit = 1.8                            # x hover (0: the paper's unlimited rotors)
    motor_tau_s = {dist = "uniform", low = 0.0, high = 0.03}
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from distributed import Client, LocalCluster
from distributed.diagnostics.plugin import WorkerPlugin

from sim import scenarios as scenario_mod
from sim.disturbance import KINDS, Disturbance
from sim.errors import ConfigError
from sim.report import AXES

#: What a flight is drawn over, with the value it takes when the spec says nothing
DRAW_DEFAULTS: dict[str, object] = {
    "controller": "anftsmc",
    "scenario": "paper-test2",
    "mass": 0.0,
    "inertia": 0.0,
    "disturbance": "paper",
    "wind_m_s": 0.0,
    "initial_offset_m": 0.0,
    "initial_yaw_rad": 0.0,
    "rotor_limit": 1.8,
    "motor_tau_s": 0.0,
}
_TOP_KEYS = {"flights", "seed", "chunk", "duration_s", "gains", "draw", "success_error_m"}


@dataclasses.dataclass(frozen=True)
class Spec:
    flights: int
    seed: int = 0
    chunk: int = 250
    duration_s: float | None = None
    gains: str = "paper"
    draw: Mapping[str, object] = dataclasses.field(default_factory=lambda: dict(DRAW_DEFAULTS))
    #: a flight succeeds when it never entered the failsafe, stayed finite and, after 5 s,
    #: never strayed further than this from its reference
    success_error_m: float = 0.5

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self) | {"draw": dict(self.draw)}


def _fail(where: str, what: str) -> ConfigError:
    return ConfigError(f"campaign spec: {where}: {what}")


def _check_draw(key: str, value: object) -> None:
    from ..control.controller import CONTROLLERS

    allowed = {"controller": CONTROLLERS, "scenario": scenario_mod.SCENARIOS, "disturbance": KINDS}.get(key)
    if isinstance(value, Mapping):
        dist = value.get("dist")
        need = {"uniform": ("low", "high"), "normal": ("mean", "sd"), "choice": ("values",)}.get(str(dist))
        if need is None:
            raise _fail(f"draw.{key}", f"dist must be uniform, normal or choice, got {dist!r}")
        for k in need:
            if k not in value:
                raise _fail(f"draw.{key}", f"a {dist} draw needs {k!r}")
        if dist == "choice":
            _check_draw(key, list(value["values"]))
            weights = value.get("weights")
            if weights is not None and (len(weights) != len(value["values"]) or min(weights) < 0 or sum(weights) <= 0):
                raise _fail(f"draw.{key}", "weights must be one non-negative number per value, not all 0")
            return
        if allowed is not None:
            raise _fail(f"draw.{key}", f"a {dist} draw needs numbers; {key} is one of: {', '.join(allowed)}")
        nums = [value[k] for k in need]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in nums):
            raise _fail(f"draw.{key}", f"{', '.join(need)} must be finite numbers")
        if dist == "uniform" and value["low"] > value["high"]:
            raise _fail(f"draw.{key}", "low must not exceed high")
        if dist == "normal" and value["sd"] < 0:
            raise _fail(f"draw.{key}", "sd must not be negative")
        return
    values = value if isinstance(value, list) else [value]
    if not values:
        raise _fail(f"draw.{key}", "an empty list")
    for v in values:
        if allowed is not None:
            if not isinstance(v, str) or v not in allowed:
                raise _fail(f"draw.{key}", f"{v!r} is not one of: {', '.join(allowed)}")
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _fail(f"draw.{key}", f"{v!r} is not a finite number")


def spec_from(data: Mapping[str, object]) -> Spec:
    """A checked spec from parsed TOML (or options); what is wrong is named."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise _fail(sorted(unknown)[0], f"unknown key (known: {', '.join(sorted(_TOP_KEYS))})")
    draw_in = data.get("draw", {})
    if not isinstance(draw_in, Mapping):
        raise _fail("draw", "must be a table")
    unknown = set(draw_in) - set(DRAW_DEFAULTS)
    if unknown:
        raise _fail(f"draw.{sorted(unknown)[0]}", f"unknown (known: {', '.join(DRAW_DEFAULTS)})")
    draw = dict(DRAW_DEFAULTS) | dict(draw_in)
    for key, value in draw.items():
        _check_draw(key, value)
    flights = data.get("flights")
    if isinstance(flights, bool) or not isinstance(flights, int) or flights < 1:
        raise _fail("flights", f"must be a whole number of at least 1, got {flights!r}")
    chunk = data.get("chunk", 250)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise _fail("chunk", f"must be a whole number of at least 1, got {chunk!r}")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _fail("seed", f"must be a whole number of at least 0, got {seed!r}")
    duration = data.get("duration_s")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise _fail("duration_s", f"must be a positive number of seconds, got {duration!r}")
    gains = data.get("gains", "paper")
    from ..presets import PRESETS

    if gains not in PRESETS:
        raise _fail("gains", f"{gains!r} is not one of: {', '.join(PRESETS)}")
    success = data.get("success_error_m", 0.5)
    if not (isinstance(success, (int, float)) and success > 0):
        raise _fail("success_error_m", f"must be a positive number, got {success!r}")
    return Spec(flights, seed, chunk, None if duration is None else float(duration), str(gains), draw,
                float(success))


def read_spec_file(path: str | Path) -> dict[str, object]:
    """A spec file's TOML, not yet checked (options may still be laid over it: :func:`spec_from`)."""
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"campaign spec {path}: cannot read it ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"campaign spec {path}: not TOML: {exc}") from None


def _draw_one(rng: np.random.Generator, value: object) -> object:
    if isinstance(value, Mapping):
        dist = value["dist"]
        if dist == "uniform":
            return float(rng.uniform(value["low"], value["high"]))
        if dist == "normal":
            return float(rng.normal(value["mean"], value["sd"]))
        values = list(value["values"])
        w = value.get("weights")
        p = None if w is None else np.asarray(w, dtype=float) / float(np.sum(w))
        return values[int(rng.choice(len(values), p=p))]
    if isinstance(value, list):
        return value[int(rng.integers(len(value)))]
    return value


def draw_flight(spec: Spec, i: int) -> dict[str, object]:
    """Flight ``i``'s inputs, from its own generator (seed, i): the same whatever else is flown."""
    rng = np.random.default_rng([spec.seed, i])
    row: dict[str, object] = {"flight": i}
    for key in DRAW_DEFAULTS:  # a fixed order: each key draws from the same stream position
        row[key] = _draw_one(rng, spec.draw[key])
    row["wind_dir_rad"] = float(rng.uniform(-math.pi, math.pi))
    row["offset_dir_rad"] = float(rng.uniform(-math.pi, math.pi))
    # fractions below -90 % would leave no airframe: clipped (a normal draw has tails)
    for key in ("mass", "inertia"):
        row[key] = float(min(max(float(row[key]), -0.9), 5.0))
    row["motor_tau_s"] = max(0.0, float(row["motor_tau_s"]))
    row["wind_m_s"] = max(0.0, float(row["wind_m_s"]))
    row["initial_offset_m"] = max(0.0, float(row["initial_offset_m"]))
    return row


def _flight_setup(spec: Spec, row: Mapping[str, object]):
    """The scenario and parameters that fly a drawn row."""
    from ..control.controller import CONTROLLERS
    from ..control.params import DEFAULTS
    from ..presets import preset_values

    scenario = scenario_mod.get(str(row["scenario"]))
    nominal = scenario.vehicle
    limit = float(row["rotor_limit"])
    if limit > 0:
        if limit <= 1.0:
            raise ConfigError(f"campaign spec: draw.rotor_limit: {limit:g} must exceed 1 (the hover speed), or be 0")
        nominal = nominal.with_rotor_limits(limit)
    nominal = dataclasses.replace(nominal, motor_tau_s=float(row["motor_tau_s"]))
    km, kj = 1.0 + float(row["mass"]), 1.0 + float(row["inertia"])
    plant = dataclasses.replace(nominal, mass_kg=nominal.mass_kg * km, jx_kg_m2=nominal.jx_kg_m2 * kj,
                                jy_kg_m2=nominal.jy_kg_m2 * kj, jz_kg_m2=nominal.jz_kg_m2 * kj)
    w, wd = float(row["wind_m_s"]), float(row["wind_dir_rad"])
    kind = str(row["disturbance"])
    disturbance = scenario.disturbance if kind == scenario.disturbance.kind else Disturbance(
        kind=kind, wind_m_s=(w * math.cos(wd), w * math.sin(wd), 0.0), seed=int(row["flight"]))
    r, od = float(row["initial_offset_m"]), float(row["offset_dir_rad"])
    x0, y0, z0 = scenario.initial_position_m
    roll0, pitch0, yaw0 = scenario.initial_attitude_rad
    flown = scenario.replace(vehicle=plant, uncertainty=0.0, disturbance=disturbance,
                             initial_position_m=(x0 + r * math.cos(od), y0 + r * math.sin(od), z0),
                             initial_attitude_rad=(roll0, pitch0, yaw0 + float(row["initial_yaw_rad"])))
    name = str(row["controller"])
    params = DEFAULTS.matching(nominal).replace(CTL_TYPE=CONTROLLERS[name], **preset_values(spec.gains, name))
    return flown, params


_METRIC_COLUMNS = ("ise", "iae", "overshoot", "chattering")


def fly_chunk(spec_dict: Mapping[str, object], flights: Sequence[int]) -> list[dict[str, object]]:
    """Fly these flights of the campaign (one batch-kernel call per scenario among them) and
    return one row each: the drawn inputs and every metric. Pure: the same flights give the
    same rows wherever they are flown."""
    from ..control.controller import Status
    from .flight import fly_batch

    spec = spec_from(spec_dict)
    rows = [draw_flight(spec, i) for i in flights]
    out: list[dict[str, object]] = []
    by_scenario: dict[str, list[dict[str, object]]] = {}
    for row in rows:
        by_scenario.setdefault(str(row["scenario"]), []).append(row)
    for group in by_scenario.values():
        setups = [_flight_setup(spec, row) for row in group]
        flown = fly_batch([s for s, _ in setups], [p for _, p in setups], duration_s=spec.duration_s,
                          noise_seeds=[int(r["flight"]) for r in group])
        for row, metrics, seen in zip(group, flown.metrics, flown.status_seen):
            flat = dict(row)
            for key in _METRIC_COLUMNS:
                for axis, v in metrics[key].items():
                    flat[f"{key}_{axis}"] = v
            for key in ("max_tilt_rad", "time_at_rotor_limit_s", "peak_rotor_speed_rad_s",
                        "max_position_error_after_settle_m", "state_finite"):
                flat[key] = metrics[key]
            flat["failsafe"] = Status.FAILSAFE in seen
            flat["success"] = bool(metrics["state_finite"] and not flat["failsafe"]
                                   and metrics["max_position_error_after_settle_m"] <= spec.success_error_m)
            out.append(flat)
    out.sort(key=lambda r: int(r["flight"]))  # type: ignore[arg-type]
    return out


def chunks(spec: Spec) -> list[list[int]]:
    """The campaign's tasks: flight numbers in runs of ``spec.chunk``."""
    return [list(range(a, min(a + spec.chunk, spec.flights))) for a in range(0, spec.flights, spec.chunk)]


def _warm() -> None:
    """On a worker: one numba thread (the worker processes share the cores) and kernels loaded."""
    import numba

    from .flight import fly_batch

    numba.set_num_threads(1)
    fly_batch([scenario_mod.get("hover")], duration_s=0.01)


def _part_path(out: Path, index: int) -> Path:
    return out / "parts" / f"chunk-{index:05d}.parquet"


def _write_part(path: Path, rows: list[dict[str, object]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    pq.write_table(pa.Table.from_pylist(rows), tmp)
    tmp.replace(path)  # whole or not at all: a killed run leaves no half-written part


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2) -> Iterator[Client]:
    """A Dask client: of a local cluster of ``workers`` processes (one numba thread each), or
    of the scheduler at ``scheduler``; every worker warms its kernels before it flies."""
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=30)
        except OSError as exc:
            raise ConfigError(f"campaign: no Dask scheduler answers at {scheduler} ({exc})") from None
    try:
        client.register_plugin(_WarmPlugin(), name="quadfcu-warm")
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


@dataclasses.dataclass
class CampaignResult:
    table: object  # pyarrow.Table, one row per flight, in flight order
    path: Path
    flown_now: int  # chunks flown by this run (the rest were on disk already)
    elapsed_s: float
    vehicle_steps: int


def run_campaign(spec: Spec, out: Path, *, scheduler: str | None = None, workers: int = 2,
                 progress: Callable[[int, int], None] | None = None,
                 on_cluster: Callable[[object], None] | None = None) -> CampaignResult:
    """Fly the campaign on Dask (a LocalCluster of ``workers`` processes, or the scheduler at
    ``scheduler``), writing each chunk as it arrives, then the whole table as
    ``out/flights.parquet``. ``on_cluster(client)`` is called once the work is submitted
    (the worker-kill test kills a worker there)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq
    from distributed import as_completed

    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "spec.json"
    text = json.dumps(spec.to_dict(), sort_keys=True, indent=2) + "\n"
    if stamp.exists() and stamp.read_text() != text:
        raise ConfigError(f"campaign: {out} holds the flights of another spec (its spec.json differs); "
                          "give another --out or remove it")
    stamp.write_text(text)
    tasks = chunks(spec)
    todo = [k for k in range(len(tasks)) if not _part_path(out, k).exists()]
    t0 = time.perf_counter()
    if todo:
        with dask_client(scheduler, workers) as client:
            spec_dict = spec.to_dict()
            futures = {client.submit(fly_chunk, spec_dict, tasks[k], key=f"quadfcu-chunk-{spec.seed}-{k}",
                                     pure=False, retries=3): k for k in todo}
            if on_cluster is not None:
                on_cluster(client)
            done = len(tasks) - len(todo)
            if progress is not None:
                progress(done, len(tasks))
            for future in as_completed(futures):
                k = futures[future]
                _write_part(_part_path(out, k), future.result())
                future.release()
                done += 1
                if progress is not None:
                    progress(done, len(tasks))
    elapsed = time.perf_counter() - t0
    table = pa.concat_tables([pq.read_table(_part_path(out, k)) for k in range(len(tasks))], promote_options="default")
    path = out / "flights.parquet"
    pq.write_table(table, path)
    flown = {i for k in todo for i in tasks[k]}
    steps = sum(_steps(spec, name) for i, name in zip(table.column("flight").to_pylist(),
                                                       table.column("scenario").to_pylist()) if i in flown)
    return CampaignResult(table, path, len(todo), elapsed, steps)


def _steps(spec: Spec, scenario: str) -> int:
    """Vehicle-steps of one flight of ``scenario`` (its duration, or the spec's, at 1 kHz)."""
    from .flight import DT_S

    return int(round((spec.duration_s or scenario_mod.get(scenario).duration_s) / DT_S))


class _WarmPlugin(WorkerPlugin):
    """Every worker, those there and those that join later (or come back after a kill),
    takes one numba thread and loads its kernels before it flies."""

    name = "quadfcu-warm"

    def setup(self, worker) -> None:
        _warm()


def summary_plots(table, out: Path) -> list[Path]:
    """ISE distributions per controller and axis, and the success rate against the mass
    uncertainty, per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = table.to_pydict()
    controllers = sorted(set(data["controller"]))
    files = []
    fig, axes = plt.subplots(1, 4, figsize=(14, 4))
    for ax, axis in zip(axes, AXES):
        values = [[v for v, c in zip(data[f"ise_{axis}"], data["controller"]) if c == name and math.isfinite(v)]
                  for name in controllers]
        ax.boxplot([np.log10(np.maximum(v, 1e-9)) if v else [np.nan] for v in values], tick_labels=controllers)
        ax.set_title(f"ISE {axis}")
        ax.set_ylabel("log10 ISE")
        ax.tick_params(axis="x", rotation=45)
    fig.tight_layout()
    files.append(out / "ise_by_controller.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    mass = np.asarray(data["mass"], dtype=float)
    edges = np.linspace(mass.min(), mass.max(), 11) if mass.max() > mass.min() else np.array([mass.min() - 0.01,
                                                                                              mass.max() + 0.01])
    centres = 0.5 * (edges[1:] + edges[:-1])
    for name in controllers:
        sel = np.asarray(data["controller"]) == name
        ok = np.asarray(data["success"], dtype=bool)
        rate = [ok[sel & (mass >= a) & (mass <= b)].mean() if np.any(sel & (mass >= a) & (mass <= b)) else np.nan
                for a, b in itertools.pairwise(edges)]
        ax.plot(centres * 100, np.asarray(rate) * 100, marker="o", label=name)
    ax.set_xlabel("mass uncertainty [%]")
    ax.set_ylabel("success rate [%]")
    ax.set_ylim(-5, 105)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    files.append(out / "success_vs_mass.png")
    fig.savefig(files[-1], dpi=100)
    plt.close(fig)
    return files


__all__ = ["DRAW_DEFAULTS", "CampaignResult", "Spec", "chunks", "dask_client", "draw_flight", "fly_chunk",
           "read_spec_file", "run_campaign", "spec_from", "summary_plots"]
