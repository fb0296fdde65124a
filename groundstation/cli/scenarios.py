"""``quadgcs demo`` (flight test 2 against a spawned emulator; its options are
:mod:`groundstation.demo`'s) and ``quadgcs scenarios`` (the flight core's scenario names)."""

from __future__ import annotations

import argparse

from .common import EXIT_OK, Shared, add_command


def cmd_scenarios(_args: argparse.Namespace) -> int:
    from sim import scenarios

    for name in scenarios.SCENARIOS:
        print(f"{name:12s} {scenarios.get(name).description}")
    return EXIT_OK


def _cmd_demo(args: argparse.Namespace) -> int:
    from .. import demo

    return demo.run(args)


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "demo", _cmd_demo, "flight test 2 over MAVLink against a spawned emulator, beside the paper",
                    description="Spawn an emulator at flight test 2's initial state, fly its 60 s over UDP in "
                                "lock-step, land, print the ISE beside the paper's Table 3, write the logs and plots.")
    if shared.with_demo:
        from .. import demo

        demo.add_arguments(p)
    add_command(sub, "scenarios", cmd_scenarios, "list the scenarios (the names quadfcu uses)")
