"""A pytest plugin for testing flight code against the emulator (registered as ``quadfcu``
through the ``pytest11`` entry point, so installing the package is enough).

Fixtures:

* ``sitl``: a :class:`groundstation.sitl.Sitl`: an emulated vehicle on free UDP ports with a
  connected :class:`groundstation.client.Client` (``sitl.client``), in lock-step unless
  ``--sitl-speed`` says otherwise. Torn down after the test, passed or failed.
* ``sitl_client``: that client (``sitl.client``), for tests that only talk MAVLink.
* ``sitl_fleet``: a function ``sitl_fleet(n, **options)`` giving a
  :class:`groundstation.sitl.SitlFleet`: ``n`` vehicles (system ids 1..n) on a spawn grid,
  flown on one simulated clock by one lock-step fleet server, each with its own client and
  ports (``fleet[i].client``, ``fleet.clients``); advancing any client or the fleet flies
  them all. Torn down after the test.
* ``sitl_factory``: a function ``sitl_factory(**options)`` giving one more vehicle.

Options for a test come from a marker, ``@pytest.mark.sitl(scenario="hover",
flavor="ardupilot", params={"MPC_XY_CRUISE": 3.0}, rates={...}, speed=None)``, and for a
whole run from the command line: ``--sitl-flavor px4|ardupilot`` and ``--sitl-speed K``
(K times real time on the wall clock instead of lock-step).

Nothing of the emulator is imported until a fixture is used.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("quadfcu", "quadfcu SITL")
    group.addoption("--sitl-flavor", choices=["px4", "ardupilot"], default=None,
                    help="dialect of the emulated vehicles (default: px4, or the test's sitl marker)")
    group.addoption("--sitl-speed", type=float, default=None, metavar="K",
                    help="run the emulated vehicles at K times real time on the wall clock instead of lock-step")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "sitl(scenario=None, flavor='px4', params=None, rates=None, speed=None, home_lla=None): "
        "options of the quadfcu SITL fixtures for this test",
    )


def _options(request: pytest.FixtureRequest, overrides: dict[str, Any]) -> dict[str, Any]:
    options: dict[str, Any] = {}
    marker = request.node.get_closest_marker("sitl")
    if marker is not None:
        if marker.args:
            options["scenario"] = marker.args[0]
        options.update(marker.kwargs)
    flavor = request.config.getoption("--sitl-flavor")
    if flavor is not None and "flavor" not in overrides:
        options["flavor"] = flavor
    speed = request.config.getoption("--sitl-speed")
    if speed is not None and "speed" not in overrides:
        options["speed"] = speed
    options.update(overrides)
    if "params" in options:  # the marker's name for the values to set at start
        options["param_values"] = options.pop("params")
    return options


@pytest.fixture
def sitl_factory(request: pytest.FixtureRequest) -> Iterator[Callable[..., Any]]:
    from groundstation.sitl import Sitl

    made: list[Sitl] = []

    def make(**overrides: Any) -> Sitl:
        options = _options(request, overrides)
        options.setdefault("instance", len(made))
        vehicle = Sitl(options.pop("scenario", None), **options)
        made.append(vehicle)
        return vehicle

    try:
        yield make
    finally:
        for vehicle in reversed(made):
            vehicle.close()


@pytest.fixture
def sitl(sitl_factory: Callable[..., Any]) -> Any:
    return sitl_factory()


@pytest.fixture
def sitl_client(sitl: Any) -> Any:
    return sitl.client


@pytest.fixture
def sitl_fleet(request: pytest.FixtureRequest) -> Iterator[Callable[..., Any]]:
    from groundstation.sitl import SitlFleet

    made: list[SitlFleet] = []
    vehicles = [0]  # made so far: a second fleet of the test takes the next system ids

    def make(count: int, **overrides: Any) -> SitlFleet:
        options = _options(request, overrides)
        options.setdefault("instance", vehicles[0])
        fleet = SitlFleet(count, options.pop("scenario", None), **options)
        made.append(fleet)
        vehicles[0] += len(fleet)
        return fleet

    try:
        yield make
    finally:
        for fleet in reversed(made):
            fleet.close()
