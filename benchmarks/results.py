"""Regenerate the figures of docs/results.md: runs ``quadfcu fly`` (or ``quadfcu compare``
for the comparisons) for every documented case and writes docs/results/<case>.json and
docs/results/<case>/*.png.

    python benchmarks/results.py

The closed-loop tests compare their flights with these JSON files (ISE within 5%).
"""

from __future__ import annotations

import sys
from pathlib import Path

from fcu.cli import main

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results"

CASES = {
    "paper-test2": ["paper-test2", "--uncertainty=-0.3,0,0.3"],
    "paper-test2-limited": ["paper-test2", "--uncertainty=-0.3,0,0.3", "--rotor-limit", "1.8"],
    "paper-test2-literal": ["paper-test2", "--uncertainty=0", "--paper-literal"],
    "paper-test2-setpoints-50hz": ["paper-test2", "--uncertainty=0", "--setpoint-rate", "50"],
    "paper-test1": ["paper-test1"],
    "paper-test1-limited": ["paper-test1", "--rotor-limit", "1.8"],
    "hover": ["hover"],
    "yaw": ["yaw"],
    "yaw-limited": ["yaw", "--rotor-limit", "1.8"],
    "paper-test2-px4": ["paper-test2", "--uncertainty=-0.3,0,0.3", "--controller", "px4"],
    "hover-px4": ["hover", "--controller", "px4"],
    # every controller of the table (fcu.control.controller.CONTROLLERS), with its declared gains
    "compare-paper-test2": ["compare", "paper-test2", "--uncertainty=-0.3,0,0.3", "--rotor-limit", "1.8"],
    "compare-hover": ["compare", "hover", "--uncertainty=-0.3,0,0.3", "--rotor-limit", "1.8"],
    # the same with the tuned presets (fcu/presets/tuned, benchmarks/tuned.py)
    "compare-paper-test2-tuned": ["compare", "paper-test2", "--uncertainty=-0.3,0,0.3", "--rotor-limit", "1.8",
                                  "--gains", "tuned"],
}


def run(names: list[str]) -> int:
    for name in names:
        args = CASES[name] if CASES[name][0] == "compare" else ["fly", *CASES[name], "--no-csv"]
        args = [*args, "--out", str(OUT / name), "--json", str(OUT / f"{name}.json")]
        print("quadfcu", " ".join(args[:-4]), flush=True)
        rc = main(args)
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:] or list(CASES)))
