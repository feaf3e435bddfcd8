"""Printed flight cells shown out of every plant's reach (quadmodel.studies.inconsistency)
and the scorecard's `inconsistent` verdict."""

import numpy as np
import pandas as pd
import pytest
from scipy import signal

from quadmodel import conclusions, published, scorecard
from quadmodel.claims import Computed
from quadmodel.model.parameters import Parameters
from quadmodel.studies import inconsistency as inc

Z_OVERSHOOT = ("14.2", "PID", "z", "positive", "overshoot")
LQ_X_SETTLING = ("14.3", "LQ", "x", "positive", "settling_time")     # flown 6 s: needs 9 s


def test_the_printed_z_gains_overshoot_a_quarter_with_a_perfect_velocity_loop():
    floor = inc.z_overshoot_floor(Parameters())
    # (Kp s + Ki) / (s^2 + Kp s + Ki), stepped by scipy instead of python-control.
    t, y = signal.step(([0.45, 0.15], [1.0, 0.45, 0.15]), T=np.linspace(0, 120, 240001))
    assert floor.perfect == pytest.approx(100 * (y.max() - 1), abs=0.01)
    assert floor.perfect == pytest.approx(25.7, abs=0.05)
    # A lag or a delay in the velocity loop only adds overshoot: the least is the perfect loop.
    assert (floor.least, floor.tau, floor.delay) == (pytest.approx(floor.perfect), 0.0, 0.0)
    assert inc._overshoot(0.45, 0.15, 0.5, 0.12) > floor.perfect + 5


def test_the_overshoot_demonstration_holds_only_for_gains_that_overshoot():
    p = Parameters()
    reason = inc.unreachable(Z_OVERSHOOT, p)
    assert "25.7 %" in reason and "13 %" in reason
    # Well-damped z gains (zeta ~ 1.4) overshoot less than the flight: nothing to show.
    assert inc.unreachable(Z_OVERSHOOT, p.replace(pid_kp_z=1.1, pid_ki_z=0.15)) == ""
    with pytest.raises(inc.InconsistencyError, match="pid_ki_z"):
        inc.z_overshoot_floor(p.replace(pid_ki_z=0.0))


def test_a_cell_without_a_demonstration_is_not_called_unreachable():
    assert inc.unreachable(("14.2", "PID", "x", "positive", "rise_time"), Parameters()) == ""
    assert inc.unreachable(("14.4", "LQ", "x", "", "mean_abs"), Parameters()) == ""


def test_longest_run_counts_the_longest_stretch_of_true():
    assert inc._longest_run(np.array([1, 1, 0, 1, 1, 1, 0, 1], bool)) == 3
    assert inc._longest_run(np.ones(5, bool)) == 5
    assert inc._longest_run(np.zeros(5, bool)) == 0


def _band(longest: float) -> pd.DataFrame:
    rows = [dict(controller=c, axis=a, band=0.02, hover_mean=0.02, flown_mean=0.017,
                 outside=0.4, longest=longest) for c in ("PID", "LQ") for a in "xyz"]
    return pd.DataFrame(rows).set_index(["controller", "axis"])


def test_the_settling_demonstration_compares_the_longest_stretch_with_what_the_cell_needs(
        monkeypatch):
    p = Parameters()
    monkeypatch.setattr(inc, "_settling_band", lambda q: _band(8.9))
    reason = inc.unreachable(LQ_X_SETTLING, p)
    assert "needs 9 s" in reason and "8.9 s" in reason
    monkeypatch.setattr(inc, "_settling_band", lambda q: _band(9.0))
    assert inc.unreachable(LQ_X_SETTLING, p) == ""


@pytest.mark.slow
def test_the_calibrated_plant_hovers_as_table_14_1_and_rarely_inside_the_band():
    from quadmodel.studies import calibrate

    band = inc.settling_band(calibrate.load_calibrated())
    assert list(band["band"]) == [0.02, 0.02, 0.01] * 2
    # The calibration holds 11 of 12 Table 14.1 cells within 20 % (LQ mean |r_x| is 25 %
    # high): the hover the demonstration stands on is the flown one.
    ratio = band["hover_mean"] / band["flown_mean"]
    assert ((ratio - 1).abs() <= 0.20).sum() >= 5, ratio
    assert band["outside"].between(0.3, 0.8).all()
    assert (band["longest"] < inc.STEP_WINDOW).all()


def _entry(published_value: float) -> dict:
    return dict(id="flight-14.3-LQ-x-positive-settling", source="Table 14.3", quantity="q",
                unit="s", published=published_value, kind="scalar", tolerance=1.0,
                expected="inconsistent", evidence="independent", evidence_basis="b")


def test_a_demonstrated_miss_is_inconsistent_and_a_reproduced_value_never_is():
    why = "no hover stays in the band"
    row = scorecard.evaluate(_entry(6.0), Parameters(), Computed(np.inf, inconsistent=why))
    assert (row.verdict, row.inconsistency) == ("inconsistent", why)
    assert f"why        {why}" in scorecard.to_text([row])
    row = scorecard.evaluate(_entry(6.0), Parameters(), Computed(6.2, inconsistent=why))
    assert (row.verdict, row.inconsistency) == ("uninformative", "")   # 1 s of 6: > 10 %
    row = scorecard.evaluate(_entry(6.0), Parameters(), Computed(np.inf))
    assert row.verdict == "deviates"
    assert "incons. = inconsistent" in scorecard.compact_legend(
        [scorecard.evaluate(_entry(6.0), Parameters(), Computed(np.inf, inconsistent=why))])


def test_the_conclusions_list_each_inconsistent_entry_with_its_demonstration():
    rows = [scorecard.evaluate(_entry(6.0), Parameters(), Computed(np.inf, inconsistent=w))
            for w in ("reason one", "reason two")]
    text = conclusions.inconsistent_markdown(rows)
    assert text.startswith("2 entries") and "reason one" in text and "reason two" in text
    assert "No printed value" in conclusions.inconsistent_markdown([])


def test_the_table_expects_inconsistent_only_of_cells_with_a_demonstration():
    entries = [e for e in published.load() if e["expected"] == "inconsistent"]
    assert entries, "published.toml declares no inconsistent entry"
    for e in entries:
        key = e["published_flight"]
        assert (key["metric"] == "settling_time"
                or (key["table"], key["controller"], key["axis"], key["metric"])
                == ("14.2", "PID", "z", "overshoot")), e["id"]
        assert "Inconsistent with" in e["note"], e["id"]
