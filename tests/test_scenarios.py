"""Scenarios on the nonlinear plant (quadmodel.simulation.scenarios): the references and
tables of ch. 11.7, batching several controllers in one simulation, and the lambda sweeps
of ch. 12.1 with Table 14.4's residuals."""

import math

import numpy as np
import pandas as pd
import pytest

from quadmodel.control.pid import PIDController
from quadmodel.simulation import platform, scenarios
from quadmodel.studies import campaign
from quadmodel.simulation.scenarios import ScenarioError
from quadmodel.simulation.simulate import MixedBatch, SimulationError, simulate


def test_ch11_references():
    r10, r11 = scenarios.fig_11_10_reference, scenarios.fig_11_11_reference
    assert np.allclose(r10(0.0), [0, 0, -1, 0]) and np.allclose(r10(4.0), [1, 0, -1, 0])
    assert np.allclose(r10(9.99), [1, 0, -1, 0]) and np.allclose(r10(10.0), [1, 1, -1, 0])
    assert np.allclose(r11(2.99), [0, 0, -1, 0]) and np.allclose(r11(3.0), [0, 0, -1, 1])
    assert np.allclose(r11(8.0), [1, 0, -1, 1]) and np.allclose(r11(12.0), [1, 1, -1, 1])


def test_ch11_table_on_the_nonlinear_model(p, design):
    """ch. 11.7 on the nonlinear plant, noise off (measured: x and y rise 1.00 s, overshoot
    10.3 %, z rise 0.54 s, overshoot 24 %, the yaw step rises in 0.67 s and settles in
    1.23 s; the 1-m x step pitches to -0.16 and +0.10 rad). The x and y steps end ~2 cm
    beyond the reference (the slow integrator), so against the reference they have not
    settled within 2 % in 6 s; against the last sample of the window they have."""
    sims = scenarios.ch11_simulations(p, design, substeps=2)
    tab = scenarios.table_11_1(sims).set_index(["case", "axis"])
    zero = tab.loc["Fig. 11.10 (yaw 0)"]
    assert zero.loc[["x", "y"], "rise_time"].tolist() == pytest.approx([1.0, 1.0], abs=0.02)
    assert zero.loc[["x", "y"], "overshoot"].tolist() == pytest.approx([10.3, 10.4], abs=0.3)
    assert zero.loc["z", "overshoot"] == pytest.approx(24.1, abs=0.5)
    turned = tab.loc["Fig. 11.11 (yaw 1 rad)"]
    # ch. 11.7.2: at psi = 1 the x and y responses are those of psi = 0.
    assert turned.loc[["x", "y"], "overshoot"].tolist() == pytest.approx(
        zero.loc[["x", "y"], "overshoot"].tolist(), abs=0.1)
    assert turned.loc["psi", "rise_time"] == pytest.approx(0.67, abs=0.02)
    assert turned.loc["psi", "settled"]
    lo, hi = scenarios.pitch_actuation(sims)
    assert lo == pytest.approx(-0.162, abs=0.005) and hi == pytest.approx(0.101, abs=0.005)
    window = scenarios.table_11_1(sims, final="window").set_index(["case", "axis"])
    assert window.loc[("Fig. 11.10 (yaw 0)", "x"), "settled"]
    assert 2.5 < window.loc[("Fig. 11.10 (yaw 0)", "x"), "settling_time"] < 4.0


def test_mixed_batch_equals_separate_simulations(p, design):
    """PID and LQ runs in one call equal each simulated alone (same run indices, so the
    same noise): bit for bit."""
    refs = [campaign.flight_tests()[6].reference, campaign.flight_tests()[3].reference]
    factories = scenarios.make_controllers(p, design)
    jobs = [("LQ", refs[0], 61), ("PID", refs[1], 30), ("LQ", refs[1], 31)]
    kw = dict(params=p, position=scenarios.HOVER, seed=3, substeps=1)
    both = scenarios.run_batch(jobs, 0.5, factories, **kw)
    for k, (name, ref, run) in enumerate(jobs):
        alone = simulate(factories[name](), ref, 0.5, runs=[run], battery=True, **kw)
        assert np.array_equal(both.x[k], alone.x[0]) and np.array_equal(both.u[k], alone.u[0])
    with pytest.raises(SimulationError, match="cover"):
        MixedBatch([(PIDController(), [0, 2])])


def test_constant_references_are_passed_as_arrays(p, design):
    """Hover references go to simulate as one array: same numbers as the callable route."""
    factories = scenarios.make_controllers(p, design)
    ref = campaign.flight_tests()[2].reference
    assert isinstance(ref, scenarios.ConstantReference)
    fast = scenarios.run_batch([("LQ", ref, 21)], 0.3, factories, params=p, substeps=1)
    slow = scenarios.run_batch([("LQ", lambda t: ref(t), 21)], 0.3, factories, params=p,
                               substeps=1)
    assert np.array_equal(fast.x, slow.x) and np.array_equal(fast.r, slow.r)


