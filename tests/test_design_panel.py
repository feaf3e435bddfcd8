"""The notebook 11 design panel: it opens at the report's design, its export reproduces it
on the command line, and the observer speed shows where it acts."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from quadmodel.__main__ import build_parser  # noqa: E402
from quadmodel.control import design_panel as dp  # noqa: E402
from quadmodel.control import lq  # noqa: E402
from quadmodel.errors import QuadmodelError  # noqa: E402
from quadmodel.model.parameters import Parameters, parse_assignments, with_overrides  # noqa: E402


@pytest.fixture(scope="module")
def report():
    return dp.evaluate(dp.report_knobs())


def test_report_knobs_reproduce_eq_11_56_within_the_scorecard_tolerance(report):
    p = Parameters()
    gain = next(g for g in lq.printed_gains() if g.label == "Ks[S_theta, x]")
    q2 = np.array([p.q2_phi, p.q2_theta, p.q2_z, p.q2_psi])
    tolerance = gain.half_unit + lq.gain_input_rounding(p, q2, (gain,))[0]
    assert report.p == p
    assert abs(report.design.Ks[gain.row, gain.column] - gain.printed) <= tolerance
    # A FloatLogSlider snaps 7.0 to 10**0.8 = 6.31, which misses the printed gain by 3.3.
    snapped = dp.evaluate(dp.Knobs(10 ** 0.8, 1.0, 5.0))
    assert abs(snapped.design.Ks[1, 0] - gain.printed) > 1.0


def test_slider_grids_hold_the_start_exactly():
    g = dp.grid(7.0, 0.1, 100.0)
    assert 7.0 in g and g == tuple(sorted(set(g))) and g[0] == 0.1 and g[-1] == 100.0
    assert 4.0 in dp.grid(4.0, 1.5, 8.0, 27, log=False)
    with pytest.raises(dp.DesignPanelError, match="start"):
        dp.grid(200.0, 0.1, 100.0)


@pytest.mark.parametrize("knobs", [dp.report_knobs(), dp.Knobs(12.6, 0.398, 2.51, 0.316, 6.5)])
def test_export_round_trips_through_the_command_line(knobs):
    args = dp.set_arguments(knobs)
    ns = build_parser().parse_args(["scorecard", *args])
    assert with_overrides(parse_assignments(ns.set)) == dp.parameters(knobs)


def test_bad_knobs_name_the_knob():
    with pytest.raises(dp.DesignPanelError, match="q1e_z") as exc:
        dp.Knobs(7.0, -1.0, 5.0)
    assert isinstance(exc.value, QuadmodelError)
    with pytest.raises(dp.DesignPanelError, match="p_scale"):
        dp.Knobs(7.0, 1.0, 5.0, 1.0, 0.9)
    with pytest.raises(dp.DesignPanelError, match="q1e_psi must be a number"):
        dp.Knobs(7.0, 1.0, [5.0])
    assert dp.Knobs(7, "1", 5.0) == dp.report_knobs()       # numbers, stored as floats
    with pytest.raises(dp.DesignPanelError, match="horizon"):
        dp.evaluate(dp.report_knobs(), horizon=0.0)


def test_observer_speed_cancels_from_r_to_y_but_not_from_disturbance_or_noise(report):
    fast = dp.evaluate(dp.Knobs(7.0, 1.0, 5.0, 1.0, 8.0))
    np.testing.assert_allclose(fast.x, report.x, atol=1e-9)
    np.testing.assert_allclose(fast.S_theta, report.S_theta, atol=1e-6)
    assert np.abs(fast.x_disturbed - report.x_disturbed).max() > 1e-3
    assert np.all(fast.stick_noise > 1.1 * report.stick_noise)


def test_responses_are_wired_to_the_gains(report):
    d = report.design
    # At t = 0 only the reference acts: S_theta(0) = -Kr[S_theta, r_x] for a 1 m step.
    assert report.S_theta[0] == pytest.approx(-d.Kr[1, 0], rel=1e-12)
    assert report.x[-1] == pytest.approx(1.0, abs=0.05)
    assert report.z[-1] == pytest.approx(1.0, abs=0.05)
    assert report.x_disturbed.min() < -0.01          # a pitch-stick push moves x negative
    np.testing.assert_allclose(np.sort(np.abs(report.observer_poles)),
                               np.sort(np.abs(d.observer_poles)), atol=1e-6)


def test_time_constants():
    tau = dp.time_constants([0.5, 1.0, 0.9j], 0.01)
    assert tau[0] == np.inf
    assert tau[1] == pytest.approx(-0.01 / np.log(0.9))
    assert tau[2] == pytest.approx(0.01 / np.log(2))


def test_axes_stay_where_the_reference_puts_them(report):
    other = dp.evaluate(dp.Knobs(50.1, 10.0, 5.0, 0.1, 2.0))
    limits = []
    for ev in (report, other):
        fig = dp.draw(ev, report)
        limits.append([(a.get_xlim(), a.get_ylim()) for a in fig.axes])
        plt.close(fig)
    assert limits[0] == limits[1]


@pytest.mark.slow
def test_panel_resets_to_the_report_and_exports(capsys):
    pytest.importorskip("ipywidgets")
    box = dp.panel()
    sliders = [w for row in box.children[:2] for w in row.children if hasattr(w, "options")]
    buttons = {w.description: w for row in box.children[:2] for w in row.children
               if hasattr(w, "on_click")}
    start = [s.value for s in sliders]
    assert start == [7.0, 1.0, 5.0, 1.0, 4.0]
    sliders[0].value = sliders[0].options[0]
    buttons["reset to report"].click()
    assert [s.value for s in sliders] == start
    out = box.children[3]
    capsys.readouterr()
    buttons["export"].click()
    # Without a front end the Output widget does not capture; the text goes to stdout.
    printed = "".join(o.get("text", "") for o in out.outputs) + capsys.readouterr().out
    assert " ".join(dp.set_arguments(dp.report_knobs())) in printed
