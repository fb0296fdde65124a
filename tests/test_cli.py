"""The quadfcu command line, run as a user runs it (a real subprocess)."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys

import pytest

QUADFCU = [sys.executable, "-m", "fcu.cli"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(*args, cwd=None, timeout=180):
    return subprocess.run([*QUADFCU, *args], capture_output=True, text=True, cwd=cwd, timeout=timeout)


def test_console_scripts_are_installed():
    assert shutil.which("quadfcu") is not None
    assert shutil.which("quadgcs") is not None


def test_fly_paper_test2_writes_tables_csv_plots_and_json(tmp_path):
    out = tmp_path / "out"
    js = tmp_path / "figures.json"
    proc = run("fly", "paper-test2", "--uncertainty=-0.3,0,0.3", "--out", str(out), "--json", str(js))
    assert proc.returncode == 0, proc.stderr
    assert "paper Table 3" in proc.stdout and "0.0924" in proc.stdout
    data = json.loads(js.read_text())
    assert [c["uncertainty"] for c in data["cases"]] == [-0.3, 0.0, 0.3]
    for case in data["cases"]:
        assert set(case["ise"]) == {"x", "y", "z", "psi"}
        assert all(0.0 < v < 1.0 for v in case["ise"].values())
        for key in ("iae", "max_tilt_rad", "time_at_rotor_limit_s", "peak_rotor_speed_rad_s"):
            assert key in case
    nominal = data["cases"][1]["ise"]
    assert f"{nominal['x']:.4f}" in proc.stdout
    csvs = sorted(out.glob("*.csv"))
    assert len(csvs) == 3
    header = csvs[0].read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "x_m" in header and "w1_rad_per_s" in header
    rows = csvs[0].read_text().splitlines()
    assert len(rows) == 6001  # 100 Hz over 60 s, plus the header
    pngs = sorted(out.glob("*.png"))
    assert {p.stem.split("_", 1)[1] for p in pngs} == {
        "position", "errors", "attitude", "thrust_torques", "rotor_speeds", "adaptive_gains", "path_3d",
    }
    for p in pngs:
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000


def test_help_explains_the_uncertainty_form():
    proc = run("fly", "--help")
    assert proc.returncode == 0
    assert "--uncertainty=-0.3,0,0.3" in proc.stdout
    for option in ("--out", "--json", "--setpoint-rate", "--rotor-limit", "--param"):
        assert option in proc.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["fly", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
        (["fly", "hover", "--uncertainty=-1"], "-100%"),
        (["fly", "hover", "--uncertainty=-1.5,0"], "uncertainty"),
        (["fly", "hover", "--uncertainty=abc"], "not a fraction"),
        (["fly", "hover", "--param", "ATT_R_ALPHA=nan"], "ATT_R_ALPHA must be finite"),
        (["fly", "hover", "--param", "VEH_MASS=-1"], "VEH_MASS"),
        (["fly", "hover", "--param", "NO_SUCH=1"], "unknown parameter 'NO_SUCH'"),
        (["fly", "hover", "--param", "ATT_Y_P=4"], "ATT_Y_P"),
        (["fly", "hover", "--rotor-limit", "0.9"], "--rotor-limit"),
        (["fly", "hover", "--setpoint-rate", "0"], "setpoint-rate"),
        (["fly", "hover", "--controller", "pid"], "invalid choice: 'pid'"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(tmp_path, args, needle):
    proc = run(*args, "--out", str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_scenarios_and_params_listings():
    proc = run("scenarios")
    assert proc.returncode == 0
    for name in ("paper-test1", "paper-test2", "hover", "yaw"):
        assert name in proc.stdout
    proc = run("params")
    assert proc.returncode == 0
    assert "ATT_R_ALPHA" in proc.stdout and "20.222" in proc.stdout


def test_every_package_is_in_the_distribution():
    """A non-editable install must carry every subpackage (fcu.mavlink among them)."""
    import tomllib
    from pathlib import Path

    from setuptools import find_packages

    root = Path(__file__).resolve().parents[1]
    config = tomllib.loads((root / "pyproject.toml").read_text())
    include = config["tool"]["setuptools"]["packages"]["find"]["include"]
    found = set(find_packages(where=str(root), include=include))
    on_disk = {str(p.parent.relative_to(root)).replace("/", ".") for p in root.glob("*/**/__init__.py")}
    on_disk = {name for name in on_disk if not name.startswith(("tests", "build", "."))}
    assert on_disk <= found, on_disk - found
    assert "fcu.mavlink" in found


def test_fly_and_serve_take_the_controller_by_name(tmp_path):
    js = tmp_path / "px4.json"
    proc = run("fly", "hover", "--controller", "px4", "--duration", "3", "--no-plots", "--no-csv", "--out",
               str(tmp_path), "--json", str(js))
    assert proc.returncode == 0, proc.stderr
    data = json.loads(js.read_text())
    assert data["params_changed"]["CTL_TYPE"] == 1 and data["cases"][0]["controller"] == "px4"
    from .mavclient import served

    with served("--controller", "px4", speed=1.0) as (client, _proc):
        client.mav.param_request_read_send(1, 1, b"CTL_TYPE", -1)
        value = client.recv("PARAM_VALUE", 5.0, lambda m: m.param_id == "CTL_TYPE")
        assert value is not None and struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 1


def test_compare_flies_every_controller_beside_table_3(tmp_path):
    js = tmp_path / "compare.json"
    proc = run("compare", "paper-test2", "--duration", "12", "--out", str(tmp_path), "--json", str(js))
    assert proc.returncode == 0, proc.stderr
    assert "ISE (eq 79) by controller" in proc.stdout and "paper GFTSMC" in proc.stdout
    data = json.loads(js.read_text())
    names = ["anftsmc", "px4", "bs", "ismc", "2smc", "gftsmc"]
    assert data["controllers"] == names
    got = {(c["controller"], c["uncertainty"]) for c in data["cases"]}
    assert got == {(name, u) for name in names for u in (-0.3, 0.0, 0.3)}
    assert set(data["paper_table3"]) == {"proposed", "2-SMC", "GFTSMC"}
    for case in data["cases"]:
        assert case["ise"]["x"] > 0 and "FAILSAFE" not in case["status_seen"] and case["chattering"]["u1"] > 0
    # the same flights as fly makes them
    fly_js = tmp_path / "fly.json"
    assert run("fly", "paper-test2", "--duration", "12", "--controller", "px4", "--no-plots", "--no-csv", "--out",
               str(tmp_path / "fly"), "--json", str(fly_js)).returncode == 0
    fly = {c["uncertainty"]: c["ise"] for c in json.loads(fly_js.read_text())["cases"]}
    assert all(c["ise"] == fly[c["uncertainty"]] for c in data["cases"] if c["controller"] == "px4")
    assert sorted(p.name for p in tmp_path.glob("paper-test2_nominal_*.png"))  # the overlaid plots
    bad = run("compare", "hover", "--controllers", "anftsmc,pid", "--out", str(tmp_path))
    assert bad.returncode == 2 and "unknown controller 'pid'" in bad.stderr


def test_fly_seed_seeds_the_sensor_noise(tmp_path):
    """--seed is the sensor noise's seed as its help says: the same seed flies the same
    flight, another seed another one."""
    def ise(seed: str) -> dict:
        js = tmp_path / f"fly-{seed}.json"
        proc = run("fly", "hover", "--noise", "1", "--seed", seed, "--duration", "2", "--no-plots", "--no-csv",
                   "--out", str(tmp_path / seed), "--json", str(js))
        assert proc.returncode == 0, proc.stderr
        return json.loads(js.read_text())["cases"][0]["ise"]

    first = ise("3")
    assert ise("3") == first
    assert ise("4") != first
