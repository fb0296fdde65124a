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

import ast
import hashlib
import importlib
import importlib.util
import os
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


def _module_files() -> dict[str, Path]:
    """Every module of the ``sim`` and ``fcu`` packages (subpackages too), by dotted name."""
    root = Path(__file__).resolve().parent.parent
    out: dict[str, Path] = {}
    for package in ("sim", "fcu"):
        for path in (root / package).rglob("*.py"):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path.resolve()
    return out


def _imported(module: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The modules of ours that ``module`` (at ``path``) imports from, relative imports resolved."""
    tree = ast.parse(path.read_bytes(), str(path))
    is_package = path.name == "__init__.py"
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                origin = ".".join([*base, node.module] if node.module else base)
            else:
                origin = node.module or ""
            found.add(origin)
            found.update(f"{origin}.{alias.name}" for alias in node.names)  # ``from . import mixer``
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name in known}


def _sources() -> dict[Path, bytes]:
    """Every kernel module, every module they import from (their layouts and constants are
    compiled in: ``fcu.control.params``' indices, ``sim.state``'s ...), and this file."""
    known = _module_files()
    texts = {name: path.read_bytes() for name, path in known.items()}
    wanted = [name for name, text in texts.items() if name == __name__ or b"jit_for(globals())" in text]
    seen: set[str] = set()
    while wanted:
        name = wanted.pop()
        if name in seen:
            continue
        seen.add(name)
        if name == __name__:
            continue
        wanted.extend(_imported(name, known[name], known) - seen)
    return {known[name]: texts[name] for name in seen}


def _label(path: Path) -> str:
    root = Path(__file__).resolve().parent.parent
    return path.relative_to(root).as_posix()


def kernel_sources() -> list[str]:
    """The files the kernel cache depends on, as ``package/.../file.py``."""
    return sorted(_label(p) for p in _sources())


def kernel_digest() -> str:
    """A digest of :func:`kernel_sources`."""
    h = hashlib.sha256()
    for path, text in sorted(_sources().items()):
        h.update(_label(path).encode())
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


def jitable(fn: F) -> F:
    """A scalar helper that kernels may call as well as Python: a Python caller gets the
    function itself (no compiled dispatch, no first-call compile in a process that flies
    nothing), a kernel that calls it compiles it into itself (numba's ``register_jitable``).
    What it calls must be a kernel or jitable too."""
    from numba.extending import register_jitable

    register_jitable(fn)
    return fn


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


def dependency(module_globals: dict[str, Any], module: ModuleType) -> ModuleType:
    """Kernel module ``module`` (imported by the caller, so that a reader following imports
    sees the stages) in the same form as the importing module: itself, or in a plain twin
    its plain twin."""
    if is_plain(module_globals):
        return plain(module.__name__)
    return module
