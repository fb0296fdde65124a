"""One source, two forms: the compiled kernels and their plain-Python twins.

Every numerical kernel of the plant and the controller is written once, as scalar
Python that numba can compile. A kernel module decorates its functions with
``kernel = jit_for(globals())``:

* imported normally, the module's kernels are numba-compiled (cached on disk, so a
  second start does not compile again);
* loaded through :func:`plain`, the very same source file is executed a second time
  under another module name with the decorator turned into the identity, so the twin
  runs as ordinary Python (debuggable, and the reference the equality tests compare the
  compiled form against).

A kernel module that calls kernels of another module imports it with
:func:`dependency`, so a plain twin only ever calls plain twins.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_PLAIN_FLAG = "__plain_twin__"
_PLAIN_SUFFIX = "__plain"


def _identity(fn: F) -> F:
    return fn


def jit_for(module_globals: dict[str, Any]) -> Callable[[F], F]:
    """The kernel decorator for the module whose ``globals()`` is given."""
    if module_globals.get(_PLAIN_FLAG, False):
        return _identity
    import numba

    return numba.njit(cache=True, nogil=True, error_model="numpy")  # type: ignore[no-any-return]


def parallel_jit_for(module_globals: dict[str, Any]) -> Callable[[F], F]:
    """As :func:`jit_for`, for a kernel whose outer loop is a ``prange``."""
    if module_globals.get(_PLAIN_FLAG, False):
        return _identity
    import numba

    return numba.njit(cache=True, nogil=True, parallel=True, error_model="numpy")  # type: ignore[no-any-return]


def is_plain(module_globals: dict[str, Any]) -> bool:
    """True inside a plain twin."""
    return bool(module_globals.get(_PLAIN_FLAG, False))


def plain(module_name: str) -> ModuleType:
    """The plain-Python twin of kernel module ``module_name`` (loaded once, then shared)."""
    twin_name = module_name + _PLAIN_SUFFIX
    twin = sys.modules.get(twin_name)
    if twin is not None:
        return twin
    spec = importlib.util.find_spec(module_name)
    if spec is None or spec.origin is None:
        raise ImportError(f"no kernel module named {module_name!r}")
    twin_spec = importlib.util.spec_from_file_location(twin_name, spec.origin)
    if twin_spec is None or twin_spec.loader is None:
        raise ImportError(f"cannot load a plain twin of {module_name!r}")
    twin = importlib.util.module_from_spec(twin_spec)
    setattr(twin, _PLAIN_FLAG, True)
    sys.modules[twin_name] = twin
    try:
        twin_spec.loader.exec_module(twin)
    except BaseException:
        del sys.modules[twin_name]
        raise
    return twin


def dependency(module_globals: dict[str, Any], module_name: str) -> ModuleType:
    """Import kernel module ``module_name`` in the same form as the importing module."""
    if is_plain(module_globals):
        return plain(module_name)
    return importlib.import_module(module_name)
