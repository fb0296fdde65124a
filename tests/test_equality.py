"""The compiled kernels against their plain-Python twins, and the batch against single flights."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.control import controller
from fcu.control.closed_loop import L
from fcu.control.controller import CONTROLLERS, CS, Status
from fcu.control.params import ATT_BASE, ATT_OFFSET, DEFAULTS
from fcu.lab.flight import fly_batch, fly_scenario
from sim import scenarios
from sim.disturbance import Disturbance
from sim.jit import plain
from sim.state import N_R, N_S, N_X, X

from .flights import switching_scenario


def _limited(s):
    return s.replace(vehicle=s.vehicle.with_rotor_limits(1.8))


@pytest.mark.parametrize("ctl_type", sorted(CONTROLLERS.values()), ids=sorted(CONTROLLERS, key=CONTROLLERS.get))
def test_compiled_equals_plain_over_a_switching_flight(ctl_type):
    scenario = _limited(switching_scenario(5.0))
    # the hover-thrust estimator on: it runs in the air and holds on the ground
    params = DEFAULTS.matching(scenario.vehicle).replace(CTL_TYPE=ctl_type, HTE_WN=30.0)
    fast = fly_scenario(scenario, params)
    slow = fly_scenario(scenario, params, compiled=False)
    # the flight exercises what it should: yaw cut by the mixer (the integral frozen), the ground; for
    # the ANFTSMC also roll-pitch cuts or a shifted collective, and both branches of varpi
    assert Status.YAW_CUT in fast.status_seen
    assert Status.ON_GROUND in fast.status_seen
    if ctl_type == 0:
        assert Status.COLLECTIVE_SHIFTED in fast.status_seen or Status.ROLL_PITCH_CUT in fast.status_seen
        rho = DEFAULTS["ATT_R_RHO"]
        e_psi = np.abs(fast.log[:, L.PSI_D] - fast.log[:, L.PSI])
        assert np.any(e_psi > rho) and np.any((e_psi < rho) & (e_psi > 0))
    assert np.max(np.abs(fast.log - slow.log)) < 1e-9
    assert fast.status_seen == slow.status_seen
    for axis in ("x", "y", "z", "psi"):
        assert fast.ise[axis] == pytest.approx(slow.ise[axis], rel=1e-9, abs=1e-12)


def _random_controller_state(rng, cp):
    cs = controller.new_state()
    sample = np.zeros(N_S)
    controller.arm(cp, cs, sample, 0.0, False)
    cs[CS.A_HAT : CS.A_HAT + 9] = rng.uniform(0.0, 2.0, 9)
    cs[CS.CF_PHI : CS.CF_DTHETA + 1] = rng.uniform(-0.3, 0.3, 4)
    cs[CS.W1 : CS.W4 + 1] = rng.uniform(400.0, 900.0, 4)
    cs[CS.NABLA_Z] = rng.uniform(5.0, 15.0)
    cs[CS.PHI_D] = rng.uniform(-0.3, 0.3)
    cs[CS.THETA_D] = rng.uniform(-0.3, 0.3)
    cs[CS.TICK] = rng.integers(0, 1000)
    cs[CS.VI_X : CS.LAW_RATE_PSI + 1] = rng.uniform(-0.5, 0.5, CS.LAW_RATE_PSI - CS.VI_X + 1)
    cs[CS.HTE_VZ] = rng.uniform(-1.0, 1.0)
    cs[CS.HTE_GAIN] = rng.uniform(0.6, 1.6)
    cs[CS.U1_ACH] = rng.uniform(0.0, 15.0)
    mode = int(rng.integers(0, 4))  # the attitude input: off, attitude, thrust, both
    if mode:
        controller.command_attitude(cp, cs, mode, *rng.uniform(-0.5, 0.5, 2), *rng.uniform(-1.0, 1.0, 2),
                                    rng.uniform(0.0, 15.0))
    return cs


def test_tick_by_tick_from_random_states():
    """One controller tick and one plant step from random states: compiled == plain."""
    rng = np.random.default_rng(7)
    from sim import dynamics

    ctl_plain = plain("fcu.control.controller")
    dyn_plain = plain("sim.dynamics")
    kinds = ("none", "paper", "wind", "gusts")
    disturbances = [Disturbance(kind=k, wind_m_s=(1.0, -2.0, 0.3)).to_array() for k in kinds]
    from sim.vehicle import PAPER_VEHICLE

    vehicle = PAPER_VEHICLE.with_rotor_limits(1.8)
    for case in range(300):
        params = DEFAULTS.matching(vehicle) if case % 2 else DEFAULTS
        if case % 5 == 0:
            params = params.replace(POS_RATE_HZ=250.0, DEC_YAW_MEAS=1)
        if case % 3 == 1:
            params = params.replace(CTL_TYPE=1, MC_ROLLRATE_D=0.02, MPC_Z_VEL_D_ACC=0.1)  # the cascade, D terms on
        elif case % 3 == 2:  # the comparison's laws in turn, BS with its integral on
            params = params.replace(CTL_TYPE=2 + (case // 3) % 4, BS_XY_LAM=0.5, BS_RP_LAM=2.0)
        if case % 4 == 3:
            params = params.replace(HTE_WN=40.0, HTE_ZETA=0.8)
        cp = params.to_array()
        cs = _random_controller_state(rng, cp)
        sample = np.empty(N_S)
        sample[:] = rng.normal(0.0, 1.0, N_S) * np.array([0.3, 1.0, 0.3, 1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 1.0])
        sample[X.PSI] = rng.uniform(-np.pi, np.pi)
        ref = rng.normal(0.0, 1.0, N_R)
        if case % 7 == 0:
            sample[:] = sample * 1e-3  # small errors: the other branch of varpi
            ref[:] = ref * 1e-3
        cs2 = cs.copy()
        w1 = np.zeros(4)
        w2 = np.zeros(4)
        st1 = controller.tick(cp, cs, sample, ref, 1e-3, w1)
        st2 = ctl_plain.tick(cp, cs2, sample, ref, 1e-3, w2)
        assert st1 == st2
        np.testing.assert_allclose(w1, w2, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(cs, cs2, rtol=1e-9, atol=1e-9)
        x = np.zeros(N_X)
        x[:12] = sample[:12]
        x[X.PZ] = abs(x[X.PZ]) + 1.0
        x[X.W1 : X.W4 + 1] = rng.uniform(300.0, 900.0, 4)
        vp = (vehicle if case % 3 == 0 else PAPER_VEHICLE).to_array()
        vp[11] = 0.02 if case % 4 == 0 else 0.0  # motor lag on some cases
        dp = disturbances[case % 4]
        xa = x.copy()
        xb = x.copy()
        dynamics.plant_step(xa, 0.37, 1e-3, w1, vp, dp, np.empty(12))
        dyn_plain.plant_step(xb, 0.37, 1e-3, w1, vp, dp, np.empty(12))
        np.testing.assert_allclose(xa, xb, rtol=1e-9, atol=1e-9)


def test_attitude_blocks_line_up():
    """The compiled controller finds each axis' gains at the same offsets."""
    for base in ATT_BASE:
        for field, offset in ATT_OFFSET.items():
            name = DEFAULTS_NAMES[base + offset]
            assert name.endswith("_" + field)


