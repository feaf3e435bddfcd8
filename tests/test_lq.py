import control as ct
import numpy as np
import pytest
import scipy.linalg

from quadmodel import scorecard
from quadmodel import published
from quadmodel.model import linear
from quadmodel.control import lq

from quadmodel.model.parameters import Parameters

Q1E, Q2, KI = lq.weights(Parameters())


@pytest.fixture(scope="module")
def disc():
    return linear.discrete(Parameters())


def random_problem(rng, n=4, k=2):
    A = rng.normal(size=(n, n))
    A /= 1.1 * max(1.0, np.max(np.abs(np.linalg.eigvals(A))))
    B = rng.normal(size=(n, k))
    M = rng.normal(size=(n, n))
    Q1 = M @ M.T + 0.1 * np.eye(n)
    N = rng.normal(size=(k, k))
    Q2 = N @ N.T + 0.1 * np.eye(k)
    return A, B, Q1, Q2


def test_value_iteration_converges_to_the_dare_solution_for_random_weightings():
    rng = np.random.default_rng(2009)
    for _ in range(20):
        A, B, Q1, Q2 = random_problem(rng)
        K, S, _ = ct.dlqr(A, B, Q1, Q2)
        # K satisfies eq. 11.20-11.21 and stabilises.
        S_dare = Q1 + A.T @ S @ A - A.T @ S @ B @ np.linalg.solve(Q2 + B.T @ S @ B, B.T @ S @ A)
        np.testing.assert_allclose(S, S_dare, rtol=1e-9, atol=1e-9)
        assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1
        errors = []
        for rtol in (1e-3, 1e-6, 1e-9):
            vi = lq.value_iteration(A, B, Q1, Q2, rtol=rtol)
            assert vi.converged
            errors.append(np.linalg.norm(vi.K - K) / np.linalg.norm(K))
        assert errors[-1] < 1e-6
        assert errors[2] <= errors[0] + 1e-15


def test_algorithm_1_on_the_quadrotor_stops_short_of_dlqr(disc):
    Q1 = disc.C.T @ Q1E @ disc.C
    vi = lq.value_iteration(disc.A, disc.B, Q1, Q2)
    K, _, _ = ct.dlqr(disc.A, disc.B, Q1, Q2)
    rel = np.linalg.norm(vi.K - K) / np.linalg.norm(K)
    assert vi.converged and 300 < vi.iterations < 600
    assert 1e-6 < rel < 1e-3


def test_dare_solver_fails_on_the_reference_augmented_system(disc):
    Phi, Gamma, _, Q1 = lq.reference_augmented(disc, Q1E)
    with pytest.raises((ValueError, np.linalg.LinAlgError)):
        scipy.linalg.solve_discrete_are(Phi, Gamma, Q1, Q2)


def test_reference_design_equals_algorithm_1_on_the_augmented_system(disc):
    design = lq.reference_design(disc, Q2, Q1E)
    Phi, Gamma, _, Q1 = lq.reference_augmented(disc, Q1E)
    vi = lq.value_iteration(Phi, Gamma, Q1, Q2, rtol=1e-12)
    np.testing.assert_allclose(vi.K[:, :15], design.Ks, rtol=0, atol=1e-6 * np.abs(design.Ks).max())
    np.testing.assert_allclose(vi.K[:, 15:], design.Kr, rtol=0, atol=1e-6 * np.abs(design.Kr).max())


def test_kr_is_minus_ks_on_the_referenced_outputs(disc):
    design = lq.reference_design(disc, Q2, Q1E)
    np.testing.assert_allclose(design.Kr, -design.Ks @ disc.C.T @ lq.H_R, atol=1e-8)


ROUND_Q2 = (0.0015, 0.0015, 0.055, 0.0005)
# The weights the project stored before the inverse-LQ objective was stated (relative least
# squares on the DARE gains): the yaw row and Kr missed their printed digits with them.
PREVIOUS_Q2 = (0.0015069, 0.0015004, 0.055176, 0.00050284)


@pytest.fixture(scope="module")
def fit():
    return lq.fit_input_weights(Parameters())


