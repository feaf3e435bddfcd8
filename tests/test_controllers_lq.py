"""The LQ runtime step (`controllers.LQController.step`): compiled and numpy paths against a
frozen copy of the first implementation, batch independence, bad input."""

import numpy as np
import pytest

from quadmodel.control import lq_controller as lqc
from quadmodel.control import lq
from quadmodel.model.parameters import Parameters

P = Parameters()
DESIGN = lq.design(P)
#: The step the `path` fixture (conftest) runs compiled, then as numpy.
COMPILED_STEP = (lqc, "_lq_step_compiled")


# --- the step as first written (one product per term, one rotation per vector), frozen ----

def _wrap(a):
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


def _rot(v, psi):
    v = np.array(v, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    a, b = v[..., 0].copy(), v[..., 1].copy()
    v[..., 0], v[..., 1] = c * a + s * b, -s * a + c * b
    return v


def _mv(M, v):
    return np.einsum("ij,...j->...i", M, v)


def reference_step(ctrl, xhat, xi, y, r):
    """``(sticks, u, x_hat_next, x_i_next)`` of the first `LQController.step`."""
    y, r = np.array(y, dtype=float), np.array(r, dtype=float)
    y[..., 5] = xhat[..., 5] + _wrap(y[..., 5] - xhat[..., 5])
    r[..., 3] = y[..., 5] + _wrap(r[..., 3] - y[..., 5])
    psi = y[..., 5] if ctrl.yaw_scheduling else np.zeros(xhat.shape[:-1])
    z = _rot(xhat, psi)
    u = -(_mv(ctrl.Ks, z) + _mv(ctrl.Kr, _rot(r, psi)) + _mv(ctrl.Ki, _rot(xi, psi)))
    sticks = u.copy()
    sticks[..., 2] = ctrl.s_hover - u[..., 2] / ctrl.slope
    sticks = np.clip(sticks, -ctrl.limit, ctrl.limit)
    u_obs = sticks.copy()
    u_obs[..., 2] = -ctrl.slope * (sticks[..., 2] - ctrl.s_hover)
    zn = _mv(ctrl.Phi, z) + _mv(ctrl.Gamma, u_obs) + _mv(ctrl.L, _rot(y, psi) - _mv(ctrl.H, z))
    return sticks, u, _rot(zn, -psi), xi + ctrl.T * (r - y[..., [0, 1, 2, 5]])


@pytest.mark.parametrize("scheduling", [True, False])
def test_step_equals_the_term_by_term_reference(path, scheduling, flight_signals):
    """Against the frozen reference fed the same signals from the same state at each
    sample: sticks, unsaturated command, estimate and integrators bit for bit on the numpy
    path, within 1e-12 (relative to 1 + |value|) on the compiled one, whose sums and cos,
    sin round differently; saturated samples included."""
    y, r = flight_signals()
    ctrl = lqc.LQController(P, DESIGN, yaw_scheduling=scheduling)
    ctrl.reset(y[0])
    xhat, xi = ctrl.observer_state, ctrl.integrators
    saturated = 0
    for yk, rk in zip(y, r):
        ref_sticks, ref_u, ref_xhat, ref_xi = reference_step(ctrl, xhat, xi, yk, rk)
        sticks = ctrl.step(yk, rk)
        for got, want in ((sticks, ref_sticks), (ctrl.last_unsaturated, ref_u),
                          (ctrl.observer_state, ref_xhat), (ctrl.integrators, ref_xi)):
            if path == "numpy":
                assert np.array_equal(got, want)
            else:
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        saturated += int(np.sum(np.abs(ref_sticks) == ctrl.limit))
        xhat, xi = ctrl.observer_state, ctrl.integrators      # continue from the same state
    assert saturated > 10                                     # the limits were exercised


def test_compiled_and_numpy_steps_agree_over_a_run(monkeypatch, flight_signals):
    """The two paths flown side by side for 300 samples from the same start: the same
    trajectory to 1e-11 (relative to 1 + |value|), rounding accumulating over the run."""
    if lqc._lq_step_compiled is None:
        pytest.skip("numba is not installed")
    y, r = flight_signals()
    a, b = lqc.LQController(P, DESIGN), lqc.LQController(P, DESIGN)
    a.reset(y[0])
    b.reset(y[0])
    kernel = lqc._lq_step_compiled
    for yk, rk in zip(y, r):
        ua = a.step(yk, rk)
        monkeypatch.setattr(lqc, "_lq_step_compiled", None)
        ub = b.step(yk, rk)
        monkeypatch.setattr(lqc, "_lq_step_compiled", kernel)
        np.testing.assert_allclose(ua, ub, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(a.observer_state, b.observer_state, rtol=1e-11, atol=1e-11)


def test_each_vehicle_is_the_same_bits_whatever_its_batch(path, flight_signals):
    """Six vehicles in one batch, in batches of 2 and alone: identical sticks and states
    (what `simulate`'s batch-split determinism rests on)."""
    y, r = flight_signals(K=60, B=3)
    y = np.concatenate([y, y[:, ::-1] + 0.01], axis=1)
    r = np.concatenate([r, r[:, ::-1]], axis=1)
    groups = [list(range(6)), [0, 1], [2, 3], [4, 5]] + [[i] for i in range(6)]
    ctrls = [lqc.LQController(P, DESIGN) for _ in groups]
    for c, g in zip(ctrls, groups):
        c.reset(y[0, g])
    for yk, rk in zip(y, r):
        full = ctrls[0].step(yk, rk)
        for c, g in zip(ctrls[1:], groups[1:]):
            assert np.array_equal(c.step(yk[g], rk[g]), full[g])
    for c, g in zip(ctrls[1:], groups[1:]):
        assert np.array_equal(c.observer_state, ctrls[0].observer_state[g])
        assert np.array_equal(c.integrators, ctrls[0].integrators[g])


@pytest.mark.slow
def test_shapes_broadcast_reference_and_no_mutation(path, flight_signals):
    y, r = flight_signals(K=5, B=2)
    ctrl = lqc.LQController(P, DESIGN)
    single = lqc.LQController(P, DESIGN)
    ctrl.reset(y[0])
    single.reset(y[0, 0])
    for yk in y:
        yk = yk.copy()
        yk.setflags(write=False)                              # read-only inputs work
        r_one = np.array([0.5, -0.5, -1.0, 3.0])
        r_one.setflags(write=False)
        before = (yk.copy(), r_one.copy())
        u = ctrl.step(yk, r_one)                              # one reference for the batch
        assert u.shape == (2, 4) and ctrl.observer_state.shape == (2, 15)
        assert np.array_equal(yk, before[0]) and np.array_equal(r_one, before[1])
        u0 = single.step(list(yk[0]), list(r_one))            # unbatched, from lists
        assert u0.shape == (4,) and np.array_equal(u0, u[0])
    # The returned sticks are the caller's: editing them changes nothing inside.
    state = ctrl.observer_state
    u[...] = np.nan
    ctrl.last_unsaturated[...] = np.nan
    assert np.array_equal(ctrl.observer_state, state)


@pytest.mark.parametrize("which, index", [("y", i) for i in range(6)]
                         + [("r", i) for i in range(4)])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_input_is_named_and_changes_nothing(path, which, index, bad,
                                                        flight_signals):
    y, r = flight_signals(K=3, B=2)
    ctrl = lqc.LQController(P, DESIGN)
    ctrl.reset(y[0])
    ctrl.step(y[0], r[0])
    state = (ctrl.observer_state, ctrl.integrators, ctrl.last_unsaturated.copy())
    yk, rk = y[1].copy(), r[1].copy()
    (yk if which == "y" else rk)[1, index] = bad
    with np.errstate(invalid="ignore", over="ignore"):
        with pytest.raises(lqc.LQControllerError,
                           match=rf"{which} has non-finite value\(s\), the first at index "
                                 rf"\[1, {index}\]"):
            ctrl.step(yk, rk)
    for before, after in zip(state, (ctrl.observer_state, ctrl.integrators,
                                     ctrl.last_unsaturated)):
        assert np.array_equal(before, after)
    # ... and the controller goes on as if the bad sample had not been offered.
    fresh = lqc.LQController(P, DESIGN)
    fresh.reset(y[0])
    fresh.step(y[0], r[0])
    assert np.array_equal(ctrl.step(y[1], r[1]), fresh.step(y[1], r[1]))


@pytest.mark.parametrize("y, r, match", [
    (np.zeros((2, 5)), np.zeros(4), "y must have 6 entries"),
    (np.zeros(6), np.zeros(4), r"y must have shape \(2, 6\)"),
    (np.zeros((3, 6)), np.zeros(4), r"y must have shape \(2, 6\)"),
    (np.zeros((2, 6)), np.zeros(3), "r must have 4 entries"),
    (np.zeros((2, 6)), np.zeros((3, 4)), "does not fit the batch"),
    ("abcdef", np.zeros(4), "y must be numeric"),
    (np.zeros((2, 6)), ["a", 1, 2, 3], "r must be numeric"),
])
def test_bad_shapes_and_types_raise(path, y, r, match):
    ctrl = lqc.LQController(P, DESIGN)
    ctrl.reset(np.zeros((2, 6)))
    with pytest.raises(lqc.LQControllerError, match=match):
        ctrl.step(y, r)


def test_a_diverged_state_still_returns_sticks_as_before(path):
    """Finite inputs and a non-finite estimate: no exception from the controller (the
    caller, e.g. `simulate`, sees the non-finite sticks), as the first implementation."""
    ctrl = lqc.LQController(P, DESIGN)
    ctrl.reset(np.zeros(6))
    ctrl._xhat = np.full(15, np.nan)
    with np.errstate(invalid="ignore"):
        u = ctrl.step(np.zeros(6), np.zeros(4))
    assert u.shape == (4,) and np.isnan(u).all()
