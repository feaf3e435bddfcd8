"""Parameters that make no physical sense, and designs that do not work, are refused with
one line naming the parameter, its value, its range and the reason (issue class 8); the
messages of the root searches name the input (class 10)."""

import dataclasses
import math
import re

import control as ct
import numpy as np
import pytest

from quadmodel import scorecard
from quadmodel.control import design_check, lq
from quadmodel.control.design_check import DesignError
from quadmodel.export import model_document
from quadmodel.model import calibration, linear
from quadmodel.model.parameters import (ParameterError, Parameters, Range, describe, names,
                                        valid_range, with_overrides)

FIELDS = dataclasses.fields(Parameters)


# --- ranges -------------------------------------------------------------------------------

def test_every_field_has_a_range_with_its_reason_and_its_default_inside():
    for f in FIELDS:
        valid = f.metadata["range"]
        assert isinstance(valid, Range), f.name
        assert len(valid.why) > 20, f.name
        assert valid.contains(f.default), f.name
    rows = describe()
    assert [r["name"] for r in rows] == names()
    assert all(r["range"] and r["why"] for r in rows)
    by_name = {r["name"]: r for r in rows}
    assert by_name["T"]["range"] == "in [0.001, 0.1]"
    assert by_name["q1e_x"]["range"] == "> 0"
    assert by_name["pid_kp_x"]["range"] == ">= 0"
    assert by_name["If"]["range"] == "in [-5, 0]"
    assert by_name["vicon_variance"]["range"] == "in [0, 1]"


def test_the_signs_the_model_needs():
    for axis in linear.AXES:
        assert valid_range(f"b0_{axis}").lo > 0          # Table 1.1 stick sign
        assert valid_range(f"a1_{axis}").lo == 0 and valid_range(f"a1_{axis}").lo_open
        assert valid_range(f"a0_{axis}").lo == 0 and valid_range(f"a0_{axis}").lo_open
    assert valid_range("If").hi == 0                     # inflow damps v3
    assert valid_range("c1").hi == 0 and valid_range("c1").hi_open
    assert valid_range("c0").lo == 0 and valid_range("c0").lo_open
    for name in names():
        if name.startswith(("q1e_", "q2_")):
            assert valid_range(name).lo == 0 and valid_range(name).lo_open, name
        if name.startswith(("pid_k", "ki_")) or name == "vicon_variance":
            assert valid_range(name).lo == 0 and not valid_range(name).lo_open, name


def _just_outside():
    """(name, value) just beyond every finite end of every range."""
    for f in FIELDS:
        valid = f.metadata["range"]
        for end, sign, is_open in ((valid.lo, -1, valid.lo_open),
                                   (valid.hi, 1, valid.hi_open)):
            if math.isfinite(end):
                yield f.name, end if is_open else end + sign * max(abs(end), 1.0) * 1e-6


@pytest.mark.parametrize("name, value", list(_just_outside()))
def test_a_value_beyond_each_end_is_refused_naming_parameter_range_and_reason(name, value):
    with pytest.raises(ParameterError) as info:
        Parameters().replace(**{name: value})
    msg = str(info.value)
    assert "\n" not in msg
    assert f"'{name}' must be {valid_range(name)}" in msg
    assert f"got {value!r}" in msg and valid_range(name).why in msg


@pytest.mark.parametrize("name, value, expected", [
    ("q1e_x", "0", "'q1e_x' must be > 0 1/m^2, got 0.0"),
    ("m", "1e300", "'m' must be in [0.05, 2] kg, got 1e+300"),
    ("T", "1e-9", "'T' must be in [0.001, 0.1] s, got 1e-09"),
    ("T", "10", "'T' must be in [0.001, 0.1] s, got 10.0 (default 0.01)"),
    ("If", "1e6", "'If' must be in [-5, 0] N s/m, got 1000000.0"),
    ("b0_phi", "0", "'b0_phi' must be in [0.1, 10000] rad/s^3, got 0.0"),
    ("vicon_variance", "-1", "'vicon_variance' must be in [0, 1] m^2 or rad^2, got -1.0"),
])
def test_the_issue_cases_are_refused_in_one_line(name, value, expected):
    with pytest.raises(ParameterError) as info:
        with_overrides({name: value})
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_the_vehicle_must_be_able_to_hover():
    assert Parameters().replace(m=1.0).m == 1.0          # 9.82 N < 10.125 N of eq. A.4
    with pytest.raises(ParameterError, match=r"hover thrust m g = 10.8 N outside the "
                       r"0.925-10.13 N .* set m below 1.031 kg"):
        Parameters().replace(m=1.1)
    with pytest.raises(ParameterError, match="could not hover"):    # at most 2.45 N
        Parameters().replace(c3=0.0, c1=-0.01, c0=2.0)


