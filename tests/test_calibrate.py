"""The calibration of the plant additions on Table 14.1 (quadmodel.studies.calibrate) and
the held-out flight entries of the scorecard (quadmodel.studies.validation)."""

import math

import numpy as np
import pytest

from quadmodel import published
from quadmodel.claims import COMPUTE, flight_entry_id
from quadmodel.errors import QuadmodelError
from quadmodel.simulation.scenarios import CONTROLLERS
from quadmodel.studies import calibrate

TRUTH = dict(sigma=(0.03, 0.045, 0.05), tau=(1.0, 1.0, 0.5), delay=6)
TAUS = (0.25, 0.5, 1.0, 4.0)            # the test's grid: the truth's correlation times on it


def _target(seeds):
    truth = calibrate._plant(TRUTH["sigma"], TRUTH["tau"], TRUTH["delay"])
    cells = calibrate.calibrated_cells(truth, seeds=seeds)
    return cells.drop(columns=["flown", "ratio"]).rename(columns={"simulated": "flown"})


@pytest.fixture(scope="module")
def crn_fit():
    """Common random numbers: the target is the simulator at the truth on the fit's own runs
    (seeds 0, 1), the truth on the grid and the delay given (Table 14.1 does not identify
    it: see test_the_delay_is_not_identified)."""
    target = _target((0, 1))
    result = calibrate.fit(taus=TAUS, delays=(TRUTH["delay"],), seeds=(0, 1),
                           flown=target[["controller", "axis", "metric", "flown"]],
                           progress=False)
    return result, target


@pytest.fixture(scope="module")
def independent_fit():
    """A target flown on seeds the fit does not use (7, 8), as a flight is: the fit cannot
    meet it better than the seed spread, and the delay is on a grid of two."""
    target = _target((7, 8))
    result = calibrate.fit(taus=TAUS, delays=(0, TRUTH["delay"]), seeds=(0, 1),
                           flown=target[["controller", "axis", "metric", "flown"]],
                           progress=False)
    return result, target


def _truth_values():
    return {**{f"dist_sigma_{a}": s for a, s in zip(calibrate.AXES, TRUTH["sigma"])},
            **{f"dist_tau_{a}": t for a, t in zip(calibrate.AXES, TRUTH["tau"])},
            "delay_samples": TRUTH["delay"]}


@pytest.mark.slow
def test_with_common_random_numbers_the_estimator_recovers_the_truth(crn_fit):
    """With CRN the residuals are exactly zero at the truth, so the truth is a fixed point of
    the refinement whatever its Jacobian's error; the refinement stops once its largest step
    is below XTOL (log units), and a Gauss-Newton iteration contracting at least by half
    is then within that step of its fixed point."""
    result, _ = crn_fit
    assert result.settings["iterations"] < calibrate.MAX_ITER        # converged, not capped
    for name, value in _truth_values().items():
        if name != "delay_samples":
            assert abs(math.log(result.estimates[name] / value)) < calibrate.XTOL, name
    assert result.params.dist_sigma_x == result.estimates["dist_sigma_x"]


@pytest.mark.slow
def test_the_synthetic_cells_are_met_within_the_seed_spread(independent_fit):
    """Each cell within 3 standard deviations of the difference of two 2-seed means (fit and
    target), the single-flight spread pooled per metric over the 12 cells of both."""
    result, target = independent_fit
    assert len(result.cells) == 12
    cells = result.cells.merge(target[["controller", "axis", "metric", "seed_sd_log"]],
                               on=["controller", "axis", "metric"], suffixes=("", "_target"))
    for metric, c in cells.groupby("metric"):
        var = np.mean(np.r_[c["seed_sd_log"], c["seed_sd_log_target"]] ** 2)
        sd_diff = math.sqrt(var / 2 + var / 2)
        assert np.all(np.abs(np.log(c["ratio"])) < 3 * sd_diff), metric


@pytest.mark.slow
def test_the_intervals_contain_the_truth(independent_fit):
    result, _ = independent_fit
    for name, value in _truth_values().items():
        lo, hi = result.intervals[name]
        assert lo <= result.estimates[name] <= hi
        assert lo <= value <= hi, name


@pytest.mark.slow
def test_the_delay_is_not_identified(independent_fit):
    """From one flight's spread, Table 14.1's 12 cells do not tell a 60-ms delay from none:
    the profile keeps both delays of the grid."""
    result, _ = independent_fit
    assert result.intervals["delay_samples"] == (0.0, float(TRUTH["delay"]))
    assert result.profile.groupby("delay")["dchi2"].min().max() <= calibrate.CHI2_95


