"""The platform estimator of ch. 16.2 (`quadmodel.simulation.estimators`)."""

import control as ct
import numpy as np
import pytest

from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters
from quadmodel.simulation import estimators as E
from quadmodel.simulation.platform import random_path, tracking_reference

T = Parameters().T
CV = E.constant_velocity(0.014, T)
SINGER = E.singer(0.005, 1.5, T)


@pytest.mark.parametrize("model", [CV, SINGER], ids=["CV", "Singer"])
def test_steady_state_gain_is_dlqe(model):
    L, P, _ = ct.dlqe(model.Phi, np.eye(model.n), model.H, model.Qd, [[model.r]])
    g = E.steady_state_gain(model)
    np.testing.assert_allclose(g.L, L, rtol=1e-12)
    np.testing.assert_allclose(g.P, P, rtol=1e-12)
    # P is the fixed point of the a-priori Riccati recursion.
    Pf = P - P @ model.H.T @ np.linalg.inv(model.H @ P @ model.H.T + model.r) @ model.H @ P
    np.testing.assert_allclose(model.Phi @ Pf @ model.Phi.T + model.Qd, P, rtol=1e-8)
    np.testing.assert_allclose(g.Pf, Pf, rtol=1e-8, atol=1e-14)
    assert np.all(np.abs(g.E) < 1)


def test_constant_velocity_discretisation_is_the_textbook_one():
    q = CV.intensity
    np.testing.assert_allclose(CV.Phi, [[1, T], [0, 1]], rtol=1e-12)
    np.testing.assert_allclose(CV.Qd, q * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]]),
                               rtol=1e-9)


@pytest.mark.slow
def test_error_variance_matches_the_predicted_covariance():
    # A path drawn from the constant-velocity model itself: white acceleration, Vicon noise.
    K, runs = 4000, 20
    rng = np.random.default_rng(7)
    g = E.steady_state_gain(CV)
    errs, errs_f = [], []
    for _ in range(runs):
        w = rng.multivariate_normal(np.zeros(2), CV.Qd, size=K)
        x = np.zeros((K, 2))
        x[0] = [0.0, 0.3]
        for k in range(1, K):
            x[k] = CV.Phi @ x[k - 1] + w[k - 1]
        z = x[:, 0] + np.sqrt(CV.r) * rng.standard_normal(K)
        sys = E.predictor(CV, 0.0)
        # The state output of the predictor system is x_hat(k|k-1).
        st = ct.forced_response(sys, np.arange(K) * T, z, X0=x[0], return_x=True).states.T
        errs.append((x - st)[500:])
        errs_f.append((x[:, 0] - E.predict(CV, z, 0.0, x0=x[0]))[500:])
    e = np.concatenate(errs)
    var = e.var(axis=0)
    # 20 runs x 3500 correlated samples: relative sampling error of a variance of a few %.
    np.testing.assert_allclose(var, np.diag(g.P), rtol=0.1)
    assert np.var(np.concatenate(errs_f)) == pytest.approx(g.Pf[0, 0], rel=0.1)
    assert g.Pf[0, 0] < CV.r          # filtering beats the raw measurement


@pytest.mark.parametrize("model", [CV, SINGER], ids=["CV", "Singer"])
def test_lead_is_an_exact_shift_on_a_straight_line(model):
    t = np.arange(1000) * T
    v, lead = np.array([0.3, -0.2]), 0.9
    z = np.array([0.1, 0.4]) + np.outer(t, v)
    x0 = np.zeros((model.n, 2))
    x0[0], x0[1] = z[0], v
    np.testing.assert_allclose(E.predict(model, z, lead, x0=x0), z + lead * v, atol=1e-9)
    # From rest at the first sample it converges to the same shift.
    late = E.predict(model, z, lead)[-100:]
    np.testing.assert_allclose(late, (z + lead * v)[-100:], atol=1e-6)


def test_eq_12_1_positions_are_the_tracking_reference():
    q = random_path(20.0, 3, T)
    xy = E.eq_12_1_positions(q, 0.8)
    ref = tracking_reference(q, 0.8)
    for k in (0, 517, 2000):
        np.testing.assert_allclose(xy[k], ref(k * T)[:2], atol=1e-12)
    pref = E.predicted_reference([q], [xy], 0.8)
    for k in (0, 517, 2000):
        np.testing.assert_allclose(pref(k * T), np.atleast_2d(ref(k * T)), atol=1e-12)


def test_statistics_and_lag():
    s = E.platform_statistics(seeds=(100, 101), duration=300.0)
    # Each contact is a stop and a restart of about speed^2 per axis pair: q ~ rate * speed^2.
    rate = 1 / s.between_contacts
    assert s.q == pytest.approx(rate * 0.3**2, rel=0.15)
    assert 0 < s.tau_m < np.pi / (np.pi / 2)           # a turn lasts at most pi / turn_rate
    assert s.sigma_a2 == pytest.approx(s.q / (2 * s.tau_m))
    delay = ct.ss(ct.tf([1], [1, 0], T))               # one sample: a lag of exactly T
    assert E.loop_lag(delay, 0.4) == pytest.approx(T, rel=1e-9)


def test_bad_input_is_refused_and_inputs_are_kept():
    z = np.column_stack([np.arange(50.0), np.arange(50.0)]) * 0.003
    keep = z.copy()
    for bad, match in [((np.nan,) * 5, "finite"), (np.zeros((5, 2, 2)), "shape"),
                       ([1.0], "shape"), ("abc", "numbers")]:
        with pytest.raises(E.EstimatorError, match=match):
            E.predict(CV, bad, 0.5)
    with pytest.raises(E.EstimatorError, match="lead"):
        E.predict(CV, z, -0.1)
    with pytest.raises(E.EstimatorError, match="x0"):
        E.predict(CV, z, 0.5, x0=np.zeros(3))
    with pytest.raises(E.EstimatorError, match="q"):
        E.constant_velocity(-1.0)
    with pytest.raises(E.EstimatorError, match="tau_m"):
        E.singer(0.1, float("inf"))
    with pytest.raises(E.EstimatorError, match="MotionModel"):
        E.steady_state_gain("CV")
    with pytest.raises(E.EstimatorError, match="T"):
        E.kalman_positions(random_path(1.0, 0, 0.02), CV, 0.5)
    assert issubclass(E.EstimatorError, QuadmodelError)
    E.predict(CV, z, 0.5)
    np.testing.assert_array_equal(z, keep)
    assert not CV.Phi.flags.writeable and not CV.Qd.flags.writeable


def test_kalman_positions_filter_the_vicon_noise():
    q = random_path(60.0, 4, T)
    raw = E.vicon_positions(q, VICON_PRECISION_VARIANCE, seed=1)
    est = E.kalman_positions(q, CV, 0.0, seed=1)
    truth = np.column_stack([q.x, q.y])
    straight = np.hypot(q.vx, q.vy) > 0
    straight[:200] = False
    # On the straight segments the error is the filter's own a-posteriori sigma, below
    # the raw Vicon sigma.
    sigma = np.sqrt(E.steady_state_gain(CV).Pf[0, 0])
    assert np.std((est - truth)[straight]) == pytest.approx(sigma, rel=0.1)
    assert sigma < 0.8 * np.std((raw - truth)[straight])