def test_overrides_leave_the_defaults_alone():
    base = Parameters()
    with pytest.raises(ParameterError):
        with_overrides({"T": "10"}, base)
    assert base == Parameters()


# --- design checks ------------------------------------------------------------------------

def test_the_default_designs_pass_and_are_the_designs_used():
    d = design_check.check(Parameters())
    ref = lq.design(Parameters())
    np.testing.assert_array_equal(d.Ks, ref.Ks)
    np.testing.assert_array_equal(d.L, ref.L)


@pytest.mark.parametrize("overrides, where, blamed", [
    # |z| = 1108: the integral gain of eq. 11.71 a hundred billion times too large.
    ({"ki_z": 1e12}, r"closed loop of ch. 13 \(intended integrator", "ki_z=1e\\+12 "
                                                                     r"\(default 2\)"),
    ({"q2_phi": 15.0}, "closed loop of ch. 13", r"q2_phi=15 \(default 0.0015\)"),
    ({"pid_kp_x": 0.6}, "PID loop of ch. 10", r"pid_kp_x=0.6 \(default 0.2\)"),
    # sqrt(1e6) = 1000 rad/s against pi/T = 314 rad/s: whether a Riccati solver still
    # returns a gain for it depends on the machine's last bits; the sampling check does not.
    ({"a0_psi": 1e6}, r"psi rate loop of eq. 4.6 oscillates at 999.9 rad/s, at or above the "
                      r"Nyquist frequency pi/T = 314.2 rad/s", r"a0_psi=1e\+06"),
    ({"T": 0.02, "pid_cutoff_hz": 12.5, "a0_phi": 2.6e4},
     r"phi rate loop of eq. 4.4 oscillates at 157.7 rad/s, at or above the Nyquist frequency "
     r"pi/T = 157.1", r"a0_phi=26000 \(default 870.6\), T=0.02 \(default 0.01\)"),
])
def test_an_unworkable_design_is_refused_naming_the_parameter(overrides, where, blamed):
    p = Parameters().replace(**overrides)
    with pytest.raises(DesignError, match=where) as info:
        design_check.check(p)
    assert "\n" not in str(info.value)
    assert re.search("most likely " + blamed, str(info.value))
    assert "back towards the default" in str(info.value)


def test_a_riccati_equation_without_stabilising_solution_is_refused():
    """A mode that no input moves and that is unstable (z = 1.5) has no stabilising
    solution on any machine: the refusal is structural, not a matter of rounding."""
    disc = ct.ss(np.diag([1.5, 0.5]), np.array([[0.0], [1.0]]), np.eye(2), 0, 0.01)
    with pytest.raises(DesignError, match=r"Riccati equation \(eq. 11.18-11.19\) has no "
                                          r"stabilising solution"):
        lq.reference_design(disc, np.eye(1), np.eye(2), np.eye(2))


def test_a_riccati_failure_is_blamed_on_the_overridden_parameters(monkeypatch):
    def unsolvable(*args, **kwargs):
        raise DesignError(lq.RICCATI_FAILURE + " (ArithmeticError)")

    monkeypatch.setattr(lq, "reference_design", unsolvable)
    with pytest.raises(DesignError, match=r"no stabilising solution.*most likely "
                                          r"q1e_x=7e\+06 \(default 7\)"):
        design_check.check_lq(Parameters().replace(q1e_x=7e6))


def test_a_gain_of_zero_is_called_marginally_stable():
    with pytest.raises(DesignError, match=r"\|z\| = 1, .* marginally stable .* ki_xy=0"):
        design_check.check_lq(Parameters().replace(ki_xy=0.0))


