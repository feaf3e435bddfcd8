"""The velocity feed-forward of both controllers (not in the report): a reference moving at
constant velocity is held with no position error, against the model's drag if assumed;
without it the loop trails by its lag. Zero feed-forward is the report's controller, bit
for bit."""

import control as ct
import numpy as np
import pytest

from quadmodel.control import lq, pid
from quadmodel.control import lq_controller as lqc
from quadmodel.control.closedloop import Loop
from quadmodel.model import linear
from quadmodel.model.parameters import Parameters
from quadmodel.simulation.estimators import loop_lag

P = Parameters()
DESIGN = lq.design(P)
T = P.T


#: [rad/s] The frequency the lags are read at: about the platform's median velocity
#: frequency of ch. 16's random paths (`estimators.platform_frequency`, 0.3 m/s).
OMEGA = 0.3


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_the_lq_loop_with_feedforward_has_almost_no_lag(axis):
    """The phase delay at OMEGA (`estimators.loop_lag`, the predictor's lead): about 1 s
    for x, y and 0.12 s for z without feed-forward, within 0.03 s of none with it."""
    loop = Loop(P)
    plain, fed = (loop_lag(loop.tracking(axis, f), OMEGA) for f in (False, True))
    assert abs(fed) < 0.03
    assert plain > (0.9 if axis != "z" else 0.1)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_pid_loop_with_feedforward_has_almost_no_lag(axis):
    """Without: 0.84 s for x, y and 1.5 s for z; with: within 0.06 s of none (it leads)."""
    plain = loop_lag(pid.pid_closed_loop(P)[axis, axis], OMEGA)
    fed = loop_lag(pid.pid_closed_loop(P, feedforward=True)[axis, axis], OMEGA)
    assert abs(fed) < 0.06
    assert plain > 0.8


def test_without_drag_the_lq_feedforward_is_the_velocity_columns_plus_the_inflow():
    Kff = lq.velocity_feedforward(P, DESIGN)
    v = [linear.STATE_NAMES.index(n) for n in ("v1", "v2", "v3")]
    np.testing.assert_allclose(Kff[:, :2], DESIGN.Ks[:, v[:2]], rtol=1e-12, atol=1e-12)
    # z: the state feedback's v3 column plus the force F_z = -If v3 that holds v3 (eq. 7.10).
    assert Kff[2, 2] == pytest.approx(DESIGN.Ks[2, v[2]] - P.If, rel=1e-12)
    assert np.allclose(Kff[[0, 1, 3], 2], 0.0) and np.allclose(Kff[[2, 3]][:, :2], 0.0)


def _fly_linear_ramp(ctrl, drag: float, speed: float = 0.3, duration: float = 20.0):
    """The LQ controller on the linear plant of eq. 7.21 plus a horizontal drag [N s/m],
    tracking ``x_ref = speed t`` with the ramp's velocity fed forward: x error [m] at the
    end (trail > 0)."""
    sys = linear.continuous(P)
    A = np.array(sys.A)
    for n in ("v1", "v2"):
        A[linear.STATE_NAMES.index(n), linear.STATE_NAMES.index(n)] -= drag / P.m
    disc = ct.c2d(ct.ss(A, sys.B, sys.C, 0), T)
    Phi, Gamma = np.array(disc.A), np.array(disc.B)
    x = np.zeros(15)
    ctrl.reset(x[:6])
    for k in range(int(duration / T)):
        sticks = ctrl.step(x[:6], [speed * k * T, 0.0, 0.0, 0.0], [speed, 0.0, 0.0])
        u = sticks.copy()
        u[2] = ctrl.force_from_stick(sticks[2])
        x = Phi @ x + Gamma @ u
    return speed * (k + 1) * T - x[0]


def test_the_lq_feedforward_holds_the_drag_it_assumes():
    """On a plant with 0.4 N s/m of drag (the flight twin's), 20 s into a 0.3 m/s ramp: the
    controller that assumes it trails by under a millimetre, the one that assumes none by
    about two centimetres (its integrator still winding up)."""
    matched = _fly_linear_ramp(lqc.LQController(P, DESIGN, drag=0.4), drag=0.4)
    plain = _fly_linear_ramp(lqc.LQController(P, DESIGN), drag=0.4)
    assert abs(matched) < 1e-3 < 1e-2 < plain


def test_the_pid_feedforward_gains_hold_the_tilt_against_drag():
    slope = pid.forces.thrust_slope(pid.forces.hover_stick(P), P)
    np.testing.assert_allclose(pid.pid_feedforward(P), [P.pid_K, P.pid_K,
                                                        1 + P.If / (slope * P.pid_kp_vz)])
    with_drag = pid.pid_feedforward(P, drag=0.4)
    assert with_drag[:2] == pytest.approx(P.pid_K + 0.4 / (P.m * P.g))
    with pytest.raises(pid.PIDError, match="drag"):
        pid.pid_feedforward(P, drag=-1.0)


