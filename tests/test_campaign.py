"""The simulated flight-test campaign (quadmodel.studies.campaign): the references of
Appendix A.4, the tables' bookkeeping on hand-made runs, the flight values file, the yaw
dead zone, the Monte Carlo plants and the campaign on an executor."""

import math

import numpy as np
import pandas as pd
import pytest

from quadmodel.simulation.scenarios import FlightRun, ScenarioError
from quadmodel.studies import campaign
from quadmodel.studies.campaign import Campaign, StickDeadZone


def test_flight_test_references_follow_appendix_a4():
    tests = campaign.flight_tests()
    assert sorted(tests) == [1, 2, 3, 4, 5, 6, 7]              # 8 needs a platform path
    assert [tests[n].duration for n in sorted(tests)] == [450.0] * 2 + [60.0] * 5
    assert np.allclose(tests[1].reference(123.4), [0, 0, -1, 0])
    assert np.allclose(tests[2].reference(0.0), [0, 0, -1, 3 * math.pi / 4])
    for n, moved in ((3, [1, 0, -1, 0]), (4, [0, 1, -1, 0]), (5, [0, 0, -1.5, 0])):
        r = tests[n].reference
        assert np.allclose(r(29.99), [0, 0, -1, 0])
        assert np.allclose(r(30.0), moved) and np.allclose(r(44.99), moved)
        assert np.allclose(r(45.0), [0, 0, -1, 0])
    w = math.pi / 4
    for t in (0.0, 1.3, 7.0):
        expected = [0.5 * math.sin(w * t), 0.5 * math.cos(w * t), 0.3 * math.sin(w * t) - 1]
        assert np.allclose(tests[6].reference(t), expected + [0.0])
        assert np.allclose(tests[7].reference(t)[:3], expected)
    # Test 7's yaw: -pi at 0 s, rising 2 pi in 8 s, repeating.
    ramp = [tests[7].reference(t)[3] for t in (0.0, 2.0, 4.0, 8.0, 10.0)]
    assert np.allclose(ramp, [-math.pi, -math.pi / 2, 0.0, -math.pi, -math.pi / 2])


def _hand_campaign():
    """Two hand-made runs: a Test 3 with a known x response and a Test 1 with known
    errors, at 100 Hz."""
    t = np.round(np.arange(0, 60.001, 0.01), 10)
    tests = campaign.flight_tests()
    x = np.zeros((t.size, 15))
    x[:, 2] = -1.0
    # x: exact first-order steps (time constant 1 s) to 1 at 30 s and back at 45 s.
    up = 1 - np.exp(-(t - 30.0))
    x[:, 0] = np.where(t < 30, 0.0, np.where(t < 45, up, np.exp(-(t - 45.0)) * up[4500]))
    r = np.array([tests[3].reference(tk) for tk in t])
    step_run = FlightRun(3, "LQ", t, x, x[:, :6], np.zeros((t.size, 4)), r)
    h = np.zeros((t.size, 15))
    h[:, 2] = -1.0 + 0.01 * np.sin(t)                          # z error 0.01 |sin t|
    h[:, 1] = np.where(t > 50, 0.2, 0.0)                       # y off by 0.2 after 50 s
    h[:, 5] = 0.1                                              # yaw off by 0.1 rad
    hover = FlightRun(1, "PID", t, h, h[:, :6], np.zeros((t.size, 4)),
                    np.tile([0, 0, -1, 0.0], (t.size, 1)))
    return Campaign({(3, "LQ"): step_run, (1, "PID"): hover}, {1: tests[1], 3: tests[3]},
                    None, {})


def test_step_table_on_a_known_response():
    """First-order steps, time constant 1 s: 10-90 % rise ln 9 = 2.197 s, no overshoot,
    2 % settling ln 50 = 3.91 s (to the sample). The return step starts from where the
    first one got to (1 - e^-15) and is measured to the reference 0."""
    tab = campaign.step_table(_hand_campaign())
    assert list(tab["direction"]) == ["positive", "negative"]
    assert set(tab["table"]) == {"14.3"} and set(tab["axis"]) == {"x"}
    for _, row in tab.iterrows():
        assert row["rise_time"] == pytest.approx(math.log(9), abs=0.011)
        assert row["overshoot"] == pytest.approx(0.0, abs=1e-6)
        assert row["settling_time"] == pytest.approx(math.log(50), abs=0.011)
        assert row["settled"]
    assert tab["target"].tolist() == [1.0, 0.0]


def test_table_14_1_on_known_errors():
    tab = campaign.table_14_1(_hand_campaign()).set_index("axis")
    assert tab.loc["x", "max_abs"] == 0.0
    assert tab.loc["y", "max_abs"] == pytest.approx(0.2)
    assert tab.loc["y", "mean_abs"] == pytest.approx(0.2 * 1000 / 6001)  # t > 50 s
    assert tab.loc["z", "mean_abs"] == pytest.approx(0.01 * 2 / math.pi, rel=0.01)
    assert tab.loc["psi", "mean_abs"] == pytest.approx(0.1) and tab.loc["psi", "unit"] == "rad"


