"""Declared parameters (fcu.control.params) and the airframe's validation (sim.vehicle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.control.params import DEFAULTS, N_P, SPEC_BY_NAME, SPECS, P, ParamSet
from sim.errors import ConfigError
from sim.vehicle import PAPER_VEHICLE, Vehicle


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_default_is_float32_exact_and_in_range(spec):
    v = spec.default
    assert isinstance(v, float)
    assert float(np.float32(v)) == v
    assert float(np.float32(spec.minimum)) == spec.minimum
    assert float(np.float32(spec.maximum)) == spec.maximum
    assert spec.minimum <= v <= spec.maximum
    assert spec.minimum < spec.maximum or "compatibility only" in spec.meaning  # fixed values are read-only
    if spec.integer:
        assert v == round(v)


def test_names_are_short_unique_and_laid_out_in_order():
    names = [spec.name for spec in SPECS]
    assert all(1 <= len(n) <= 16 for n in names), [n for n in names if len(n) > 16]
    assert all(n.isascii() and n == n.upper() for n in names)
    assert len(set(names)) == len(names) == N_P
    assert [int(P[n]) for n in names] == list(range(N_P))
    np.testing.assert_array_equal(DEFAULTS.to_array(), [s.default for s in SPECS])


def test_vehicle_defaults_are_table_1():
    table1 = {
        "VEH_MASS": 0.5,
        "VEH_JX": 0.00485,
        "VEH_JY": 0.00485,
        "VEH_JZ": 0.00881,
        "VEH_ARM": 0.24,
        "VEH_B": 2.92e-6,
        "VEH_D": 1.12e-7,
        "VEH_JR": 6e-5,
        "VEH_G": 9.81,
    }
    for name, value in table1.items():
        assert DEFAULTS[name] == float(np.float32(value))
        assert DEFAULTS[name] == pytest.approx(value, rel=6e-8)
    assert DEFAULTS["VEH_MASS"] == PAPER_VEHICLE.mass_kg
    assert DEFAULTS["VEH_B"] == PAPER_VEHICLE.thrust_coeff_n_s2


def _refused(values, *names):
    with pytest.raises(ConfigError) as info:
        ParamSet(values)
    for name in names:
        assert name in str(info.value), str(info.value)
    return str(info.value)


def test_paramset_refuses_a_nan_or_infinite_gain():
    _refused({"ATT_R_ALPHA": math.nan}, "ATT_R_ALPHA")
    _refused({"POS_Z_K1": math.inf}, "POS_Z_K1")


def test_paramset_refuses_out_of_range_values():
    spec = SPEC_BY_NAME["ATT_P_RHO"]
    _refused({"ATT_P_RHO": spec.maximum * 2.0}, "ATT_P_RHO")
    _refused({"ATT_P_RHO": spec.minimum / 2.0}, "ATT_P_RHO")
    _refused({"ATT_Y_NU": -1.0}, "ATT_Y_NU")
    _refused({"SAF_TILT_MAX": 2.0}, "SAF_TILT_MAX")
    # the ends of the range are accepted
    assert ParamSet({"ATT_P_RHO": spec.maximum})["ATT_P_RHO"] == spec.maximum
    assert ParamSet({"ATT_P_RHO": spec.minimum})["ATT_P_RHO"] == spec.minimum


def test_paramset_refuses_unknown_names_and_non_numbers():
    _refused({"ATT_R_ALPHAX": 1.0}, "ATT_R_ALPHAX")
    _refused({"ATT_R_ALPHA": "20"}, "ATT_R_ALPHA")
    _refused({"ATT_BOUNDED": True}, "ATT_BOUNDED")
    _refused({"ATT_R_P": 3.5}, "ATT_R_P")  # an integer parameter


@pytest.mark.parametrize("axis", ["R", "P", "Y"])
def test_paramset_refuses_bad_terminal_exponents(axis):
    p, q = f"ATT_{axis}_P", f"ATT_{axis}_Q"
    _refused({p: 4.0}, p)  # even p
    _refused({q: 6.0, p: 3.0}, q)  # even q
    _refused({p: 5.0}, p, q)  # p == q
    _refused({p: 7.0, q: 5.0}, p, q)  # p > q
    ok = ParamSet({p: 5.0, q: 7.0})
    assert (ok[p], ok[q]) == (5.0, 7.0)


def test_paramset_refuses_inverted_mixer_limits():
    _refused({"MIX_W_MIN": 900.0, "MIX_W_MAX": 800.0}, "MIX_W_MAX")


def test_paramset_replace_validates_and_keeps_the_rest():
    changed = DEFAULTS.replace(ATT_R_ALPHA=10.0)
    assert changed["ATT_R_ALPHA"] == 10.0
    assert DEFAULTS["ATT_R_ALPHA"] == SPEC_BY_NAME["ATT_R_ALPHA"].default  # immutable
    assert all(changed[n] == DEFAULTS[n] for n in DEFAULTS if n != "ATT_R_ALPHA")
    with pytest.raises(ConfigError, match="ATT_R_ALPHA"):
        DEFAULTS.replace(ATT_R_ALPHA=math.nan)


def test_vehicle_refuses_a_negative_mass():
    with pytest.raises(ConfigError, match="mass_kg"):
        Vehicle(mass_kg=-1)
    with pytest.raises(ConfigError, match="jz_kg_m2"):
        Vehicle(jz_kg_m2=math.nan)
    with pytest.raises(ConfigError, match="motor_tau_s"):
        Vehicle(motor_tau_s=-0.01)
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize("fraction", [-1.0, -1.5, math.nan, math.inf])
def test_uncertainty_at_or_below_minus_100_percent_is_refused(fraction):
    with pytest.raises(ConfigError):
        Vehicle().with_uncertainty(fraction)


@pytest.mark.parametrize("fraction", [-0.3, 0.3])
def test_uncertainty_scales_mass_and_inertia(fraction):
    base = Vehicle()
    v = base.with_uncertainty(fraction)
    k = 1.0 + fraction
    for name in ("mass_kg", "jx_kg_m2", "jy_kg_m2", "jz_kg_m2"):
        assert getattr(v, name) == pytest.approx(getattr(base, name) * k, rel=1e-15)
        assert getattr(v, name) != getattr(base, name)
    for name in ("arm_m", "thrust_coeff_n_s2", "drag_coeff_n_m_s2", "rotor_inertia_kg_m2", "gravity_m_s2"):
        assert getattr(v, name) == getattr(base, name)
    if fraction == -0.3:
        assert v.mass_kg == pytest.approx(0.35, rel=1e-7)
        assert v.jx_kg_m2 == pytest.approx(0.7 * 0.00485, rel=1e-7)


# -- parameter files: one reader for quadfcu serve --params and quadgcs params load ----------------------

def test_a_params_file_means_the_same_to_the_vehicle_and_the_ground_station(tmp_path):
    from fcu.paramfile import params_file_text, read_params_file
    from fcu.serve import load_params_file
    from sim.errors import ConfigError

    # as QGroundControl saves it on Windows: a byte-order mark, CRLF line ends
    saved = tmp_path / "qgc.params"
    text = params_file_text([("MPC_XY_CRUISE", 3.5, 9), ("CF_ENABLE", 1, 6)], 1, 1, ["Onboard parameters", ""])
    saved.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    assert [(e.name, e.value) for e in read_params_file(saved)] == [("MPC_XY_CRUISE", 3.5), ("CF_ENABLE", 1.0)]
    params = load_params_file(str(saved))
    assert params["MPC_XY_CRUISE"] == 3.5 and params["CF_ENABLE"] == 1
    for bad, needle in (("MPC_XY_CRUISE inf\n", "line 1, field value of MPC_XY_CRUISE: must be finite"),
                        ("# only a comment\n", "no parameters in the file"),
                        ("1\t1\tMPC_XY_CRUISE\n", "line 1: expected 'SYS COMP NAME VALUE TYPE'"),
                        ("\n\nMPC_XY_CRUISE fast\n", "line 3, field value of MPC_XY_CRUISE: not a number")):
        path = tmp_path / "bad.params"
        path.write_text(bad)
        with pytest.raises(ConfigError) as ground:
            read_params_file(path)
        with pytest.raises(ConfigError) as vehicle:
            load_params_file(str(path))
        assert needle in str(ground.value)
        assert str(vehicle.value) == f"--params {ground.value}"  # the same words, under the option's name
