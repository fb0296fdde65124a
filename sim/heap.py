"""The process's heap and Python's garbage collector.

A vehicle's process holds some 170,000 objects that live as long as it does: the modules,
the MAVLink dialect's classes, the compiled kernels. A full pass of the collector (which it
makes whenever enough objects have outlived its younger passes: every other lock-step
flight of flight test 2, now and then in a long serve) scans every one of them, about 80 ms
on a 2-core machine. In a lock-step flight that is a fifth of its wall time; on the wall
clock it would hold the 1 kHz loop for about 80 ticks. :func:`freeze_startup` moves them, once, into
the collector's permanent generation (``gc.freeze``), so that a full pass scans only what
was made since. Objects frozen are still freed when nothing refers to them any more; only a
reference cycle among them is never collected, and the collection before the freeze leaves
none of those behind from the start-up.
"""

from __future__ import annotations

import gc

_frozen = False


def freeze_startup() -> bool:
    """Collect, then freeze every object alive now; once per process (False, and nothing
    done, after the first call; a process forked after it inherits the frozen heap)."""
    global _frozen
    if _frozen:  # (gc.get_freeze_count() walks the frozen objects: 16 ms)
        return False
    _frozen = True
    gc.collect()
    gc.freeze()
    return True


__all__ = ["freeze_startup"]