@pytest.mark.slow
def test_the_written_file_reads_back_as_parameters(crn_fit, tmp_path):
    result, _ = crn_fit
    path = calibrate.write(result, tmp_path / "fit.toml")
    assert path.read_text().startswith("# COMPUTED OUTPUT")
    p = calibrate.load_calibrated(path)
    for name in calibrate.FITTED:
        assert getattr(p, name) == pytest.approx(result.estimates[name], rel=1e-5)
    assert p.dist_sigma_phi == 0 and p.drag_lin == 0
    assert len(calibrate.load_fit(path)["cell"]) == 12


@pytest.mark.slow
def test_the_committed_calibration_is_what_the_code_flies():
    """The committed file's 'simulated' cells are the calibrated plant's Test 1 statistics on
    the fit's verification runs (to the file's 6 digits and the parameters' rounding)."""
    fit = calibrate.load_fit()
    assert open(calibrate.CALIBRATED).readline().startswith("# COMPUTED OUTPUT")
    cells = calibrate.calibrated_cells(calibrate.load_calibrated()).set_index(
        ["controller", "axis", "metric"])
    for c in fit["cell"]:
        assert cells.loc[(c["controller"], c["axis"], c["metric"]), "simulated"] == \
            pytest.approx(c["simulated"], rel=1e-3)
        assert c["flown"] == published.flight_value("14.1", c["controller"], c["axis"],
                                                    c["metric"])


def test_a_missing_calibration_file_names_the_make_target(tmp_path):
    with pytest.raises(calibrate.CalibrationError, match="make calibrate"):
        calibrate.load_calibrated(tmp_path / "none.toml")
    assert issubclass(calibrate.CalibrationError, QuadmodelError)


def test_the_fit_refuses_a_target_without_the_12_cells():
    with pytest.raises(calibrate.CalibrationError, match="12 Table 14.1 cells"):
        calibrate.fit(flown=calibrate.targets().iloc[:5], progress=False)


def test_every_flight_cell_is_a_scorecard_entry_read_from_flight_tables():
    entries = {e["id"]: e for e in published.load()}
    rows = published.flight_values()
    assert len(rows) == 62
    for r in rows:
        i = flight_entry_id(r["table"], r["controller"], r["axis"], r["metric"], r["direction"])
        e = entries[i]
        assert e["published"] == r["value"]
        assert e["evidence"] == ("calibrated" if r["table"] == "14.1" else "independent")
        assert i in COMPUTE
        assert e["tolerance"] == published.flight_tolerance(
            r["table"], r["controller"], r["axis"], r["direction"], r["metric"])


def test_the_flight_tolerance_is_half_the_sibling_spread_or_20_percent():
    # PID x rise 1.5 / 1.6 s: spread 0.05 < 20 % of 1.5
    assert published.flight_tolerance("14.2", "PID", "x", "positive", "rise_time") == \
        pytest.approx(0.2 * 1.5)
    # LQ x overshoot 0 / 10 %: half the spread
    assert published.flight_tolerance("14.3", "LQ", "x", "positive", "overshoot") == \
        pytest.approx(5.0)
    # PID z lag: no sibling
    assert published.flight_tolerance("ch-14.3", "PID", "z", "", "lag_deg") == \
        pytest.approx(0.2 * 90)
    assert set(CONTROLLERS) == {"PID", "LQ"}


def test_plants_flown_together_get_the_numbers_each_gets_alone():
    # Common random numbers in one batch (validation.fly_many, as calibrate.fly_hovers_many):
    # each plant's runs are bit for bit those of flying it alone. (The hovers' batches are
    # checked by tests/test_twin.py: a member flown alone against its cells flown in 8s.)
    from quadmodel.studies import validation

    plants = [calibrate.load_calibrated(),
              calibrate.load_calibrated().replace(drag_lin=0.4, thrust_gain=0.5,
                                                  delay_samples=0.0, motor_tau=0.04)]
    together = validation.fly_many(plants, (0,), tests=(3,))
    for q, campaigns in zip(plants, together):
        alone = validation.fly(q, (0,), tests=(3,))[0]
        for key, run in campaigns[0].runs.items():
            np.testing.assert_array_equal(run.x, alone.runs[key].x)
            np.testing.assert_array_equal(run.u, alone.runs[key].u)
    first, second = (c[0].runs[(3, "LQ")].x for c in together)
    assert not np.array_equal(first, second)


def test_plants_of_other_designs_are_not_flown_in_one_batch():
    p = calibrate.load_calibrated()
    assert calibrate.common_design([p, p.replace(drag_lin=0.4)]) == \
        calibrate.printed_design_parameters(p)
    with pytest.raises(calibrate.CalibrationError, match="differ in their plant additions"):
        calibrate.fly_hovers_many([p, p.replace(m=0.5)], (0,))
    with pytest.raises(calibrate.CalibrationError, match="at least one plant"):
        calibrate.common_design([])
