"""The rooms of the house (docs/architecture.md): which package may import which, read
from the import statements of every module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: room -> the rooms of ours it may import from (besides itself); "pymavlink" is listed where allowed
ALLOWED = {
    "sim": set(),
    "fcu.control": {"sim"},
    "fcu.vehicle": {"sim", "fcu.control", "fcu.frames"},
    "fcu.lab": {"sim", "fcu.control", "fcu.paramfile", "fcu.presets"},
    "fcu.presets": {"sim", "fcu.paramfile"},
    "fcu.mavlink": {"sim", "fcu.control", "fcu.vehicle", "fcu.frames", "pymavlink"},
    "fcu.frames": {"sim"},
    "fcu.paramfile": {"sim"},
}

#: what the ground side may import of ``fcu``: the pure modules; only its SITL harness starts a vehicle
GROUND_MAY_USE = {"fcu.frames", "fcu.paramfile", "fcu.mavlink.wire"}
GROUND_STARTS_A_VEHICLE = {"groundstation.sitl"}


def _modules() -> dict[str, Path]:
    out = {}
    for package in ("sim", "fcu", "groundstation"):
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(module: str, path: Path) -> set[str]:
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                origin = ".".join([*base, node.module] if node.module else base)
            else:
                origin = node.module or ""
            found.add(origin)
            found.update(f"{origin}.{a.name}" for a in node.names)  # ``from . import mixer`` names a module
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def _room(name: str) -> str | None:
    for room in sorted(ALLOWED, key=len, reverse=True):
        if name == room or name.startswith(room + "."):
            return room
    return None


MODULES = _modules()


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _room(m)))
def test_a_module_imports_only_what_its_room_may(module):
    room = _room(module)
    bad = []
    for name in _imports(module, MODULES[module]):
        top = name.split(".")[0]
        if top == "pymavlink":
            if "pymavlink" not in ALLOWED[room]:
                bad.append(name)
            continue
        if top not in ("sim", "fcu", "groundstation"):
            continue  # the standard library and third-party packages
        target = _room(name)
        if target == room or target in ALLOWED[room]:
            continue
        if name in ("fcu", "sim"):  # a bare package import (``from sim import dynamics`` is resolved below)
            continue
        bad.append(name)
    assert not bad, f"{module} ({room}) may not import {sorted(bad)}"


def test_the_rules_see_the_imports():
    """The checker resolves relative imports: a control kernel's stage imports are found."""
    found = _imports("fcu.control.controller", MODULES["fcu.control.controller"])
    assert {"fcu.control.position", "fcu.control.mixer", "fcu.control.params", "sim.dynamics"} <= found
    assert _room("fcu.vehicle.commander") == "fcu.vehicle" and _room("groundstation.cli") is None


def _attribute_chain(node: ast.AST) -> list[str]:
    names = []
    while isinstance(node, ast.Attribute):
        names.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        names.append(node.id)
    return names[::-1]


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("fcu.mavlink")))
def test_the_edge_changes_the_vehicle_only_through_calls(module):
    """The MAVLink edge never assigns to the vehicle's or the commander's attributes (their
    flags, queues, state): it calls their public methods."""
    bad = []
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        else:
            continue
        for target in targets:
            chain = _attribute_chain(target) if isinstance(target, ast.Attribute) else []
            if {"vehicle", "commander", "cmd"} & set(chain[:-1]):
                bad.append(f"line {node.lineno}: {ast.unparse(target)}")
    assert not bad, f"{module} writes into the vehicle: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith(("fcu.", "sim."))))
def test_no_module_reads_another_objects_private_attributes(module):
    bad = []
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            if module == "fcu.mavlink.flightlog" and node.attr == "_flightlog":
                continue  # its own marker on the links it wraps
            if module == "fcu.mavlink.wire" and node.attr in ("_msgbuf", "_payload", "_crc", "_header"):
                continue  # what pymavlink's decode sets on the messages it makes, set alike (no public setter)
            bad.append(f"line {node.lineno}: {ast.unparse(node)}")
    assert not bad, f"{module} reaches into private state: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("groundstation")))
def test_the_ground_side_uses_only_the_pure_modules_of_the_vehicle(module):
    if module in GROUND_STARTS_A_VEHICLE:
        return
    found = {name for name in _imports(module, MODULES[module]) if name.split(".")[0] == "fcu"}
    bad = {name for name in found if name != "fcu" and not any(name == m or name.startswith(m + ".")
                                                               for m in GROUND_MAY_USE)}
    assert not bad, f"{module} imports {sorted(bad)} of the vehicle"
