"""Ch. 16.3: the steady-state Kalman filter option of the LQ design and its hover measurement."""

import control as ct
import numpy as np
import pytest

from quadmodel.control import lq
from quadmodel.control.lq_controller import LQController
from quadmodel.errors import QuadmodelError
from quadmodel.model import linear
from quadmodel.model.parameters import ParameterError, Parameters
from quadmodel.studies import lqg
from quadmodel.studies.calibrate import load_calibrated

P = Parameters()


@pytest.fixture(scope="module")
def kalman():
    return lq.design(P, observer="kalman")


def test_gain_is_dlqe_in_predictor_form(kalman):
    disc = linear.discrete(P)
    noise = lq.noise_model(P)
    L, M, poles = ct.dlqe(disc.A, noise.G, disc.C, noise.QN, noise.RN)
    np.testing.assert_allclose(kalman.L, L, rtol=1e-12, atol=0)
    # Predictor gain Phi M H' (H M H' + R)^-1, M the prediction covariance of the DARE.
    S = disc.C @ M @ disc.C.T + noise.RN
    np.testing.assert_allclose(kalman.L, disc.A @ M @ disc.C.T @ np.linalg.inv(S),
                               rtol=1e-9, atol=1e-12)
    M_next = (disc.A @ M @ disc.A.T + noise.G @ noise.QN @ noise.G.T
              - disc.A @ M @ disc.C.T @ np.linalg.solve(S, disc.C @ M @ disc.A.T))
    np.testing.assert_allclose(M_next, M, rtol=1e-8, atol=1e-14)
    # The observer LQController runs, Phi - L H, has the poles dlqe reports.
    eig = np.linalg.eigvals(disc.A - kalman.L @ disc.C)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(kalman.observer_poles),
                               atol=1e-9)


def test_observer_poles_inside_unit_circle(kalman):
    assert kalman.observer == "kalman"
    assert np.max(np.abs(kalman.observer_poles)) < 1
    cal = lq.design(load_calibrated(), observer="kalman")
    assert np.max(np.abs(cal.observer_poles)) < 1
    # Slower than Algorithm 2's (the point of a noise model): the filter trusts the model.
    assert np.min(np.abs(kalman.observer_poles)) > np.max(np.abs(lq.design(P).observer_poles))


def test_calibrated_forces_enter_the_noise_model():
    cal = load_calibrated()
    q = np.diag(lq.noise_model(cal).QN)
    assert q.shape == (len(lq.NOISE_CHANNELS),)
    np.testing.assert_allclose(q[4:], [2 * cal.dist_sigma_x ** 2 * cal.dist_tau_x / cal.T,
                                       2 * cal.dist_sigma_y ** 2 * cal.dist_tau_y / cal.T,
                                       2 * cal.dist_sigma_z ** 2 * cal.dist_tau_z / cal.T])
    assert np.all(np.diag(lq.noise_model(P).QN)[4:] == 0)
    # More process noise, a faster filter.
    assert (np.max(np.abs(lq.design(cal, observer="kalman").L))
            > np.max(np.abs(lq.design(P, observer="kalman").L)))


def test_default_design_unchanged(kalman):
    d0, d1 = lq.design(P), lq.design(P, observer="algorithm-2")
    assert d0.observer == "algorithm-2"
    np.testing.assert_array_equal(d0.L, d1.L)
    disc = linear.discrete(P)
    np.testing.assert_array_equal(d0.L, lq.observer_gain(disc, lq.observer_poles(disc,
                                                                                   P.p_scale)))
    # The noise-model fields do not touch Algorithm 2; the regulator is the same for both.
    other = P.replace(kf_sigma_stick=5.0, kf_sigma_fz=0.5)
    np.testing.assert_array_equal(lq.design(other).L, d0.L)
    for name in ("Ks", "Kr", "Ki"):
        np.testing.assert_array_equal(getattr(kalman, name), getattr(d0, name))
    LQController(P, kalman)                     # the runtime takes the Kalman L as it is


def test_lqg_stick_noise_below_algorithm_2_at_ch_5_2_variance():
    t = lqg.hover_table(P, [0.002], duration=8.0, runs=2, transient=3.0).set_index("observer")
    # Measured on this short hover: Algorithm 2 saturates 99 % of samples (stick RMS 86),
    # the Kalman loop never (1.2); ratio 74 (115 on 8 x 60 s).
    assert t.loc["algorithm-2", "saturated"] > 0.5
    assert t.loc["kalman", "saturated"] == 0
    assert t.loc["kalman", "noise_ratio"] > 20
    assert t.loc["kalman", "hover_max"] < 0.5


@pytest.mark.parametrize("changes, match", [
    ({"vicon_variance": -0.002}, "vicon_variance"),
    ({"kf_sigma_stick": -1.0}, "kf_sigma_stick"),
    ({"kf_sigma_stick": 0.0}, "kf_sigma_stick"),
    ({"kf_sigma_fz": 0.0}, "kf_sigma_fz"),
])
def test_bad_noise_parameters_refused(changes, match):
    with pytest.raises(ParameterError, match=match):
        P.replace(**changes)


def test_bad_input_refused():
    with pytest.raises(lq.DesignError, match="vicon_variance must be > 0"):
        lq.design(P.replace(vicon_variance=0.0), observer="kalman")
    with pytest.raises(lq.DesignError, match="observer must be one of"):
        lq.design(P, observer="luenberger")
    with pytest.raises(lqg.LQGError, match="Vicon variance"):
        lqg.hover_table(P, [-0.002])
    with pytest.raises(lqg.LQGError, match="at least one"):
        lqg.hover_table(P, [])
    with pytest.raises(lqg.LQGError, match="runs"):
        lqg.hover_noise(P, runs=0)
    with pytest.raises(lqg.LQGError, match="transient"):
        lqg.hover_noise(P, duration=2.0, transient=5.0)
    with pytest.raises(lqg.LQGError, match="Parameters"):
        lqg.hover_noise({"vicon_variance": 0.002})
    assert issubclass(lqg.LQGError, QuadmodelError)