DEFAULTS_NAMES = list(DEFAULTS)


def test_batch_equals_single():
    base = scenarios.get("paper-test2")
    cases = [
        base.replace(uncertainty=-0.3),
        base.replace(uncertainty=0.3, disturbance=Disturbance(kind="none")),
        base.replace(uncertainty=0.1, disturbance=Disturbance(kind="wind", wind_m_s=(2.0, 1.0, 0.0))),
        _limited(base.replace(disturbance=Disturbance(kind="gusts", seed=4))),
    ]
    params = [DEFAULTS, DEFAULTS, DEFAULTS.replace(POS_RATE_HZ=200.0), DEFAULTS.matching(cases[3].vehicle)]
    batch = fly_batch(cases, params, duration_s=4.0)
    for i, (scenario, p) in enumerate(zip(cases, params)):
        single = fly_scenario(scenario, p, duration_s=4.0, noise_seed=i)
        for axis in ("x", "y", "z", "psi"):
            assert batch.metrics[i]["ise"][axis] == pytest.approx(single.ise[axis], rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(batch.final_states[i], single.final_state, rtol=1e-9, atol=1e-9)
    # the cases really differ
    assert len({round(m["ise"]["x"], 9) for m in batch.metrics}) == len(cases)


def test_the_kernel_cache_depends_on_what_the_kernels_compile_in():
    from sim.jit import kernel_sources

    sources = set(kernel_sources())
    # the kernel modules, and the layouts and constants they import (compiled in as numbers)
    assert {"fcu/control/controller.py", "fcu/control/mixer.py", "fcu/control/position.py", "fcu/control/attitude.py",
            "fcu/control/cmdfilter.py", "fcu/control/shaping.py", "fcu/control/closed_loop.py", "sim/dynamics.py",
            "fcu/control/params.py", "sim/state.py", "sim/vehicle.py", "sim/errors.py", "sim/jit.py"} <= sources
    # the compiled state streams and the frame conversions they compile in
    assert {"fcu/mavlink/statestreams.py", "fcu/frames.py"} <= sources
    # nothing else of the vehicle logic, the MAVLink edge or the command line: editing them recompiles nothing
    assert not [s for s in sources if s.startswith(("fcu/vehicle/", "fcu/mavlink/", "fcu/lab/"))
                and s != "fcu/mavlink/statestreams.py"]
    assert "fcu/cli.py" not in sources
