"""Synthetic flights (Appendix A.1, A.3, A.5) and the sampling convention they share with
the output-error model."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from quadmodel.identification import experiments, logs, synthetic, sysid
from quadmodel.model import forces, nonlinear
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters


def test_output_error_model_samples_like_the_plant():
    """``simulate_tf`` is the plant's body rate at the sample instants: the stick held over
    ``[kT, (k+1)T)`` first shows in the rate sampled at ``(k+1)T`` (strictly proper ZOH)."""
    p = Parameters()
    rng = np.random.default_rng(0)
    u = np.zeros((300, 4))
    u[:, 2] = forces.hover_stick(p)
    u[:, 0] = rng.normal(0.0, 30.0, 300)
    x = nonlinear.open_loop(np.zeros(nonlinear.N_STATES), u, p, "S_col", 10)
    model = sysid.simulate_tf(p.b0_phi, (p.a1_phi, p.a0_phi), u[:, 0], p.T)
    assert np.max(np.abs(model - x[:-1, 9])) < 1e-6
    assert model[0] == 0.0


# --- synthetic flights -----------------------------------------------------------------

QUIET = Parameters().replace(vicon_variance=VICON_PRECISION_VARIANCE)


@pytest.fixture(scope="module")
def short_flights():
    """Three 30-s identification flights (10 s per axis) at the ch. 1.3 precision."""
    return synthetic.identification_flight(3, QUIET, duration=30.0, runs=3)


def test_identification_flight_protocol(short_flights):
    log = short_flights[0]
    assert list(log.columns) == list(logs.LOG_COLUMNS)
    assert len(log) == 3000 and np.allclose(np.diff(log["t"]), 0.01)
    sticks = log[["S_phi", "S_theta", "S_col", "S_psi"]].abs().max()
    assert sticks.max() <= 100.0
    # Appendix A.1: pitch, then roll, then yaw carry the large stick motion.
    parts = [log.iloc[i * 1000:(i + 1) * 1000] for i in range(3)]
    for i, stick in enumerate(("S_theta", "S_phi", "S_psi")):
        std = {c: parts[i][c].std() for c in ("S_phi", "S_theta", "S_psi")}
        assert std[stick] > 3 * max(v for c, v in std.items() if c != stick)
    # held within the 5 x 6 m room (Table 1.1) near (0, 0, -1)
    assert log[["x", "y"]].abs().max().max() < 1.5
    assert log["z"].between(-2.0, 0.0).all()
    assert logs.find_dropouts(log).sum() >= 6


def test_identification_flight_is_deterministic_per_run(short_flights):
    again = synthetic.identification_flight(3, QUIET, duration=30.0, runs=1)
    pd.testing.assert_frame_equal(again, short_flights[0])
    assert not short_flights[1].equals(short_flights[0])


def test_identification_flight_recovers_eq_4_4_to_4_6(short_flights):
    truth = synthetic.truth().set_index("axis")
    windows = {"pitch": (0, 10), "roll": (10, 20), "yaw": (20, 30)}
    for axis, (a, b) in windows.items():
        fit = sysid.identify(short_flights[0], axis, a, b)
        for k in ("b0", "a1", "a0"):
            # ch. 1.3 noise: what is left is the differentiation's gain loss near 8 Hz
            assert fit.params[k] == pytest.approx(truth.loc[axis, k], rel=0.04), (axis, k)


def test_synthetic_errors():
    with pytest.raises(synthetic.SyntheticError, match="too short"):
        synthetic.identification_flight(0, duration=3.0)
    with pytest.raises(synthetic.SyntheticError, match="seed"):
        synthetic.identification_flight(-1)


# --- Appendix A.3 and A.5 estimators ---------------------------------------------------

def test_matlab_smooth_matches_hand_case():
    y = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    # span 3: ends keep a 1-sample window, the middle averages three
    assert np.allclose(experiments.matlab_smooth(y, 3), [1.0, 7 / 3, 14 / 3, 28 / 3, 16.0])
    # an even span is reduced by one (MATLAB)
    assert np.allclose(experiments.matlab_smooth(y, 4), experiments.matlab_smooth(y, 3))
    with pytest.raises(logs.LogError, match="span"):
        experiments.matlab_smooth(y, 0)


def _hover_log(s_col: np.ndarray) -> pd.DataFrame:
    n = len(s_col)
    zeros = np.zeros(n)
    return pd.DataFrame({"t": np.arange(n) * 0.01, "x": zeros, "y": zeros, "z": zeros - 1,
                         "phi": zeros + 0.01, "theta": zeros + 0.01, "psi": zeros + 0.01,
                         "S_phi": zeros, "S_theta": zeros, "S_col": s_col, "S_psi": zeros})


def test_battery_curve_recovers_a_known_cubic():
    p = Parameters()
    t = np.arange(45000) * 0.01
    rng = np.random.default_rng(1)
    s_col = 32.5 + forces.battery_offset(t, p) + rng.normal(0, 2.0, t.size)
    log = _hover_log(s_col)
    curve = experiments.battery_curve(log)
    assert curve["a0"] == 0.0 and curve["hover_stick"] == pytest.approx(32.5, abs=0.05)
    assert curve["a1"] == pytest.approx(p.d1, rel=0.01)
    assert curve["a2"] == pytest.approx(p.d2, rel=0.02)
    assert curve["a3"] == pytest.approx(p.d3, rel=0.03)
    assert np.all(log["S_col"].to_numpy() == s_col)
    with pytest.raises(logs.LogError, match="long hover"):
        experiments.battery_curve(log.iloc[:3000])


def test_inflow_table_recovers_the_coefficient():
    log, segments = synthetic.inflow_log(0, steps=(4.5, 3.5))
    table = experiments.inflow_table(log, segments)
    truth = synthetic.INFLOW_COEFFICIENT_TABLE_A2
    assert table["step"].to_numpy() == pytest.approx([4.5, 3.5], abs=0.1)
    # the first-order fit does not need the 2.5-s climb to settle (tau = m/|If| = 1.1 s)
    assert table["ratio_fit"].mean() == pytest.approx(truth, rel=0.15)
    # reading the velocity at the end of the climb overestimates |If|, as it has not settled
    assert np.all(table["ratio_terminal"] < table["ratio_fit"])


@pytest.mark.slow
def test_identification_intervals_are_honest_over_seeds():
    """Coverage of the 95 % intervals on 20 synthetic flights with the ch. 5.2 noise (20 s
    per axis) lies between the 0.1 % and 99.9 % binomial quantiles for 180 intervals at
    p = 0.95: neither too narrow nor too wide."""
    flights = synthetic.identification_flight(11, duration=60.0, runs=20)
    truth = synthetic.truth().set_index("axis")
    windows = {"pitch": (0, 20), "roll": (20, 40), "yaw": (40, 60)}
    hits = []
    for log in flights:
        for axis, (a, b) in windows.items():
            fit = sysid.identify(log, axis, a, b)
            for k in ("b0", "a1", "a0"):
                lo, hi = fit.ci95[k]
                hits.append(lo <= truth.loc[axis, k] <= hi)
    n = len(hits)
    assert stats.binom.ppf(0.001, n, 0.95) <= np.sum(hits) <= stats.binom.ppf(0.999, n, 0.95)
