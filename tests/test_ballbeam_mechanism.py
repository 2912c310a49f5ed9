"""The Ball-and-Beam through the mechanism interface: its declaration
(harness/mechanisms/ballbeam/__init__.py: state table with the armature current, the LQR as
the controller hook, left_beam as the failure check, the MuJoCo model and state
mapping) run by the generic runners reproduces the closed-loop pipeline's runs of
the stand (harness.mechanisms.ballbeam.plant, reduced_model.stand) bit for bit.

Both sides integrate the same equations with the same operations: the reduced
models are the same program (reduced_model.rhs_program) in another state order,
RK4 at the same steps under the same held law; MuJoCo is the same model, stepped
by the same number of substeps per control period with the same ctrl. So
equality is exact, not a tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from harness import runs as mr
from harness.mechanisms import get_mechanism
from harness.mechanisms.ballbeam import CONTROL_PERIOD, paper_state
from harness.mechanisms.ballbeam.mujoco_model import SimOptions
from harness.mechanisms.ballbeam.plant import simulate_mujoco
from reduced_model.params import PRESETS
from reduced_model.stand import StandModel, assemble_states
from reduced_model.stand_control import LQRController, design

BB = get_mechanism("ballbeam")
PARAMS = PRESETS["quanser"]
DURATION, SAMPLE = 0.4, 5e-3
DT, STEP = 1.25e-4, 6.25e-5            # the default plant's MuJoCo step and reduced step


@pytest.fixture(scope="module")
def stand():
    eq, des = design(PARAMS, "zero")
    rng = np.random.default_rng(21)
    x5 = eq.state[:5] + np.column_stack([
        rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.4, 0.4, 6),
        rng.uniform(-2, 2, 6), rng.uniform(-0.2, 0.2, 6)])
    z6 = assemble_states(PARAMS, x5)
    # The same states in the engine's order (r, theta, alpha, r_dot, theta_dot, i).
    zg = z6[:, [0, 2, 5, 1, 3, 4]]
    return eq, LQRController(eq, des.K, PARAMS.voltage_limit), z6, zg


def test_declaration_matches_the_stand(stand):
    eq, _, z6, zg = stand
    assert BB.state_names == ("r", "theta", "alpha", "r_dot", "theta_dot", "alpha_dot", "i")
    q, qd, x = BB.nominal_state(PARAMS)
    assert np.array_equal(q, [eq.r, eq.theta, eq.alpha]) and x[0] == eq.i
    # The generic Newton assembly on the engine's constraint closes the loop where the
    # stand's own solver does: alpha to round-off of the chute angle (~1e-16 rad).
    assembled = mr.assemble(BB, PARAMS, zg[:, :2], zg[:, 3:5], actuators=zg[:, 5:])
    np.testing.assert_allclose(assembled[:, 2], zg[:, 2], rtol=0, atol=1e-15)
    law = mr.control_law(BB, PARAMS)
    assert law.control_period == CONTROL_PERIOD
    columns = mr._columns(mr.numeric_model(BB), zg[:, None, :], BB.parameter_vector(PARAMS),
                          False)[:, 0]
    assert np.array_equal(paper_state(columns), z6)
    assert list(BB.failure(PARAMS, np.array([[-1e-9, 0, 0, 0, 0, 0, 0],
                                              [PARAMS.L / 2, 0, 0, 0, 0, 0, 0]]))) == [
        "left_beam", ""]


@pytest.mark.parametrize("form", ["redundant", "multipliers"])
def test_generic_reduced_runs_equal_the_stand_models(stand, form):
    _, controller, z6, zg = stand
    own = StandModel(form, PARAMS).simulate(z6, controller, duration=DURATION,
                                            control_period=CONTROL_PERIOD,
                                            substeps=int(round(CONTROL_PERIOD / STEP)),
                                            sample_period=SAMPLE, integrator="rk4")
    generic = mr.simulate_reduced(BB, form, PARAMS, zg, duration=DURATION,
                                  sample_period=SAMPLE, step=STEP)
    assert np.ptp(own.z[:, :, 2], axis=1).min() > 1e-2          # the wheel moves
    assert np.array_equal(paper_state(generic.z.reshape(-1, 7)).reshape(own.z.shape), own.z)
    assert list(generic.failure) == list(own.failure) == [""] * 6


def test_generic_mujoco_run_equals_the_stand_plant(stand):
    _, controller, z6, zg = stand
    own = simulate_mujoco(PARAMS, z6, controller, duration=DURATION,
                          control_period=CONTROL_PERIOD, sample_period=SAMPLE,
                          options=SimOptions(timestep=DT), nthread=1)
    generic = mr.simulate_mujoco(BB, PARAMS, zg, duration=DURATION, sample_period=SAMPLE,
                                 dt=DT, nthread=1)
    assert np.ptp(own.z[:, :, 2], axis=1).min() > 1e-2
    assert np.array_equal(paper_state(generic.z.reshape(-1, 7)).reshape(own.z.shape), own.z)
    assert list(generic.failure) == list(own.failure) == [""] * 6
    # The generic run also reads the chute's rate from MuJoCo; on the engine's manifold
    # it is B(q) theta_dot (7). MuJoCo's loop is soft (solref tied to 2 dt), so they
    # differ by its velocity-level violation: observed 2.3e-6 rad/s against |alpha_dot| up
    # to 0.88 rad/s; a wrong dependent rate (a sign, a missing term of B) is O(1) of it.
    nm = mr.numeric_model(BB)
    flat = generic.z.reshape(-1, 7)
    w = nm.all_velocities(flat[:, [0, 1, 2, 3, 4, 6]], BB.parameter_vector(PARAMS))
    gap = np.abs(w[:, 2] - flat[:, 5])
    assert gap.max() < 1e-5 * np.abs(flat[:, 5]).max()


#: Four initial states (r, r_dot, theta, theta_dot, i) of the default validate sweep
#: (cases 7, 24, 0, 1): the first two lose the ball on every model within 2 s.
SWEEP_CASES = np.array([
    [0.40616027649900405, -0.009430652818549427, -0.5284462463110686, -0.6085188686847687,
     -0.2672538318465939],
    [0.3936415958288498, 0.024958746499009435, 0.1893930930644273, 3.205650493502617,
     0.2720640675370106],
    [0.36378156954020724, 0.03670924702389167, -0.1647388916462661, -1.083598718047142,
     -0.20048545028823522],
    [0.09604940462987405, -0.018287024906929586, 0.1536982264369725, 1.9626450538635254,
     0.15031541634541842]])


def test_the_stands_validate_comes_out_the_same_through_the_interface():
    """The generic validate (harness.validate) on the stand's declaration alone (its
    region, compared variables and floors, order scales, controller and failure hooks)
    against the stand's own pipeline, on the same four initial states over 2 s.

    Same verdicts and failures, case by case. The numbers agree to round-off, not bit
    for bit: each pipeline closes the loop at t = 0 by the same Newton solve but from
    another start (the nominal state; the closed-form branch), so the initial states
    differ in the last bits, and that is all (measured on 64 cases x 2 s: max
    discrepancies within 2e-6 relative, allowances 1.2e-7, observed orders 1e-7). The
    stand's pipeline notices a lost ball at the next 5 ms sample, the generic one at the
    next 1 ms control period, so the failure times differ by less than a sample period.
    """
    from harness import validate as generic
    from harness.mechanisms.ballbeam.validate import ValidateConfig, run_validation
    models = ("mujoco", "redundant")
    own = run_validation(ValidateConfig(params=PARAMS, params_label="quanser", ics=SWEEP_CASES,
                                        ics_label="test", duration=2.0, models=models))
    config = generic.SweepConfig(mechanism=BB, params=PARAMS, params_label="quanser",
                                    cases=len(SWEEP_CASES), duration=2.0, models=models,
                                    nthread=1)
    q0, v0, x0 = BB.nominal_state(PARAMS)
    nominal = np.array([q0[0], v0[0], q0[1], v0[1], x0[0]])   # the region's axes' order
    assert [a.name for a in config.region] == ["r", "r_dot", "theta", "theta_dot", "i"]
    out = generic.run_cases(config, generic._initial_states(config, SWEEP_CASES - nominal))

    pg, po = out.pairs["mujoco~redundant"], own.pairs["mujoco~redundant"]
    assert list(pg.verdict) == list(po.verdict) == ["consistent"] * 4
    for model in models:
        assert list(out.finest[model].failure) == ["left_beam"] * 2 + [""] * 2, model
        assert list(own.outcomes[model].outcome[:2]) == ["left_beam"] * 2
        lag = out.finest[model].failed_at[:2] - own.outcomes[model].failed_at[:2]
        assert np.all(np.abs(lag) < SAMPLE), (model, lag)
    for name in ("r", "theta", "alpha", "i"):
        g, o = pg.variables[name], po.variables[name]
        np.testing.assert_allclose(g.max, o.max, rtol=1e-5, err_msg=name)
        np.testing.assert_allclose(g.allowance, o.allowance, rtol=1e-6, err_msg=name)
    # Observed orders: with explicit initial states (--ics) the stand's pipeline has no
    # region and scales r by 0.1 m instead of the region's reach (0.2 m here, as the
    # declaration does); that weighting moves them by up to 4e-5. With the same scales
    # (a sampled sweep) they agree to 1e-7 (measured on the 64 cases above).
    np.testing.assert_allclose(out.orders, own.orders, atol=1e-4)
