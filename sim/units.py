"""Small numeric helpers shared by the plant and the controller declarations."""

from __future__ import annotations

import numpy as np


def f32(value: float) -> float:
    """``value`` rounded to the nearest IEEE float32, returned as a Python float.

    Declared defaults are float32-exact so that a value that travels as a MAVLink
    float32 parameter comes back bit-identical.
    """
    return float(np.float32(value))

