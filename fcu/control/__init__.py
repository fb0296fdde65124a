"""The laws: compiled kernels only (numba, with plain-Python twins for tests).

The controller's tick (``controller``) and the stages it runs in cascade order
(``position`` -> ``cmdfilter`` -> ``attitude`` -> ``mixer``), the reference shaper that
runs in the same tick (``shaping``), the lock-step loop that flies them against the plant
(``closed_loop``) and the declared parameter set they read (``params``).

What may be touched here: arrays of floats in, arrays out. No clock, no MAVLink, no
Python object per tick; time is ``dt``. Every module here is part of the kernel cache's
key (``sim.jit.kernel_sources``): editing one recompiles the kernels once.
"""
