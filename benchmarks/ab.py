"""Two trees of the project compared on ``benchmarks/sitl.py``'s flight, interleaved.

On a shared or throttled machine one tree's five runs and another's five a minute later
differ by more than most changes do. Here the trees take turns: each round runs each
tree's flight in a fresh process (a warm-up flight, then ``--runs`` timed ones), so a drift
of the machine falls on both alike. Prints each tree's median, best and worst factor over
all its runs, the ratio of the medians, and the reference loop's time
(``sum(range(10000))``, the machine's state) before and after.

    python benchmarks/ab.py REV_A REV_B [--rounds 3] [--runs 3] [--rates normal|onboard] [--case offboard|mission]

A revision is anything ``git`` names (``HEAD~1``, a branch, a commit), or ``.`` for the
working tree as it is, uncommitted changes included. A revision's tree is exported to a
temporary folder (``git archive``) and imported from there ahead of the installed project.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tarfile
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_FLIGHTS = """
import json, sys
sys.path[:0] = [{tree!r}, {tree!r} + '/benchmarks']
import sitl
run = sitl.one_run if {case!r} == 'offboard' else sitl.one_mission_run
run(False, {rates!r})
print(json.dumps([run(False, {rates!r})['realtime_factor'] for _ in range({runs})]))
"""


def export(rev: str, into: Path) -> Path:
    """The project's tree at ``rev`` as files under ``into`` (``.``: the working tree itself)."""
    if rev == ".":
        return ROOT
    out = into / rev.replace("/", "_").replace("~", "-").replace("^", "-")
    out.mkdir(parents=True)
    archive = into / f"{out.name}.tar"
    done = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", "-o", str(archive), rev],
                          capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"ab: git cannot export {rev!r}: {done.stderr.strip()}")
    with tarfile.open(archive) as tar:  # (git's own archive; the "data" filter where tarfile has it)
        if hasattr(tarfile, "data_filter"):
            tar.extractall(out, filter="data")
        else:
            tar.extractall(out)
    return out


def reference_us() -> float:
    """The reference loop's best time (us), as ``python -m timeit "sum(range(10000))"`` gives it."""
    timer = timeit.Timer("sum(range(10000))")
    number, _ = timer.autorange()
    return min(timer.repeat(5, number)) / number * 1e6


def flights(tree: Path, rates: str, case: str, runs: int) -> list[float]:
    code = _FLIGHTS.format(tree=str(tree), rates=rates, case=case, runs=runs)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tempfile.gettempdir())
    if done.returncode:
        raise SystemExit(f"ab: the flights of {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("revs", nargs=2, metavar="REV", help="two git revisions, or . for the working tree")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--runs", type=int, default=3, help="timed flights per tree and round")
    parser.add_argument("--rates", choices=["normal", "onboard"], default="normal")
    parser.add_argument("--case", choices=["offboard", "mission"], default="offboard")
    parser.add_argument("--json", action="store_true", help="end with a JSON line of the figures")
    args = parser.parse_args()
    if args.rounds < 1 or args.runs < 1:
        parser.error("--rounds and --runs must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        trees = {rev: export(rev, Path(tmp)) for rev in args.revs}
        before = reference_us()
        factors: dict[str, list[float]] = {rev: [] for rev in args.revs}
        for i in range(args.rounds):
            for rev, tree in trees.items():
                got = flights(tree, args.rates, args.case, args.runs)
                factors[rev] += got
                print(f"round {i + 1}, {rev}: " + ", ".join(f"{f:.1f}x" for f in got), flush=True)
        after = reference_us()
    medians = {rev: statistics.median(v) for rev, v in factors.items()}
    for rev, v in factors.items():
        print(f"{rev}: median {medians[rev]:.1f}x (best {max(v):.1f}x, worst {min(v):.1f}x, {len(v)} flights)")
    a, b = args.revs
    print(f"{b} / {a}: {medians[b] / medians[a]:.3f} (medians); reference loop {before:.0f} us before, "
          f"{after:.0f} us after")
    if args.json:
        print(json.dumps({"medians": medians, "factors": factors, "ratio": medians[b] / medians[a],
                          "reference_us": [before, after], "rates": args.rates, "case": args.case}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