@pytest.mark.slow
def test_the_fit_reproduces_every_printed_gain_within_its_tolerance(fit):
    assert fit.converged and len(fit.gains) == 19      # 15 of eq. 11.56, 4 of eq. 11.55
    assert np.all(np.abs(fit.residual) <= 1)           # half-unit + eq. 4.4-4.6 rounding
    # Within the printed digits alone: all but four entries of the roll and pitch rows,
    # whose misfit the propagated rounding of b0_phi and b0_theta covers.
    outside = {g.label for g, e in zip(fit.gains, fit.half_units) if abs(e) > 1}
    assert outside == {"Ks[S_phi, phi]", "Ks[S_phi, v2]", "Ks[S_phi, w_phi]",
                       "Ks[S_theta, theta]"}
    assert np.max(np.abs(fit.half_units)) < 12.5         # phi: 0.06 on 310.41
    assert np.median(np.abs(fit.relative_error[:15])) < 0.0002
    assert np.max(np.abs(fit.relative_error)) < 0.0125   # the 0.30 entry, rounding 1.7 %


@pytest.mark.slow
def test_the_fit_minimises_the_objective(fit):
    p = Parameters()
    for start in (ROUND_Q2, PREVIOUS_Q2):
        np.testing.assert_allclose(lq.fit_input_weights(p, start).q2, fit.q2, rtol=2e-5)
    assert fit.objective < 3.0
    assert fit.objective <= lq.inverse_lq(p, ROUND_Q2).objective
    assert lq.inverse_lq(p, PREVIOUS_Q2).objective > 1000 * fit.objective
    # Each weight moved alone (0.02 % for the sticks, 0.2 % for F_z: a few half-units on
    # the position gains, above the ~0.05 jumps of Algorithm 1's stopping iteration).
    for k, step in enumerate((2e-4, 2e-4, 2e-3, 2e-4)):
        for sign in (-1.0, 1.0):
            q = fit.q2.copy()
            q[k] *= 1 + sign * step
            assert lq.inverse_lq(p, q).objective > fit.objective


@pytest.mark.slow
def test_the_defaults_are_the_fit_to_the_stored_five_digits(fit):
    p = Parameters()
    stored = (p.q2_phi, p.q2_theta, p.q2_z, p.q2_psi)
    assert stored == tuple(float(f"{q:.4e}") for q in fit.q2)
    defaults = lq.inverse_lq(p, stored)
    assert np.all(np.abs(defaults.residual) <= 1)
    assert defaults.objective <= lq.inverse_lq(p, ROUND_Q2).objective


def test_the_objective_uses_the_scorecards_algorithm_1_gains():
    p = Parameters()
    at_defaults = lq.inverse_lq(p, np.diag(Q2))
    by_id = {}
    for g, c in zip(at_defaults.gains, at_defaults.computed):
        by_id.setdefault(g.entry_id, []).append(c)
    for e in scorecard.load_published():
        if e["id"] in by_id:
            np.testing.assert_allclose(scorecard.evaluate(e, p).computed, by_id[e["id"]],
                                       rtol=0, atol=1e-12)
    # ... and that is not the DARE solution: on the roll and pitch position gains the two
    # differ by more than the printed rounding.
    ref = lq.reference_design(linear.discrete(p), Q2, Q1E)
    K = np.hstack([ref.Ks, ref.Kr])
    gap = np.array([(K[g.row, g.column] - c) / g.half_unit
                    for g, c in zip(at_defaults.gains, at_defaults.computed)])
    labels = [g.label for g in at_defaults.gains]
    assert abs(gap[labels.index("Ks[S_phi, y]")]) > 2
    assert abs(gap[labels.index("Ks[S_theta, x]")]) > 2
    assert abs(gap[labels.index("Ks[S_psi, psi]")]) < 0.01


def test_input_rounding_covers_the_inner_gains_not_the_position_gains():
    at_defaults = lq.inverse_lq(Parameters(), np.diag(Q2))
    spread = dict(zip((g.label for g in at_defaults.gains),
                      at_defaults.input_rounding / at_defaults.half_unit))
    assert spread["Ks[S_phi, y]"] < 0.1 and spread["Ks[S_theta, x]"] < 0.1
    assert spread["Ks[S_phi, phi]"] > 12.5 and spread["Ks[S_theta, theta]"] > 8.5
    # No printed transfer-function coefficient enters the vertical channel.
    assert spread["Ks[F_z, z]"] < 1e-6 and spread["Ks[F_z, v3]"] < 1e-6