def test_the_blame_follows_the_names_the_user_overrode():
    p = Parameters().replace(ki_z=1e12, m=0.45)
    with pytest.raises(DesignError) as info:
        design_check.check_lq(p, overridden=["ki_z"])
    assert "ki_z=1e+12" in str(info.value) and "m=0.45" not in str(info.value)
    with pytest.raises(DesignError, match="no parameter it depends on was overridden"):
        design_check.check_lq(p, overridden=["vicon_variance"])


def test_a_riccati_failure_is_a_design_error_not_a_slycot_traceback():
    # The issue's q1e_x = 0 (now refused by its range), below the range check: the x
    # integrator is not seen by the weights and slycot's SB02OD fails.
    Q1e, Q2, _ = lq.weights(Parameters())
    Q1e[0, 0] = 0.0
    with pytest.raises(lq.DesignError, match=r"no stabilising solution: .* not seen by the "
                       r"weights \(q1e_\*\).* \(SlycotArithmeticError\)"):
        lq.reference_design(linear.discrete(Parameters()), Q2, Q1e)


def test_export_checks_the_design_before_it_writes():
    doc = model_document(Parameters().replace(q2_z=0.2))
    poles = np.array([complex(v["re"], v["im"]) if isinstance(v, dict) else v
                      for v in doc["closed_loop_poles"]])
    assert np.max(np.abs(poles)) < 1
    with pytest.raises(DesignError, match="ki_z=10000"):
        model_document(Parameters().replace(ki_z=1e4))


def test_the_scorecard_refuses_an_unstable_design_before_computing():
    with pytest.raises(DesignError, match="ki_z"):
        scorecard.scorecard(Parameters().replace(ki_z=1e12))
    with pytest.raises(ParameterError, match=r"'b0_psi' = 0.1 is closer than its printed "
                       r"rounding \(\+-0.0005"):
        scorecard.scorecard(Parameters().replace(b0_psi=0.1))


def test_a_non_finite_computed_value_deviates():
    entry = {"id": "eq-11.30-poles", "source": "eq. 11.30", "quantity": "q", "unit": "-",
             "kind": "list", "expected": "match", "published": [0.25, 0.75],
             "tolerance": 0.5}
    fn = scorecard.COMPUTE["eq-11.30-poles"]
    try:
        scorecard.COMPUTE["eq-11.30-poles"] = lambda p: scorecard.Computed([float("nan"),
                                                                           0.75])
        assert scorecard.evaluate(entry, Parameters()).verdict == "deviates"
    finally:
        scorecard.COMPUTE["eq-11.30-poles"] = fn


@pytest.mark.parametrize("args, message", [
    (("scorecard", "--set", "q1e_x=0"), "'q1e_x' must be > 0"),
    (("scorecard", "--set", "ki_z=1e12"), "has a pole at |z| = 1108"),
])
def test_cli_refuses_with_one_line_and_exit_2(args, message, run_cli):
    out = run_cli(*args)
    assert out.returncode == 2 and out.stdout == ""
    assert message in out.stderr and out.stderr.count("\n") == 1
    assert "Traceback" not in out.stderr


def test_cli_export_writes_nothing_for_an_unstable_design(tmp_path, run_cli):
    target = tmp_path / "m.json"
    out = run_cli("export", str(target), "--set", "ki_z=1e4")
    assert out.returncode == 2 and "ki_z=10000 (default 2)" in out.stderr
    assert not target.exists()


# --- messages of the root searches --------------------------------------------------------

def test_no_mass_for_the_margin_is_a_sentence_about_the_input():
    with pytest.raises(calibration.InferenceError, match=r"no mass in 0.05-5 kg gives Fig. "
                       r"8.8's 12.8 deg phase margin of F_z -> z \(ZOH at T = 0.05 s\)"):
        calibration.mass_from_margin(np.log(calibration.V3_POLE[0]) / 0.05, 0.05)


def test_infer_mass_survives_a_sample_time_where_the_margin_has_no_mass():
    fit = calibration.infer_mass(0.05, margin_discrete=True)
    assert math.isnan(fit.m_from["Fig. 8.8 margin (ZOH)"])
    assert math.isfinite(fit.m) and math.isfinite(fit.If)


def test_an_unreachable_thrust_slope_is_a_sentence_about_the_polynomial():
    with pytest.raises(calibration.InferenceError, match=r"no stick in \[10, 100\] whose "
                       r"slope is Table A.2's"):
        calibration.mass_from_hover_slope(Parameters().replace(c1=-0.5))
