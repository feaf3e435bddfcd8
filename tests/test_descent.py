"""Descent control (ch. 16.1): the ground-effect linearisation, the z-loop margins at each
height and the feed-forward stick."""

import numpy as np
import pytest

from quadmodel.control import descent as D
from quadmodel.control.closedloop import Loop
from quadmodel.errors import QuadmodelError
from quadmodel.model import forces, ground_effect, linear
from quadmodel.model.parameters import Parameters

P = Parameters()


def test_far_from_the_ground_the_margins_are_the_printed_z_loop_margins():
    far = D.descent_margins(P, heights=(1000.0,)).iloc[0]
    ref = Loop(P).margins("z", "plant-input")       # the existing ch. 13 computation
    assert far.gm_db == pytest.approx(20 * np.log10(ref.gain_margin), abs=1e-4)
    assert far.gm_low_db == pytest.approx(20 * np.log10(ref.lower_gain_margin), abs=1e-3)
    assert far.pm_deg == pytest.approx(ref.phase_margin, abs=1e-4)
    assert far.w_gc == pytest.approx(ref.w_gc, rel=1e-5)


def test_far_loop_equals_loop_at_input():
    w = np.geomspace(1e-3, 300, 60)
    mine = linear.frequency_response(D.z_loop(1e6, P, reduce=False), w)
    ref = linear.frequency_response(Loop(P).loop_at_input("F_z"), w)
    np.testing.assert_allclose(mine, ref, rtol=1e-6)
    assert D.z_loop(0.1, P).nstates == 5


@pytest.mark.parametrize("compensated", [False, True])
@pytest.mark.parametrize("h", [0.05, 0.1, 0.3])
def test_stability_margins_agree_with_the_independent_scan(h, compensated):
    row = D.descent_margins(P, heights=(h,), compensated=compensated).iloc[0]
    m = linear.margins(D.z_loop(h, P, compensated=compensated, reduce=False), points=2500)
    assert row.gm_db == pytest.approx(20 * np.log10(m.gain_margin), abs=1e-3)
    assert row.pm_deg == pytest.approx(m.phase_margin, abs=1e-3)


def test_ground_effect_lowers_the_gain_margin_by_the_force_gain():
    t = D.descent_margins(P, heights=(0.05, 1000.0))
    assert t.gain[0] > 1.2 and t.gm_db[0] < t.gm_db[1] - 1.5
    assert t.stable.all()


def test_stiffness_is_positive_and_the_cheeseman_bennett_derivative():
    R = ground_effect.rotor_geometry(P).R
    for h in (0.06, 0.1, 0.3):
        lin = D.linearise(h, P)
        k = 1 / (1 - (R / (4 * h)) ** 2)
        dk = -k ** 2 * 2 * (R / 4) ** 2 / h ** 3          # analytic d/dh
        assert lin.dk_dh == pytest.approx(dk, rel=1e-6)
        assert lin.stiffness == pytest.approx(-dk * P.hover_force / k, rel=1e-6)
        assert lin.stiffness > 0                           # thrust grows as height falls
    assert D.linearise(0.04, P).stiffness == 0.0           # held below the cap
    assert D.linearise(0.05, P).stiffness > D.linearise(0.06, P).stiffness


def test_compensation_cancels_the_gain_and_matches_the_stiffness():
    lin = D.linearise(0.07, P, compensated=True)
    assert lin.gain == pytest.approx(1.0, abs=1e-12)
    assert lin.stiffness_hat == pytest.approx(lin.stiffness, rel=1e-12)


@pytest.mark.parametrize("model", ground_effect.MODELS)
def test_feedforward_stick_gives_thrust_over_k(model):
    rng = np.random.default_rng(0)
    S = rng.uniform(-95, 60, 500)
    h = rng.uniform(0.01, 1.0, 500)
    S_in, h_in = S.copy(), h.copy()
    out = D.feedforward_stick(S, h, P, model)
    k = D.multiplier(np.maximum(h, ground_effect.Z_OVER_R_MIN * 0.1), P, model)
    np.testing.assert_allclose(forces.thrust(out, P), forces.thrust(S, P) / k, rtol=1e-12)
    np.testing.assert_array_equal(S, S_in)
    np.testing.assert_array_equal(h, h_in)
    assert np.all(out >= S)                                # less thrust: more stick


def test_feedforward_stick_clips_and_broadcasts():
    assert D.feedforward_stick(100.0, 0.05, P) == 100.0
    assert D.feedforward_stick(150.0, 0.5, P) == D.feedforward_stick(100.0, 0.5, P)
    assert D.feedforward_stick(np.zeros((3, 1)), np.array([0.1, 0.2]), P).shape == (3, 2)
    assert D.feedforward_stick(20.0, 0.01, P) == D.feedforward_stick(20.0, 0.05, P)


@pytest.mark.parametrize("call", [
    lambda: D.feedforward_stick(30.0, -0.1, P),
    lambda: D.feedforward_stick(30.0, 0.0, P),
    lambda: D.feedforward_stick(np.nan, 0.1, P),
    lambda: D.feedforward_stick(30.0, 0.1, P, "nope"),
    lambda: D.descent_margins(P, heights=(0.1, -0.2)),
    lambda: D.descent_margins(P, model="nope"),
    lambda: D.descent_margins(P, heights=()),
    lambda: D.descent_margins("P"),
    lambda: D.linearise([0.1, 0.2], P),
])
def test_bad_input_is_refused_in_one_line(call):
    with pytest.raises(D.DescentError) as e:
        call()
    assert isinstance(e.value, QuadmodelError) and "\n" not in str(e.value)