def test_constant_reference_is_four_finite_numbers():
    r = scenarios.ConstantReference([0, 0, -1, 2])
    assert r.value == (0.0, 0.0, -1.0, 2.0) and all(type(v) is float for v in r.value)
    assert np.array_equal(r(12.3), [0.0, 0.0, -1.0, 2.0])
    for bad in ([0.0, 0.0, -1.0], [0.0, 0.0, -1.0, math.nan], "xyz", None):
        with pytest.raises(ScenarioError, match="four"):
            scenarios.ConstantReference(bad)


# --- ch. 12.1: the lambda sweep ---------------------------------------------------------------

def _result_at(path, offset, B=1):
    """A SimulationResult whose vehicle flies exactly the platform path minus `offset`."""
    from quadmodel.simulation.simulate import SimulationResult

    K = path.t.size
    x = np.zeros((B, K, 15))
    x[:, :, 0] = path.x - offset[0]
    x[:, :, 1] = path.y - offset[1]
    x[:, :, 2] = -1.0
    return SimulationResult(path.t, np.arange(B), x, x[:, :, :6].copy(), np.zeros((B, K, 4)),
                            np.zeros((B, K, 4)), 0, 1, False, False)


def test_tracking_errors_are_platform_minus_vehicle():
    q = platform.random_path(20.0, seed=3)
    ref = platform.tracking_reference(q, lam=1.0)
    table = scenarios.tracking_errors(_result_at(q, (0.1, -0.2)), ref, transient=5.0)
    row = table.iloc[0]
    # Residuals against the platform, not against the compensated reference (Table 14.4).
    assert row.mean_abs_rx == pytest.approx(0.1) and row.max_abs_rx == pytest.approx(0.1)
    assert row.mean_abs_ry == pytest.approx(0.2) and row.max_abs_ry == pytest.approx(0.2)
    assert row.mean_distance == pytest.approx(math.hypot(0.1, 0.2))
    assert (row.lam, row.seed) == (1.0, 3)
    with pytest.raises(ScenarioError, match="runs"):
        scenarios.tracking_errors(_result_at(q, (0, 0), B=2), ref)
    with pytest.raises(ScenarioError, match="no samples"):
        scenarios.tracking_errors(_result_at(q, (0, 0)), ref, transient=25.0)
    with pytest.raises(ScenarioError, match="beyond the platform path"):
        scenarios.tracking_errors(_result_at(platform.random_path(30.0, seed=3), (0, 0)), ref)


def test_compensation_reduces_the_tracking_error_of_both_controllers():
    """Ch. 12.1: with lambda = 1 both loops track the platform closer than without (in the
    60-s, 3-seed sweep of notebook 12 the mean distance drops from 0.23 to 0.06 m for the
    LQ and from 0.25 to 0.16 m for the PID; here one shorter flight)."""
    run = scenarios.fly_sweep((0.0, 1.0), (0,), duration=20.0, transient=5.0)
    t = run.table.set_index(["controller", "lam"])
    for c in ("LQ", "PID"):
        assert t.loc[(c, 1.0), "mean_distance"] < 0.7 * t.loc[(c, 0.0), "mean_distance"]
        assert t.loc[(c, 1.0), "max_distance"] < t.loc[(c, 0.0), "max_distance"]
    # Without compensation the vehicle lags: over a straight stretch its distance to the
    # platform is most of what the platform covers in a second (0.3 m), for both loops.
    assert t.loc[("LQ", 0.0), "mean_distance"] > 0.15
    # The reference the batch flew is eq. 12.1 per run.
    i = run.run("PID", 1.0, 0)
    q = run.reference.paths[i]
    np.testing.assert_allclose(run.result.r[i, :, 0], q.x + q.vx)
    best = scenarios.best_lambda(run.table)
    assert set(best["lam_grid"]) == {1.0}


def test_sweep_rejects_bad_arguments():
    with pytest.raises(ScenarioError, match="controller must be one of"):
        scenarios.lambda_sweep((1.0,), (0,), ("MPC",), duration=1.0, transient=0.5)
    with pytest.raises(ScenarioError, match="lams"):
        scenarios.lambda_sweep((), (0,), duration=1.0)
    with pytest.raises(ScenarioError, match="distinct"):
        scenarios.lambda_sweep((1.0,), (0,), ("LQ", "LQ"), duration=1.0)
    with pytest.raises(ScenarioError, match="metric"):
        scenarios.best_lambda(pd.DataFrame(), metric="rmse")
