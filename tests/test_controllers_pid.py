"""The ch. 10 PID controller: runtime object, its linearisation at hover, signs, filters,
loop margins and input handling."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
import numpy as np
import pytest
import sympy as sp

from quadmodel.control import frames
from quadmodel.control import pid
from quadmodel.model import forces, linear, nonlinear, symbolic
from quadmodel.model.parameters import ParameterError, Parameters

P = Parameters()
S_HOVER = forces.hover_stick(P)
SLOPE = float(forces.thrust_slope(S_HOVER, P))


@pytest.fixture(scope="module")
def lti():
    return pid.pid_lti(P)


@pytest.fixture(scope="module")
def closed_loop():
    return pid.pid_closed_loop(P)


@pytest.fixture(scope="module")
def loop_margins():
    return pid.pid_loop_margins(P)


def engaged(y0=np.zeros(6), **kw):
    ctrl = pid.PIDController(P)
    ctrl.reset(y0, **kw)
    return ctrl


def smooth_signals(n=300):
    t = np.arange(n) * P.T
    y = np.stack([np.sin(2 * np.pi * f * t + k) - np.sin(k)
                  for k, f in enumerate((0.3, 0.5, 0.7, 0.9, 1.1, 1.3))], axis=1)
    r = np.stack([np.cos(2 * np.pi * f * t) for f in (0.2, 0.4, 0.6, 0.8)], axis=1)
    return y, r


def runtime_vs_linear(lti, y, r):
    """Runtime sticks (S_col mapped to F_z with the hover slope) and pid_lti outputs."""
    ctrl = engaged(y[0])
    U = np.array([ctrl.step(yk, rk) for yk, rk in zip(y, r)])
    U[:, 2] = -SLOPE * (U[:, 2] - S_HOVER)
    A, B, Cm, D = (np.asarray(M) for M in (lti.A, lti.B, lti.C, lti.D))
    x, out = np.zeros(lti.nstates), []
    for yk, rk in zip(y, r):
        w = np.concatenate([yk - y[0], rk])
        out.append(Cm @ x + D @ w)
        x = A @ x + B @ w
    return U, np.array(out)


# --- gains and filter ---------------------------------------------------------------------

def test_gains_are_table_10_1():
    rows = {r["variable"]: (r["Kp"], r["Ki"], r["Kd"]) for r in pid.pid_table(P)}
    assert rows == {"Position X": (0.2, 0.03, 0), "Position Y": (0.2, 0.03, 0),
                    "Position Z": (0.45, 0.15, 0), "Roll": (200, 0, 0), "Pitch": (200, 0, 0),
                    "velocity Z": (30, 0, 0), "Yaw": (50, 5, 0)}
    assert (P.pid_K, P.pid_cutoff_hz, P.T, pid.STICK_LIMIT) == (0.2, 25.0, 0.01, 100.0)
    assert pid.PIDController(P).limit == pid.STICK_LIMIT


def test_butterworth_is_minus_3_db_at_25_hz_unity_at_dc_and_zero_at_nyquist():
    b, a = pid.pid_butterworth(P)

    def H(f):
        z = np.exp(2j * np.pi * f * P.T)
        return np.polyval(b, z) / np.polyval(a, z)

    assert 20 * np.log10(abs(H(25.0))) == pytest.approx(-3.0103, abs=1e-4)
    assert abs(H(0.0)) == pytest.approx(1.0, abs=1e-12)
    assert abs(H(50.0)) < 1e-8
    assert abs(H(24.0)) > 2 ** -0.5 > abs(H(26.0))


def test_runtime_filter_passes_a_25_hz_derivative_at_minus_3_db():
    # Positions whose backward difference is exactly sin(2 pi 25 t): the filtered velocity
    # must settle to amplitude 1/sqrt(2) (the filter poles are at |z| = 0.41: fast).
    k = np.arange(200)
    d = np.sin(2 * np.pi * 25.0 * k * P.T + 0.3)
    pos = P.T * np.cumsum(d)
    sv = pid.PIDStateVector(P)
    sv.reset(np.zeros(6))
    v = np.array([sv.step(np.r_[pk, 0, 0, 0, 0, 0])[6] for pk in pos])
    w = 2 * np.pi * 25.0 * k[100:] * P.T
    coef, *_ = np.linalg.lstsq(np.c_[np.sin(w), np.cos(w)], v[100:], rcond=None)
    assert np.hypot(*coef) == pytest.approx(2 ** -0.5, rel=1e-9)


def test_state_vector_rotates_earth_velocity_and_euler_rates_into_the_body_frame():
    # Yawed by +90 deg: earth +y is body +x (bC_e = C_z(pi/2) maps [0, 1, 0] to [1, 0, 0]).
    sv = pid.PIDStateVector(P)
    psi = np.pi / 2
    sv.reset([0, 0, 0, 0, 0, psi])
    for k in range(1, 60):
        s = sv.step([0, 0.5 * k * P.T, 0, 0, 0, psi])
    np.testing.assert_allclose(s[6:9], [0.5, 0, 0], atol=1e-12)
    # Pitch ramp at 0.2 rad/s with roll 0.3: body rates bH_e [0, 0.2, 0] (eq. 3.7).
    sv.reset([0, 0, 0, 0.3, 0.1, 0])
    for k in range(1, 60):
        s = sv.step([0, 0, 0, 0.3, 0.1 + 0.2 * k * P.T, 0])
    np.testing.assert_allclose(s[9:], [0, 0.2 * np.cos(0.3), -0.2 * np.sin(0.3)], atol=1e-12)


def test_yaw_difference_across_pi_gives_no_rate_spike():
    sv = pid.PIDStateVector(P)
    sv.reset([0, 0, 0, 0, 0, np.pi - 0.001])
    s = sv.step([0, 0, 0, 0, 0, -np.pi + 0.001])      # +0.002 rad through +-pi
    assert s[11] == pytest.approx(0.2 * pid.pid_butterworth(P)[0][0], rel=1e-6)


def test_numeric_rotations_match_the_symbolic_ones():
    rng = np.random.default_rng(3)
    for phi, theta, psi in rng.uniform(-1.2, 1.2, (5, 3)):
        at = {symbolic.phi: phi, symbolic.theta: theta, symbolic.psi: psi}
        np.testing.assert_allclose(frames.body_from_earth(phi, theta, psi),
                                   np.array(symbolic.bC_e().subs(at), dtype=float), atol=1e-14)
        np.testing.assert_allclose(frames.body_rates_matrix(phi, theta),
                                   np.array(sp.Matrix(symbolic.bH_e()).subs(at), dtype=float),
                                   atol=1e-14)
        np.testing.assert_allclose(frames.yaw_rotation(psi), frames.body_from_earth(0, 0, psi), atol=0)


# --- runtime controller vs its linearisation ------------------------------------------------

def test_pid_lti_structure(lti):
    assert lti.dt == P.T and lti.nstates == 13
    assert list(lti.input_labels) == list(pid.PID_MEASUREMENTS) + list(pid.PID_REFERENCES)
    assert list(lti.output_labels) == list(linear.INPUT_NAMES)


def test_runtime_equals_pid_lti_exactly_with_level_attitude(lti):
    # Angles zero: every rotation is the identity and the controller is exactly linear.
    y, r = smooth_signals()
    y[:, 3:] = 0.0
    U, UL = runtime_vs_linear(lti, 0.01 * y, 0.01 * r)
    assert np.max(np.abs(U - UL)) < 1e-10 * np.max(np.abs(UL)) + 1e-12


def test_runtime_agrees_with_pid_lti_to_second_order_in_the_signal(lti):
    # With attitude the rotations bC_e, C_z add terms of second order: the relative
    # difference must be small and shrink in proportion to the amplitude.
    y, r = smooth_signals()
    rel = []
    for amp in (1e-3, 1e-4):
        U, UL = runtime_vs_linear(lti, amp * y, amp * r)
        rel.append(np.max(np.abs(U - UL)) / np.max(np.abs(UL)))
    assert rel[1] < 2e-4                         # measured 1.1e-4 at 1e-4 m / rad
    assert rel[0] / rel[1] == pytest.approx(10.0, rel=0.05)


# --- signs --------------------------------------------------------------------------------

def sticks(y, r, **kw):
    return engaged(y, **kw).step(y, r)


def test_displaced_to_plus_x_commands_positive_pitch():
    u = sticks([0.3, 0, -1, 0, 0, 0], [0, 0, -1, 0])
    assert u[1] > 0 and u[0] == 0 and u[2] == pytest.approx(S_HOVER) and u[3] == 0


def test_displaced_to_plus_y_commands_negative_roll():
    u = sticks([0, 0.3, -1, 0, 0, 0], [0, 0, -1, 0])
    assert u[0] < 0 and u[1] == 0


def test_below_the_reference_commands_more_thrust():
    u = sticks([0, 0, -0.8, 0, 0, 0], [0, 0, -1.0, 0])   # z down: -0.8 is 0.2 m lower
    assert u[2] < S_HOVER
    assert forces.thrust(u[2], P) > P.m * P.g


def test_yaw_error_sign_and_wrap():
    assert sticks([0, 0, -1, 0, 0, 0], [0, 0, -1, 0.2])[3] > 0
    # From +3.0 to -3.0 rad the short way is +0.28 rad through +-pi.
    u = sticks([0, 0, -1, 0, 0, 3.0], [0, 0, -1, -3.0])
    assert u[3] == pytest.approx(P.pid_kp_psi * (2 * np.pi - 6.0), rel=1e-12)


def test_position_error_is_rotated_by_the_yaw():
    # Yawed +90 deg (body x along earth +y) and displaced to earth +y: body x is ahead of
    # the reference, so back off along body x: positive pitch, no roll.
    u = sticks([0, 0.3, -1, 0, 0, np.pi / 2], [0, 0, -1, np.pi / 2])
    assert u[1] == pytest.approx(P.pid_kp_theta * P.pid_kp_y * 0.3, rel=1e-12)
    assert abs(u[0]) < 1e-12


@pytest.mark.slow
def test_every_loop_reduces_its_error_on_the_nonlinear_plant():
    x = np.zeros(15)
    x[:6] = [0.3, -0.3, -0.8, 0, 0, 0.3]
    r = np.array([0, 0, -1.0, 0])
    ctrl = engaged(x[:6])
    e0 = np.abs(x[[0, 1, 2, 5]] - r)
    for _ in range(200):
        x = nonlinear.open_loop(x, ctrl.step(x[:6], r)[None], P, collective="S_col")[-1]
    assert np.all(np.abs(x[[0, 1, 2, 5]] - r) < 0.7 * e0)


# --- engage, integrators, saturation ---------------------------------------------------------

def test_engaging_gives_no_derivative_kick():
    y0 = np.array([0.2, -0.1, -1.0, 0.05, -0.02, 0.4])
    ctrl = engaged(y0)
    u = ctrl.step(y0, [y0[0], y0[1], y0[2], y0[5]])
    np.testing.assert_allclose(ctrl.last_state[6:], 0.0, atol=0)
    np.testing.assert_allclose(u, [-P.pid_kp_phi * y0[3], -P.pid_kp_theta * y0[4], S_HOVER, 0],
                               atol=1e-12)


def test_reset_clears_the_integrators():
    ctrl = engaged()
    r = [0.1, -0.1, 0.1, 0.1]
    first = ctrl.step(np.zeros(6), r)
    for _ in range(50):
        ctrl.step(np.zeros(6), r)
    np.testing.assert_allclose(ctrl.integrators, 51 * P.T * np.array(r), rtol=1e-12)
    assert not np.allclose(ctrl.step(np.zeros(6), r), first)
    ctrl.reset(np.zeros(6))
    np.testing.assert_array_equal(ctrl.integrators, 0.0)
    np.testing.assert_array_equal(ctrl.step(np.zeros(6), r), first)


def test_outputs_saturate_at_100():
    # 10 m short of the reference in x, y and up: pitch -400, roll -400, S_col -102.
    u = sticks([-5, 5, 5, 0, 0, 0], [5, -5, -5, 3])
    np.testing.assert_array_equal(u, [-100, -100, -100, 100])
    u = sticks([5, -5, -5, 0, 0, 0], [-5, 5, 5, -3])
    np.testing.assert_array_equal(u, [100, 100, 100, -100])
    ctrl = engaged()
    for _ in range(300):                                 # no output ever exceeds +-100
        assert np.max(np.abs(ctrl.step([-5, 5, 5, 0.5, -0.5, 0], [5, -5, -5, 3]))) <= 100


def test_u_hover_sets_the_collective_trim():
    assert sticks(np.zeros(6), np.zeros(4), u_hover=10.0)[2] == 10.0


def test_batch_equals_single_runs_and_is_deterministic():
    y, r = smooth_signals(60)
    offsets = np.array([[0.0], [0.01], [-0.02]])
    batch = engaged(np.zeros((3, 6)))
    singles = [engaged(np.zeros(6)) for _ in offsets]
    for yk, rk in zip(y * 0.01, r * 0.01):
        ub = batch.step(yk + offsets, rk)
        us = np.array([c.step(yk + o[0], rk) for c, o in zip(singles, offsets)])
        np.testing.assert_array_equal(ub, us)


# --- bad inputs, no mutation -------------------------------------------------------------

@pytest.mark.parametrize("y, match", [
    (np.zeros(5), "6 entries"), (np.r_[0, 0, np.nan, 0, 0, 0], "non-finite"),
    (np.r_[0, 0, np.inf, 0, 0, 0], "non-finite"), ("abcdef", "numeric"),
    (np.zeros((2, 6)), r"shape \(6,\)"), (3.0, "6 entries")])
def test_bad_measurements_raise(y, match):
    with pytest.raises(pid.PIDError, match=match):
        engaged().step(y, np.zeros(4))


def test_other_misuse_raises():
    with pytest.raises(pid.PIDError, match="reset"):
        pid.PIDController(P).step(np.zeros(6), np.zeros(4))
    with pytest.raises(pid.PIDError, match="4 entries"):
        engaged().step(np.zeros(6), np.zeros(3))
    with pytest.raises(pid.PIDError, match="batch"):
        engaged(np.zeros((3, 6))).step(np.zeros((3, 6)), np.zeros((2, 4)))
    with pytest.raises(pid.PIDError, match="u_hover"):
        engaged(u_hover=150.0)
    with pytest.raises(pid.PIDError, match="u_hover"):
        engaged(u_hover=np.nan)
    with pytest.raises(ParameterError, match="pid_kd_x cannot be set: Table 10.1 has 0"):
        P.replace(pid_kd_x=0.1)
    with pytest.raises(ParameterError, match="pid_ki_phi cannot be set"):
        P.replace(pid_ki_phi=0.1)
    with pytest.raises(ParameterError, match="'pid_kp_x' must be finite"):
        P.replace(pid_kp_x=np.inf)
    with pytest.raises(ParameterError, match="'pid_kp_vz' must be >= 0"):
        P.replace(pid_kp_vz=-30.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        P.replace(pid_kp_q=1.0)
    with pytest.raises(pid.PIDError, match="params must be a Parameters"):
        pid.PIDController({"pid_kp_x": 0.3})
    with pytest.raises(pid.PIDError, match="params must be a Parameters"):
        pid.pid_lti(0.01)
    with pytest.raises(pid.PIDError, match="limit must be > 0"):
        pid.PIDController(P, limit=0.0)
    with pytest.raises(pid.PIDError, match="inp"):
        pid.pid_broken_loop("S_col", P)


def test_arguments_are_not_modified_and_read_only_arrays_work():
    y0 = np.array([0.1, 0.2, -1.0, 0.01, 0.02, 3.1])
    y = np.array([0.2, 0.1, -0.9, 0.02, -0.01, -3.1])
    r = np.array([0.0, 0.0, -1.0, 3.0])
    for a in (y0, y, r):
        a.setflags(write=False)
    copies = [a.copy() for a in (y0, y, r)]
    ctrl = engaged(y0)
    ctrl.step(y, r)
    ctrl.step(y, r)
    for a, c in zip((y0, y, r), copies):
        np.testing.assert_array_equal(a, c)
    s = ctrl.last_state
    s[:] = 99.0                                          # the controller keeps no view of y
    assert ctrl.step(y, r)[0] != 99.0


# --- the runtime step against its first implementation, compiled and numpy paths --------

def _reference_pid_step(ctrl, prev, z, i, y, r):
    """``(sticks, state, z_next, i_next)`` of the first `PIDController.step` (3x3 matrices
    of `body_from_earth` / `body_rates_matrix` per vehicle, one operation per channel)."""
    g = ctrl.params
    b, a = pid.pid_butterworth(g)
    d = y - prev
    d[..., 3:] = frames.wrap_angle(d[..., 3:])
    d /= g.T
    out = b[0] * d + z[0]
    z_next = np.stack([b[1] * d - a[1] * out + z[1], b[2] * d - a[2] * out])
    phi, theta, psi = y[..., 3], y[..., 4], y[..., 5]
    v_b = np.einsum("...ij,...j->...i", frames.body_from_earth(phi, theta, psi), out[..., :3])
    w_b = np.einsum("...ij,...j->...i", frames.body_rates_matrix(phi, theta), out[..., 3:])
    s = np.concatenate([y, v_b, w_b], axis=-1)
    e = np.concatenate([r[..., :3] - y[..., :3], frames.wrap_angle(r[..., 3:] - psi[..., None])],
                       axis=-1)
    vx = g.pid_kp_x * e[..., 0] + g.pid_ki_x * i[..., 0]
    vy = g.pid_kp_y * e[..., 1] + g.pid_ki_y * i[..., 1]
    vz = g.pid_kp_z * e[..., 2] + g.pid_ki_z * i[..., 2]
    c, sn = np.cos(psi), np.sin(psi)
    v1_ref, v2_ref = c * vx + sn * vy, -sn * vx + c * vy
    u = np.stack([g.pid_kp_phi * (v2_ref - g.pid_K * s[..., 7] - phi),
                  g.pid_kp_theta * (-(v1_ref - g.pid_K * s[..., 6]) - theta),
                  S_HOVER + g.pid_kp_vz * (vz - s[..., 8]),
                  g.pid_kp_psi * e[..., 3] + g.pid_ki_psi * i[..., 3]], axis=-1)
    return np.clip(u, -ctrl.limit, ctrl.limit), s, z_next, i + g.T * e


#: The step the `path` fixture (conftest) runs compiled, then as numpy; the inputs are
#: conftest's `flight_signals`.
COMPILED_STEP = (pid, "_pid_step_compiled")


def test_step_equals_the_first_implementation(path, flight_signals):
    """Fed the same signals from the same state at every sample: sticks, 12-vector, filter
    state and integrators within 1e-12 (relative to 1 + |value|; the plane rotations
    differ from the matrix products by rounding only), saturated samples included."""
    y, r = flight_signals()
    ctrl = engaged(y[0])
    saturated = 0
    for yk, rk in zip(y, r):
        prev, z, i = ctrl._sv._prev.copy(), ctrl._sv._z.copy(), ctrl.integrators
        want = _reference_pid_step(ctrl, prev, z, i, yk, rk)
        got = (ctrl.step(yk, rk), ctrl.last_state, ctrl._sv._z, ctrl.integrators)
        for a, b in zip(got, want):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        saturated += int(np.sum(np.abs(want[0]) == pid.STICK_LIMIT))
    assert saturated > 10


def test_each_vehicle_is_the_same_bits_whatever_its_batch(path, flight_signals):
    y, r = flight_signals(K=80)
    groups = [[0, 1, 2], [0, 1], [2], [1]]
    ctrls = [engaged(y[0, g]) for g in groups]
    for yk, rk in zip(y, r):
        full = ctrls[0].step(yk, rk)
        for c, g in zip(ctrls[1:], groups[1:]):
            assert np.array_equal(c.step(yk[g], rk[g]), full[g])
            assert np.array_equal(c.last_state, ctrls[0].last_state[g])


def test_compiled_and_numpy_steps_agree_over_a_run(monkeypatch, flight_signals):
    if pid._pid_step_compiled is None:
        pytest.skip("numba is not installed")
    y, r = flight_signals()
    a, b = engaged(y[0]), engaged(y[0])
    kernel = pid._pid_step_compiled
    for yk, rk in zip(y, r):
        ua = a.step(yk, rk)
        monkeypatch.setattr(pid, "_pid_step_compiled", None)
        ub = b.step(yk, rk)
        monkeypatch.setattr(pid, "_pid_step_compiled", kernel)
        np.testing.assert_allclose(ua, ub, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a.last_state, b.last_state, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("which, index", [("y", i) for i in range(6)]
                         + [("r", i) for i in range(4)])
def test_a_non_finite_input_is_named_and_changes_nothing(path, which, index,
                                                        flight_signals):
    y, r = flight_signals(K=3, B=2)
    ctrl = engaged(y[0])
    ctrl.step(y[0], r[0])
    before = (ctrl.integrators, ctrl._sv._prev.copy(), ctrl._sv._z.copy(),
              ctrl.last_state.copy())
    for bad in (np.nan, np.inf):
        yk, rk = y[1].copy(), r[1].copy()
        (yk if which == "y" else rk)[0, index] = bad
        with np.errstate(invalid="ignore", over="ignore"):
            with pytest.raises(pid.PIDError, match=rf"{which} has non-finite value\(s\), the "
                                                 rf"first at index \[0, {index}\]"):
                ctrl.step(yk, rk)
    after = (ctrl.integrators, ctrl._sv._prev, ctrl._sv._z, ctrl.last_state)
    for x0, x1 in zip(before, after):
        assert np.array_equal(x0, x1)


# --- linear closed loop and margins --------------------------------------------------------

def test_linear_closed_loop_is_stable(closed_loop):
    assert closed_loop.nstates == 28
    assert np.max(np.abs(np.linalg.eigvals(closed_loop.A))) < 0.9995


def test_closed_loop_has_unit_dc_gain_on_every_reference(closed_loop):
    dc = closed_loop.dcgain()
    np.testing.assert_allclose(dc[[0, 1, 2, 5], :], np.eye(4), atol=1e-9)


def _close(loop, k):
    """Eigenvalues of the loop `L` closed by unity negative feedback with gain k (D = 0)."""
    A, B, Cm = (np.asarray(M) for M in (loop.A, loop.B, loop.C))
    assert np.all(np.asarray(loop.D) == 0)
    return np.linalg.eigvals(A - k * B @ Cm)


def test_loop_margins_by_eigenvalues_of_the_scaled_loop(loop_margins):
    for inp, m in loop_margins.items():
        loop = pid.pid_broken_loop(inp, P)
        assert np.max(np.abs(_close(loop, 1.0))) < 1
        assert np.max(np.abs(_close(loop, 0.99 * m.gain_up))) < 1 < \
            np.max(np.abs(_close(loop, 1.01 * m.gain_up)))
        if m.gain_down > 0:
            assert np.max(np.abs(_close(loop, 1.01 * m.gain_down))) < 1 < \
                np.max(np.abs(_close(loop, 0.99 * m.gain_down)))
        # A phase lag of PM at the gain crossover puts a pole on the unit circle there.
        lam = _close(loop, np.exp(-1j * np.radians(m.phase_margin)))
        assert np.min(np.abs(lam - np.exp(1j * m.w_gc * P.T))) < 1e-6
        assert m.margins.phase_margin == m.phase_margin


def test_reduced_loop_has_the_full_loop_response():
    w = np.geomspace(1e-2, 300, 40)
    for inp in linear.INPUT_NAMES:
        full = pid.pid_broken_loop(inp, P, reduce=False)
        red = pid.pid_broken_loop(inp, P)
        assert red.nstates < full.nstates
        np.testing.assert_allclose(linear.frequency_response(red, w),
                                   linear.frequency_response(full, w), rtol=1e-9)


def test_attitude_loops_are_conditionally_stable(loop_margins):
    # The outer PI loops make the roll/pitch loops unstable if their gain falls enough.
    for inp in ("S_phi", "S_theta"):
        assert 0.2 < loop_margins[inp].gain_down < 0.6
        assert loop_margins[inp].margins.lower_gain_margin == loop_margins[inp].gain_down
    for inp in ("F_z", "S_psi"):
        assert loop_margins[inp].gain_down == 0.0
