"""The battery model and its failsafe in lock-step over real UDP with pymavlink's codec: a
hover's time to the critical level against the model's closed-form time, the voltage and
level reported (SYS_STATUS, BATTERY_STATUS), COM_LOW_BAT_ACT's actions, and the injected
"battery wrong" failure."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcu.control import closed_loop
from fcu.vehicle.battery import hover_time_s
from fcu.vehicle.failures import FailureType, FailureUnit
from fcu.vehicle.modes import Mode
from fcu.vehicle.simvehicle import SimVehicle
from sim.battery import BAT, drain
from sim.state import X

from .lockstep import M, Rig

RATES = {"SYS_STATUS": 2.0, "BATTERY_STATUS": 2.0}
SMALL = {"BAT1_CAPACITY": 300.0}  # mAh: a hover of about two minutes


def rig_with(**params):
    r = Rig(rates=RATES)
    for name, value in {**SMALL, **params}.items():
        r.vehicle.set_param(name, value)
    return r


def test_a_hover_reaches_the_critical_level_at_the_models_time():
    rig = rig_with()
    try:
        p = rig.vehicle.params
        full = rig.gcs.last("SYS_STATUS")
        assert full.voltage_battery / 1000 == pytest.approx(p["BAT1_N_CELLS"] * p["BAT1_V_CHARGED"], abs=0.05)
        rig.take_off(5.0 + 488.0)
        assert rig.until(lambda: rig.vehicle.battery.remaining < p["BAT_CRIT_THR"], 400.0, dt=0.5)
        t_crit = rig.vehicle.t_s
        expected = hover_time_s(p, p["BAT_CRIT_THR"])
        assert t_crit == pytest.approx(expected, rel=0.10), (t_crit, expected)
        status = rig.gcs.last("SYS_STATUS")
        battery = rig.gcs.last("BATTERY_STATUS")
        v_crit = p["BAT1_N_CELLS"] * (p["BAT1_V_EMPTY"] + (p["BAT1_V_CHARGED"] - p["BAT1_V_EMPTY"]) * 0.07)
        assert status.voltage_battery / 1000 == pytest.approx(v_crit, abs=0.3)  # (less the I R drop)
        assert status.battery_remaining <= 8 and battery.battery_remaining <= 8
        hover_a = (p["BAT_P_HOVER"] + p["BAT_P_AVIONICS"]) / (status.voltage_battery / 1000)
        assert status.current_battery / 100 == pytest.approx(hover_a, rel=0.05)
        assert battery.current_consumed == pytest.approx(0.93 * p["BAT1_CAPACITY"], rel=0.02)
        assert "battery low" in "".join(rig.gcs.texts())
    finally:
        rig.close()


@pytest.mark.parametrize("action, mode", [(0, Mode.HOLD), (2, Mode.LAND), (3, Mode.RTL)])
def test_com_low_bat_act_at_the_critical_level(action, mode):
    rig = rig_with(COM_LOW_BAT_ACT=action, BAT1_CAPACITY=60.0)
    try:
        rig.take_off(5.0 + 488.0)
        p = rig.vehicle.params
        assert rig.until(lambda: rig.vehicle.battery.remaining < p["BAT_CRIT_THR"], 200.0, dt=0.2)
        rig.step(0.2)
        assert rig.vehicle.commander.mode is mode
        text = "".join(rig.gcs.texts())
        assert "battery critical" in text
        if action == 3:
            assert "returning" in text
    finally:
        rig.close()


def test_an_injected_wrong_battery_triggers_the_failsafe():
    rig = rig_with(COM_LOW_BAT_ACT=2, SYS_FAILURE_EN=1)
    try:
        rig.take_off(5.0 + 488.0)
        ack = rig.command(M.MAV_CMD_INJECT_FAILURE, int(FailureUnit.SYSTEM_BATTERY), int(FailureType.WRONG), 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        rig.step(0.5)
        assert rig.vehicle.commander.mode is Mode.LAND
        assert rig.gcs.last("BATTERY_STATUS").battery_remaining == int(round((0.07 - 0.01) * 100))
    finally:
        rig.close()


@settings(max_examples=200, deadline=None)
@given(speeds=st.tuples(*[st.floats(0.0, 1500.0)] * 4), consumed=st.floats(0.0, 6000.0),
       r_cell=st.sampled_from([0.0, 0.005, 0.2]), dt=st.floats(0.0, 0.05))
def test_the_compiled_loop_books_the_battery_as_the_model_does_in_python(speeds, consumed, r_cell, dt):
    """The compiled loop's booking at a slot's end (no ticks flown: the rotors as they are)
    gives the very numbers of the model run as Python: every branch (no resistance, a pack
    that cannot give the power asked, rotors at rest)."""
    v = SimVehicle()
    v.set_param("BAT1_R_INTERNAL", r_cell)
    v.x[X.W1 : X.W4 + 1] = speeds
    v.bat[BAT.CONSUMED_MAH] = consumed
    expected = v.bat.copy()
    drain(expected, *speeds, dt)  # the model in plain Python
    closed_loop.fly_target(v.x, v.vp, v.dp, v.cp, v.cs, v.sh, v.target, v.lim, v.t_s, 1e-3, 0, v.ref, v.last_v,
                           v.status, v.bat, dt)
    assert v.bat.tolist() == expected.tolist()
    before = v.bat.copy()
    closed_loop.fly_target(v.x, v.vp, v.dp, v.cp, v.cs, v.sh, v.target, v.lim, v.t_s, 1e-3, 0, v.ref, v.last_v,
                           v.status, v.bat, -1.0)  # (not a slot's end: no booking)
    assert v.bat.tolist() == before.tolist()