def test_the_yaw_row_as_printed_cannot_be_reproduced():
    as_printed = lq.inverse_lq(Parameters(), np.diag(Q2), lq.printed_gains(as_printed=True))
    labels = {g.label: r for g, r in zip(as_printed.gains, as_printed.residual)}
    # The yaw stick does not reach the pitch rates: those two gains are 0, not 13.07, 0.45.
    assert abs(labels["Ks[S_psi, w_theta]"]) > 100 and abs(labels["Ks[S_psi, wd_theta]"]) > 5


def test_inverse_lq_rejects_bad_weights_and_leaves_them_alone():
    q = np.array(ROUND_Q2)
    lq.inverse_lq(Parameters(), q)
    np.testing.assert_array_equal(q, ROUND_Q2)
    with pytest.raises(lq.DesignError, match="four diagonal"):
        lq.inverse_lq(Parameters(), [0.0015, 0.0015, 0.055])
    with pytest.raises(lq.DesignError, match="> 0"):
        lq.fit_input_weights(Parameters(), [0.0015, -0.0015, 0.055, 0.0005])


def test_observer_poles_of_algorithm_2_are_eq_11_31(disc):
    np.testing.assert_allclose(lq.observer_poles(disc),
                               published.value("eq-11.31-observer-poles"),
                               atol=published.half_unit("eq-11.31-observer-poles"))


@pytest.mark.parametrize("method", ["varga", "yt"])
def test_both_placement_methods_place_the_observer_poles(disc, method):
    poles = lq.observer_poles(disc)
    L = lq.observer_gain(disc, poles, method=method)
    placed = np.sort(np.linalg.eigvals(disc.A - L @ disc.C).real)
    np.testing.assert_allclose(placed, np.sort(poles), atol=1e-6)


def test_bad_weights_are_rejected(disc):
    Q1 = disc.C.T @ Q1E @ disc.C
    with pytest.raises(lq.DesignError, match="positive definite"):
        lq.value_iteration(disc.A, disc.B, Q1, np.zeros((4, 4)))
    with pytest.raises(lq.DesignError, match="shapes"):
        lq.value_iteration(disc.A, disc.B, Q1, np.eye(3))
    with pytest.raises(lq.DesignError, match="semi-definite"):
        lq.value_iteration(disc.A, disc.B, -Q1, np.eye(4))
    with pytest.raises(lq.DesignError, match="p_scale"):
        lq.observer_poles(disc, p_scale=0)


def test_design_follows_parameter_overrides():
    base, heavier = lq.design(), lq.design(Parameters().replace(m=0.5, q2_z=0.1))
    assert not np.allclose(base.Ks[2], heavier.Ks[2])
    np.testing.assert_allclose(base.Ks[[0, 1, 3]], heavier.Ks[[0, 1, 3]], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(base.Ki, KI)
    assert KI[0, 1] == -1.5 and KI[1, 0] == 1.5 and KI[2, 2] == -2 and KI[3, 5] == -0.6


def test_value_iteration_history_decreases_to_the_stopping_distance(disc):
    Q1 = disc.C.T @ Q1E @ disc.C
    K, _, _ = ct.dlqr(disc.A, disc.B, Q1, Q2)
    vi = lq.value_iteration(disc.A, disc.B, Q1, Q2, reference=K)
    assert len(vi.history) == vi.iterations
    assert vi.history[-1] < 1e-3 < vi.history[0]


def test_yaw_scheduling_rotates_the_position_error_into_the_heading_frame():
    design = lq.design()
    Ks = design.Ks
    psi = 0.7
    Ks_psi = lq.yaw_scheduled(Ks, psi, (0, 1))
    np.testing.assert_array_equal(lq.yaw_scheduled(Ks, 0.0, (0, 1)), Ks)
    # An earth-frame error seen from a vehicle yawed by psi gives the command the unrotated
    # design gives for that error expressed in the vehicle's heading frame.
    e_earth = np.array([0.3, -0.2])
    c, s = np.cos(psi), np.sin(psi)
    e_heading = np.array([[c, s], [-s, c]]) @ e_earth
    x_earth = np.zeros(15)
    x_earth[:2] = e_earth
    x_heading = np.zeros(15)
    x_heading[:2] = e_heading
    np.testing.assert_allclose(Ks_psi @ x_earth, Ks @ x_heading, atol=1e-12)
    assert np.all(Ks_psi[:, 2:] == Ks[:, 2:])
