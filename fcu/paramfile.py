"""Parameter files, read and written in one place: QGroundControl's ``.params`` format
(``SYS COMP NAME VALUE TYPE``, tab separated, as QGC's "Save to file" and ``quadgcs params
save`` write it) or plain ``NAME VALUE`` lines; ``#`` starts a comment.

``quadfcu serve --params`` and ``quadgcs params load`` read with :func:`read_params_file`,
so a file means the same to both and a bad one is refused with the same message, naming
the file, the line and the field. Pure text handling (no MAVLink, no vehicle): the ground
side may import it, as it imports :mod:`fcu.frames`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from sim.errors import ConfigError

#: MAV_PARAM_TYPE values of integer parameters (UINT8 .. INT64), and REAL32
INTEGER_TYPES = frozenset(range(1, 9))
REAL32 = 9
HEADER = "# Vehicle-Id Component-Id Name Value Type"


@dataclasses.dataclass(frozen=True)
class ParamLine:
    """One parameter of a file: where it stood (1-based line), its id and value."""

    line: int
    name: str
    value: float


def read_params_file(path: str | Path) -> list[ParamLine]:
    """The parameters of a ``.params`` file, in file order. Refused with a
    :class:`ConfigError` naming the file and line: unreadable, not text, a line of the
    wrong shape, a value that is not a finite number, or no parameter at all."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file ({exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror or exc}") from None
    out = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) == 5:
            name, value = fields[2], fields[3]
        elif len(fields) == 2:
            name, value = fields
        else:
            raise ConfigError(f"{path} line {number}: expected 'SYS COMP NAME VALUE TYPE' (QGroundControl) "
                              f"or 'NAME VALUE', found {len(fields)} fields")
        try:
            number_value = float(value)
        except ValueError:
            raise ConfigError(f"{path} line {number}, field value of {name}: not a number: {value!r}") from None
        if not math.isfinite(number_value):
            raise ConfigError(f"{path} line {number}, field value of {name}: must be finite, got {value!r}")
        out.append(ParamLine(number, name, number_value))
    if not out:
        raise ConfigError(f"{path}: no parameters in the file")
    return out


def format_value(value: float, param_type: int | None) -> str:
    """A parameter value as QGroundControl writes it: integers plainly, REAL32 with the
    fewest digits that give the same float32 back."""
    if param_type in INTEGER_TYPES:
        return str(int(round(value)))
    if abs(value) >= 1e-4 or value == 0:
        return str(np.format_float_positional(np.float32(value), trim="-"))
    return str(np.format_float_scientific(np.float32(value), trim="-"))


def params_file_text(values: Iterable[tuple[str, float, int]], system_id: int, component_id: int,
                     comments: Iterable[str] = ()) -> str:
    """A ``.params`` file of ``(name, value, MAV_PARAM_TYPE)`` rows, with ``comments`` (each
    written as a ``#`` line) above QGroundControl's column header."""
    lines = [f"# {c}" if c else "#" for c in comments] + [HEADER]
    lines += [f"{system_id}\t{component_id}\t{name}\t{format_value(value, ptype)}\t{ptype}"
              for name, value, ptype in values]
    return "\n".join(lines) + "\n"
