"""Named gain sets that ship with the project (``--gains NAME`` of ``quadfcu fly``,
``compare`` and ``serve``):

* ``paper``: the declared defaults, Table 2's gains for the paper's controller and the
  documented starting points for the others (nothing to load);
* ``tuned``: what ``quadfcu tune CONTROLLER paper-test2`` found with its default budget and
  seed, rotor limit 1.8x hover, one ``tuned/<controller>.params`` file per controller.

A preset is a QGroundControl ``.params`` file, read as ``--params`` reads any other.
"""

from __future__ import annotations

from importlib import resources

from sim.errors import ConfigError

from ..paramfile import read_params_file

PRESETS = ("paper", "tuned")


def preset_values(name: str, controller: str) -> dict[str, float]:
    """The parameters preset ``name`` sets for ``controller`` (empty for ``paper``)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown gain preset {name!r} (one of: {', '.join(PRESETS)})")
    if name == "paper":
        return {}
    path = resources.files(__name__).joinpath(name, f"{controller}.params")
    if not path.is_file():
        raise ConfigError(f"no {name!r} gains for controller {controller!r} yet")
    with resources.as_file(path) as real:
        values = {line.name: line.value for line in read_params_file(real)}
    values.pop("CTL_TYPE", None)  # the controller is chosen by --controller
    return values


__all__ = ["PRESETS", "preset_values"]
