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

Numba's on-disk cache checks only the file of the function it caches, not the files of
the kernels that function calls (and inlines); an edited mixer would leave a stale
compiled controller behind. So the compiled kernels are cached in a folder named after a
digest of all kernel modules and of the modules they import from: ``$QUADFCU_CACHE_DIR`` (or ``$NUMBA_CACHE_DIR``, or
``~/.cache/quadfcu``) ``/kernels-<digest>``. Any change of those gives a fresh folder.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_PLAIN_FLAG = "__plain_twin__"
_PLAIN_SUFFIX = "__plain"


def _identity(fn: F) -> F:
    return fn


_cache_ready = False


_IMPORT = re.compile(rb"^\s*from\s+(\.|sim\.|fcu\.|\.\.)(\w+)\s+import", re.M)


def _sources() -> dict[Path, bytes]:
    """Every kernel module, every module they import from (their layouts and constants are
    compiled in: ``fcu.params``' indices, ``sim.state``'s ...), and this file."""
    here = Path(__file__).resolve().parent
    files = {p.resolve(): p.read_bytes() for package in (here, here.parent / "fcu") for p in package.glob("*.py")}
    wanted = [p for p, text in files.items() if p.name == "jit.py" or b"jit_for(globals())" in text]
    seen: dict[Path, bytes] = {}
    while wanted:
        path = wanted.pop()
        if path in seen:
            continue
        seen[path] = files[path]
        for prefix, name in _IMPORT.findall(files[path]):
            folder = {b"sim.": here, b"fcu.": here.parent / "fcu", b"..": path.parent.parent}.get(prefix, path.parent)
            target = (folder / f"{name.decode()}.py").resolve()
            if target in files:
                wanted.append(target)
    return seen


def kernel_sources() -> list[str]:
    """The files the kernel cache depends on, as ``package/file.py``."""
    return sorted(f"{p.parent.name}/{p.name}" for p in _sources())


def kernel_digest() -> str:
    """A digest of :func:`kernel_sources`."""
    h = hashlib.sha256()
    for path, text in sorted(_sources().items()):
        h.update(f"{path.parent.name}/{path.name}".encode())
        h.update(text)
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where the compiled kernels of these sources are cached."""
    base = os.environ.get("QUADFCU_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
    root = Path(base) if base else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "quadfcu"
    return root / f"kernels-{kernel_digest()}"


def _prepare_cache() -> None:
    global _cache_ready
    if _cache_ready:
        return
    import numba

    numba.config.CACHE_DIR = str(cache_dir())  # type: ignore[attr-defined]
    _cache_ready = True


def jit_for(module_globals: dict[str, Any]) -> Callable[[F], F]:
    """The kernel decorator for the module whose ``globals()`` is given."""
    if module_globals.get(_PLAIN_FLAG, False):
        return _identity
    import numba

    _prepare_cache()
    return numba.njit(cache=True, nogil=True, error_model="numpy")  # type: ignore[return-value]


def parallel_jit_for(module_globals: dict[str, Any]) -> Callable[[F], F]:
    """As :func:`jit_for`, for a kernel whose outer loop is a ``prange``."""
    if module_globals.get(_PLAIN_FLAG, False):
        return _identity
    import numba

    _prepare_cache()
    return numba.njit(cache=True, nogil=True, parallel=True, error_model="numpy")  # type: ignore[return-value]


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
