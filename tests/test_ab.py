"""The interleaved comparison (benchmarks/ab.py): a revision exported by git is the tree its
flights import (ahead of the installed project), and a revision git does not know is refused
with a message. (Its flights are benchmarks/sitl.py's, flown by the tests of the harness.)"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# loaded by its path: the benchmarks' folder is not put on sys.path (its module names are plain words)
_spec = importlib.util.spec_from_file_location("benchmarks_ab", ROOT / "benchmarks" / "ab.py")
assert _spec is not None and _spec.loader is not None
ab = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ab)


def test_an_exported_revision_is_the_tree_its_flights_import(tmp_path):
    tree = ab.export("HEAD", tmp_path)
    assert tree != ROOT and (tree / "benchmarks" / "sitl.py").is_file()
    assert ab.export(".", tmp_path) == ROOT
    probe = f"import sys; sys.path[:0] = [{str(tree)!r}]; import fcu, groundstation; print(fcu.__file__); " \
            "print(groundstation.__file__)"
    done = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert all(Path(line).is_relative_to(tree) for line in done.stdout.splitlines()), done.stdout


def test_a_revision_git_does_not_know_is_refused_with_a_message():
    done = subprocess.run([sys.executable, "benchmarks/ab.py", "no-such-revision", "HEAD", "--rounds", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert "cannot export 'no-such-revision'" in done.stderr and "Traceback" not in done.stderr
