"""Regenerate the tuned presets (``--gains tuned``) and their figures: runs ``quadfcu tune
CONTROLLER paper-test2 --require paper`` for every controller of the table with the default
budget and seed (rotor limit 1.8x hover, the three uncertainty cases, each flown again with
sensor noise; the same hard requirements for every controller: Table 3's column for the
proposed controller, psi 0.070), copies each .params file to fcu/presets/tuned/ and writes
docs/results/tune/<controller>-paper-test2.{json,png}.

    python benchmarks/tuned.py                 # every controller, 7-13 minutes each here
    python benchmarks/tuned.py anftsmc bs
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from fcu.cli import main
from fcu.control.controller import CONTROLLERS

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "results" / "tune"
PRESETS = ROOT / "fcu" / "presets" / "tuned"


def run(names: list[str]) -> int:
    PRESETS.mkdir(parents=True, exist_ok=True)
    for name in names:
        stem = f"{name}-paper-test2"
        args = ["tune", name, "paper-test2", "--require", "paper", "--out", str(OUT),
                "--json", str(OUT / f"{stem}.json")]
        print("quadfcu", " ".join(args[:3]), flush=True)
        rc = main(args)
        if rc:
            return rc
        shutil.copyfile(OUT / f"{stem}.params", PRESETS / f"{name}.params")
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:] or sorted(CONTROLLERS, key=CONTROLLERS.get)))
