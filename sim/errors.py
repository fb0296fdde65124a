"""The one error type of the project's own checks: bad input of any kind (a scenario, a
vehicle, a parameter, an option, a file, a link) raises :class:`ConfigError` with a
message that names what is wrong. Command lines print it and exit 2; the MAVLink edge
answers it with a refusal and a STATUSTEXT. It lives in ``sim`` because every package
may import ``sim`` (see docs/architecture.md)."""

from __future__ import annotations


class ConfigError(ValueError):
    """A scenario, vehicle, parameter, option or file that makes no sense; the message names the field."""