#: Per controller: its module, the name of its compiled step, the report's controller and
#: one whose feed-forward assumes the twin's drag.
CONTROLLERS = {
    "LQ": (lqc, "_lq_step_compiled", lambda: lqc.LQController(P, DESIGN),
           lambda: lqc.LQController(P, DESIGN, drag=0.4)),
    "PID": (pid, "_pid_step_compiled", lambda: pid.PIDController(P),
            lambda: pid.PIDController(P, drag=0.4))}


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("which", list(CONTROLLERS))
def test_zero_feedforward_is_the_report_controller_bit_for_bit(monkeypatch, flight_signals,
                                                                which, compiled):
    """A controller whose feed-forward assumes a drag, fed a zero velocity, steps exactly as
    the report's controller (no `v_ref`), on either path."""
    module, name, report, fed = CONTROLLERS[which]
    if compiled and getattr(module, name) is None:
        pytest.skip("numba is not installed")
    if not compiled:
        monkeypatch.setattr(module, name, None)
    y, r = flight_signals(K=120, B=3)
    a, b = report(), fed()
    a.reset(y[0])
    b.reset(y[0])
    for yk, rk in zip(y, r):
        assert np.array_equal(a.step(yk, rk), b.step(yk, rk, np.zeros(3)))
    assert np.array_equal(a.integrators, b.integrators)


@pytest.mark.parametrize("which", list(CONTROLLERS))
def test_compiled_and_numpy_steps_agree_with_feedforward(monkeypatch, flight_signals, which):
    module, name, _, fed = CONTROLLERS[which]
    kernel = getattr(module, name)
    if kernel is None:
        pytest.skip("numba is not installed")
    y, r = flight_signals(K=200, B=3)
    v = np.random.default_rng(3).normal(0.0, 0.3, (len(y), 3, 3))
    a, b = fed(), fed()
    a.reset(y[0])
    b.reset(y[0])
    for yk, rk, vk in zip(y, r, v):
        ua = a.step(yk, rk, vk)
        monkeypatch.setattr(module, name, None)
        ub = b.step(yk, rk, vk)
        monkeypatch.setattr(module, name, kernel)
        np.testing.assert_allclose(ua, ub, rtol=1e-11, atol=1e-11)
    assert not np.allclose(v, 0.0)


@pytest.mark.parametrize("make, error", [(lambda: lqc.LQController(P, DESIGN),
                                          lqc.LQControllerError),
                                         (lambda: pid.PIDController(P), pid.PIDError)],
                         ids=["LQ", "PID"])
@pytest.mark.parametrize("v_ref, match", [([0.3, 0.0], "3 entries"),
                                          ([0.3, np.nan, 0.0], "non-finite"),
                                          (np.zeros((2, 3)), "does not fit the batch"),
                                          ("fast", "numeric")])
def test_a_bad_velocity_reference_is_named(make, error, v_ref, match):
    ctrl = make()
    ctrl.reset(np.zeros(6))
    before = ctrl.integrators
    with pytest.raises(error, match=match):
        ctrl.step(np.zeros(6), np.zeros(4), v_ref)
    assert np.array_equal(ctrl.integrators, before)


def test_a_negative_assumed_drag_is_refused():
    with pytest.raises(lqc.LQControllerError, match="drag"):
        lqc.LQController(P, DESIGN, drag=-0.1)


@pytest.mark.parametrize("gain", [0.0, -0.3, float("nan"), "high", True])
def test_an_assumed_thrust_gain_must_be_a_positive_number(gain):
    with pytest.raises(lqc.LQControllerError, match="thrust_gain"):
        lqc.LQController(P, DESIGN, thrust_gain=gain)
    with pytest.raises(pid.PIDError, match="thrust_gain"):
        pid.PIDController(P, thrust_gain=gain)


def test_the_assumed_thrust_gain_scales_the_collective_only():
    """A third of the model's thrust slope: the collective's stick per newton triples, the
    other sticks are unchanged."""
    y, r = np.zeros(6), np.array([0.0, 0.0, -0.1, 0.0])
    a, b = lqc.LQController(P, DESIGN), lqc.LQController(P, DESIGN, thrust_gain=1 / 3)
    a.reset(y + [0.1, 0, 0, 0, 0, 0])
    b.reset(y + [0.1, 0, 0, 0, 0, 0])
    ua, ub = a.step(y, r), b.step(y, r)
    assert ub[2] - b.s_hover == pytest.approx(3 * (ua[2] - a.s_hover))
    assert np.array_equal(ua[[0, 1, 3]], ub[[0, 1, 3]])