def test_flight_values_file():
    fv = campaign.flight_values()
    keys = ["table", "controller", "axis", "direction", "metric"]
    assert not fv.duplicated(keys).any()
    assert fv.groupby("table").size().to_dict() == {"14.1": 12, "14.2": 18, "14.3": 18,
                                                    "14.4": 8, "ch-14.3": 6}
    one = fv.set_index(keys)["value"]
    assert one[("14.1", "LQ", "y", "", "max_abs")] == 0.147
    assert one[("14.3", "LQ", "z", "negative", "overshoot")] == 70
    assert one[("14.4", "PID", "y", "", "max_abs")] == 0.38
    assert fv.loc[fv["qualifier"] == "lower bound", "value"].tolist() == [8]
    assert (fv["source"].str.len() > 0).all()


def test_side_by_side_joins_on_every_key():
    fv = campaign.flight_values()
    sim = campaign.step_table(_hand_campaign())
    out = campaign.side_by_side(sim, fv)
    assert len(out) == 6                                       # 2 directions x 3 metrics
    row = out.set_index(["direction", "metric"]).loc[("negative", "overshoot")]
    assert row["flight"] == 10 and row["simulated"] == pytest.approx(0.0, abs=1e-6)
    assert row["difference"] == pytest.approx(-10.0)
    hover = campaign.side_by_side(campaign.table_14_1(_hand_campaign()), fv)
    assert len(hover) == 6 and set(hover["controller"]) == {"PID"}      # psi is not printed
    with pytest.raises(ScenarioError, match="empty"):
        campaign.side_by_side(sim.iloc[:0], fv)


def test_stick_dead_zone():
    class Fixed:
        def reset(self, y0):
            pass

        def step(self, y, r):
            return np.array([[1.0, 2.0, 3.0, 5.0], [1.0, 2.0, 3.0, -12.0]])

    dz = StickDeadZone(Fixed(), 9.0)
    u = dz.step(None, None)
    assert np.array_equal(u, [[1, 2, 3, 0], [1, 2, 3, -3]])
    with pytest.raises(ScenarioError, match="band"):
        StickDeadZone(Fixed(), -1.0)


def test_perturbed_parameters_are_seeded_and_bounded(p):
    a = campaign.perturbed_parameters(5, seed=4, base=p)
    b = campaign.perturbed_parameters(3, seed=4, base=p)
    assert a[:3] == b                                          # run i does not depend on n
    assert a[0] != campaign.perturbed_parameters(1, seed=5, base=p)[0]
    ms = np.array([q.m for q in a])
    assert np.all(np.abs(ms / p.m - 1) <= 0.10) and np.unique(ms).size == 5
    assert all(abs(q.a0_psi / p.a0_psi - 1) <= 0.20 for q in a)
    assert all(q.If == p.If and q.c0 == p.c0 for q in a)       # only m and the TFs change
    with pytest.raises(ScenarioError, match="ranges"):
        campaign.perturbed_parameters(2, 0, p, {"If": 0.1})


def test_bad_selections_raise(p):
    with pytest.raises(ScenarioError, match="tests"):
        campaign.run_campaign(tests=[9])
    with pytest.raises(ScenarioError, match="controllers"):
        campaign.run_campaign(tests=[3], controllers=["MPC"])
    camp = _hand_campaign()
    with pytest.raises(ScenarioError, match="signal"):
        campaign.table_14_1(camp, signal="vicon")
    with pytest.raises(ScenarioError, match="Test 8"):
        campaign.table_14_4(camp)
    with pytest.raises(ScenarioError, match="not run"):
        camp.run(5, "PID")


def test_monte_carlo_rows_and_chunking(p, design):
    """One row per (plant, controller) with the sampled parameters; the numbers do not
    depend on the chunk size (runs are seeded by index)."""
    kw = dict(kind="hover", duration=0.3, seed=2, params=p, design=design, substeps=1,
              progress=False)
    a = campaign.monte_carlo(3, chunk=3, **kw)
    b = campaign.monte_carlo(3, chunk=2, **kw)
    assert len(a) == 6 and list(a["controller"][:2]) == ["PID", "LQ"]
    assert {"m", "b0_phi", "a0_psi", "mean_abs_z", "max_abs_x"} <= set(a.columns)
    pd.testing.assert_frame_equal(a, b)
    assert np.allclose(a["m"].iloc[::2], [q.m for q in campaign.perturbed_parameters(
        3, 2, p.replace(vicon_variance=campaign.FLIGHT_VICON_VARIANCE))])
    with pytest.raises(ScenarioError, match="kind"):
        campaign.monte_carlo(1, kind="steps")


def test_campaign_with_an_executor_gives_the_same_runs(p, design, monkeypatch):
    """Split by controller on an executor (threads here; processes in the notebook) or
    batched together: the same numbers, bit for bit. Tests 3 and 6 are cut to 0.4 s."""
    import dataclasses
    from concurrent.futures import ThreadPoolExecutor

    full = campaign.flight_tests
    monkeypatch.setattr(campaign, "flight_tests", lambda path=None, lam=1.0: {
        n: dataclasses.replace(t, duration=0.4) for n, t in full(path, lam).items()})
    kw = dict(params=p, design=design, seed=5, substeps=1)
    together = campaign.run_campaign(tests=(3, 6), **kw)
    with ThreadPoolExecutor(2) as ex:
        apart = campaign.run_campaign(tests=(3, 6), executor=ex, **kw)
    assert list(together.runs) == list(apart.runs) == [(3, "PID"), (3, "LQ"), (6, "PID"),
                                                       (6, "LQ")]
    for key, run in together.runs.items():
        assert np.array_equal(run.x, apart.runs[key].x)
        assert np.array_equal(run.u, apart.runs[key].u)
