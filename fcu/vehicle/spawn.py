"""Where the vehicles of a fleet start: on a grid, or as a spawn file says.

A spawn point is given north and east of the fleet's origin (``--home``), in metres, with
a heading (degrees, clockwise from north, as a ground station shows it). Each vehicle's
own home, and the origin of its LOCAL_NED frame, is its spawn point: a vehicle reports
local positions from where it started and global positions where it is on the globe, as
each instance of a multi-vehicle PX4 SITL does.

A spawn file is TOML, one ``[[vehicle]]`` table per vehicle in system-id order::

    [[vehicle]]
    north_m = 0.0         # spawn point, m north of --home (default 0)
    east_m = 6.0          # m east of --home (default 0)
    heading_deg = 90.0    # clockwise from north (default 0)
    flavor = "ardupilot"  # px4 or ardupilot (default: --flavor)
    scenario = "hover"    # spawn as in a scenario (default: none, on the ground)
    params = "fast.params"  # a parameter file, relative to the spawn file (default: --params)

Every key is optional; an unknown key, a value of the wrong type or a bad name is refused
with the file, the vehicle and the reason.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

from sim import scenarios
from sim.errors import ConfigError

from .modes import Flavor

#: PX4's multi-vehicle SITL places its vehicles 3 m apart
DEFAULT_SPACING_M = 3.0


@dataclasses.dataclass(frozen=True)
class Spawn:
    """One vehicle's start. None: the fleet's option (``--flavor``, ``--scenario``, ``--params``)."""

    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = 0.0
    flavor: Flavor | None = None
    scenario: str | None = None
    params: str | None = None


def grid(count: int, spacing_m: float = DEFAULT_SPACING_M) -> list[Spawn]:
    """``count`` spawn points on a square grid ``spacing_m`` apart, rows to the north,
    columns to the east, the first at the origin."""
    if count < 1:
        raise ConfigError(f"--count {count}: must be at least 1")
    if not (math.isfinite(spacing_m) and spacing_m >= 0.0):
        raise ConfigError(f"--spacing {spacing_m}: must be a number >= 0")
    columns = math.ceil(math.sqrt(count))
    return [Spawn(north_m=(i // columns) * spacing_m, east_m=(i % columns) * spacing_m) for i in range(count)]


_KEYS = {f.name for f in dataclasses.fields(Spawn)}


def read_spawn_file(path: str | Path) -> list[Spawn]:
    """The spawn points of a spawn file (module docstring); parameter files are resolved
    against the spawn file's folder."""
    where = Path(path)
    try:
        data = tomllib.loads(where.read_text())
    except OSError as exc:
        raise ConfigError(f"--spawn {path}: cannot read it ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--spawn {path}: not TOML: {exc}") from None
    unknown = set(data) - {"vehicle"}
    if unknown:
        raise ConfigError(f"--spawn {path}: unknown table or key {sorted(unknown)[0]!r} (expected [[vehicle]] tables)")
    entries = data.get("vehicle")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"--spawn {path}: no [[vehicle]] tables")
    return [_spawn(entry, f"--spawn {path}: vehicle {i + 1}", where.parent) for i, entry in enumerate(entries)]


def _spawn(entry: object, where: str, folder: Path) -> Spawn:
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a table")
    unknown = set(entry) - _KEYS
    if unknown:
        raise ConfigError(f"{where}: unknown key {sorted(unknown)[0]!r} (known: {', '.join(sorted(_KEYS))})")
    values: dict[str, object] = {}
    for key in ("north_m", "east_m", "heading_deg"):
        if key in entry:
            value = entry[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
            values[key] = float(value)
    for key in ("flavor", "scenario", "params"):
        if key in entry and not isinstance(entry[key], str):
            raise ConfigError(f"{where}: {key} must be a string, got {entry[key]!r}")
    if "flavor" in entry:
        try:
            values["flavor"] = Flavor(entry["flavor"])
        except ValueError:
            raise ConfigError(f"{where}: flavor {entry['flavor']!r} is not one of: "
                              f"{', '.join(f.value for f in Flavor)}") from None
    if "scenario" in entry:
        if entry["scenario"] not in scenarios.SCENARIOS:
            raise ConfigError(f"{where}: scenario {entry['scenario']!r} is not one of: "
                              f"{', '.join(scenarios.SCENARIOS)}")
        values["scenario"] = entry["scenario"]
    if "params" in entry:
        values["params"] = str(folder / entry["params"])
    return Spawn(**values)  # type: ignore[arg-type]
