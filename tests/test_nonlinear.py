import numpy as np
import pytest
import sympy as sp

from quadmodel.model import forces, linear, nonlinear, symbolic
from quadmodel.model.parameters import Parameters


def test_finite_difference_jacobian_at_hover_equals_A_B():
    for p in (Parameters(), Parameters().replace(m=0.62, If=-0.3)):
        A, B = nonlinear.numerical_jacobians(p)
        sys = linear.continuous(p)
        np.testing.assert_allclose(A, sys.A, atol=1e-6)
        np.testing.assert_allclose(B, sys.B, atol=1e-6)


@pytest.mark.parametrize("collective", ["F_z", "S_col"])
def test_rhs_equals_the_sympy_state_equations_away_from_hover(collective):
    p = Parameters()
    f = symbolic.state_equations(collective)
    u_sym = [symbolic.S_phi, symbolic.S_theta,
             symbolic.F_z if collective == "F_z" else symbolic.S_col, symbolic.S_psi]
    params = {sym: getattr(p, name) for sym, name in symbolic.PARAMETER_SYMBOLS.items()}
    fn = sp.lambdify([list(symbolic.STATES), u_sym], f.subs(params), "numpy")
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.normal(scale=0.5, size=15)
        u = rng.uniform(-50, 50, size=4)
        np.testing.assert_allclose(nonlinear.rhs(x, u, p, collective),
                                   np.asarray(fn(x, u), dtype=float).ravel(), rtol=1e-12,
                                   atol=1e-12)


def test_hover_stick_is_an_equilibrium_of_the_stick_model():
    p = Parameters()
    dx = nonlinear.rhs(np.zeros(15), nonlinear.hover_input(p, "S_col"), p, "S_col")
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)


def test_battery_offset_must_be_added_by_the_controller_to_hold_hover():
    p = Parameters()
    t = 300.0
    u = nonlinear.hover_input(p, "S_col")
    u[2] += forces.battery_offset(t, p)
    dx = nonlinear.rhs(np.zeros(15), u, p, "S_col", t=t, battery=True)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)
    # Without the compensation the drained battery gives too little thrust: z accelerates down.
    dx = nonlinear.rhs(np.zeros(15), nonlinear.hover_input(p, "S_col"), p, "S_col", t=t,
                       battery=True)
    assert dx[8] > 0.1


def test_batch_evaluation_equals_row_by_row():
    rng = np.random.default_rng(3)
    X = rng.normal(scale=0.3, size=(6, 15))
    U = rng.normal(size=(6, 4))
    batch = nonlinear.rhs(X, U)
    rows = np.array([nonlinear.rhs(x, u) for x, u in zip(X, U)])
    np.testing.assert_allclose(batch, rows, rtol=0, atol=0)


def _linear_states(u, p):
    disc = linear.discrete(p)
    x, out = np.zeros(15), [np.zeros(15)]
    for uk in u:
        x = disc.A @ x + disc.B @ uk
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("channel, amplitude", [(0, 0.5), (1, 0.5), (3, 0.5), (2, 0.01)])
def test_small_perturbation_follows_the_linear_discrete_model(channel, amplitude):
    p = Parameters()
    N = 200
    u = np.zeros((N, 4))
    u[:, channel] = amplitude * np.sin(np.arange(N) * 0.05)
    x_nl = nonlinear.open_loop(np.zeros(15), u, p, substeps=10)
    x_lin = _linear_states(u, p)
    excited = np.max(np.abs(x_lin), axis=0) > 0
    # Tilting moves z and v3 only at second order (g phi^2 / 2 and the omega x v term).
    second = np.zeros(15, dtype=bool)
    if channel != 2:
        second[[linear.STATE_NAMES.index("z"), linear.STATE_NAMES.index("v3")]] = True
    scale = np.max(np.abs(x_lin), axis=0)
    err = np.max(np.abs(x_nl - x_lin), axis=0)
    assert np.all(err[excited] <= 2e-3 * scale[excited])
    assert np.all(err[~excited & ~second] < 1e-12)
    assert np.all(err[second] < 1e-2 * scale.max())


def test_open_loop_does_not_modify_inputs_and_checks_shapes():
    x0 = np.zeros(15)
    u = np.ones((3, 4))
    x0_copy, u_copy = x0.copy(), u.copy()
    nonlinear.open_loop(x0, u)
    np.testing.assert_array_equal(x0, x0_copy)
    np.testing.assert_array_equal(u, u_copy)
    with pytest.raises(nonlinear.SimulationError, match="15 entries"):
        nonlinear.open_loop(np.zeros(12), u)
    with pytest.raises(nonlinear.SimulationError, match="finite"):
        nonlinear.open_loop(np.full(15, np.nan), u)
    with pytest.raises(nonlinear.SimulationError, match="collective"):
        nonlinear.rhs(x0, u[0], collective="throttle")


def test_vicon_noise_has_the_variance_of_ch_5_2_and_is_seeded():
    x = np.zeros((20000, 15))
    y1 = nonlinear.vicon(x, np.random.default_rng(5))
    y2 = nonlinear.vicon(x, np.random.default_rng(5))
    np.testing.assert_array_equal(y1, y2)
    assert y1.shape == (20000, 6)
    assert np.var(y1) == pytest.approx(0.002, rel=0.03)
    assert np.all(x == 0)


@pytest.mark.slow
@pytest.mark.parametrize("collective, battery", [("F_z", False), ("S_col", False),
                                                 ("S_col", True)])
def test_compiled_integrator_equals_rk4_of_rhs(collective, battery):
    """`open_loop` (compiled RK4) against RK4 evaluated with `rhs` itself (the numpy path),
    away from hover, with per-run masses and inflow and the battery clock running from t0.
    Same expressions in the same order: the difference is round-off (measured: 0 on x86-64
    Linux; bounded here so that a libm with other last bits still passes)."""
    p = Parameters()
    rng = np.random.default_rng(11)
    B, N, sub = 5, 30, 3
    x0 = rng.normal(scale=0.3, size=(B, 15))
    u = rng.uniform(-40, 40, size=(N, B, 4))
    runs = nonlinear.kernel_parameters(p, B)
    runs[nonlinear.KERNEL_PARAMETERS.index("m")] = rng.uniform(0.35, 0.45, B)
    runs[nonlinear.KERNEL_PARAMETERS.index("If")] = rng.uniform(-0.4, 0.0, B)
    fast = np.empty((N + 1, B, 15))
    ref = np.empty((N + 1, B, 15))
    args = (x0, u, runs, p.T / sub, sub, 120.0, collective == "S_col", battery)
    nonlinear.rk4_zoh(*args, out=fast)
    nonlinear._rk4_zoh_numpy(*args, ref)
    assert np.abs(ref).max() > 1.0                          # it moved
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    # The public entry point with a Parameters: one run equals the same run in the batch.
    one = nonlinear.open_loop(x0[2], u[:, 2], p, collective, sub, 120.0, battery)
    batch = nonlinear.open_loop(x0, u, p, collective, sub, 120.0, battery)
    np.testing.assert_array_equal(one, batch[:, 2])


def test_open_loop_broadcasts_like_rhs():
    """Leading batch axes of the state and of each sample's input broadcast as in `rhs`."""
    rng = np.random.default_rng(2)
    x0 = rng.normal(scale=0.1, size=(2, 3, 15))
    u = rng.uniform(-5, 5, size=(4, 3, 4))                   # N = 4, one input per column
    out = nonlinear.open_loop(x0, u, substeps=2)
    assert out.shape == (5, 2, 3, 15)
    np.testing.assert_array_equal(out[0], x0)
    col = nonlinear.open_loop(x0[1, 2], u[:, 2], substeps=2)
    np.testing.assert_array_equal(out[:, 1, 2], col)
    assert nonlinear.kernel_parameters(Parameters(), 3).shape == (19, 3)
    two_runs = type("P", (), {n: np.ones(2) for n in nonlinear.KERNEL_PARAMETERS})()
    with pytest.raises(nonlinear.SimulationError, match="does not fit"):
        nonlinear.kernel_parameters(two_runs, 3)
    with pytest.raises(nonlinear.SimulationError, match="substeps"):
        nonlinear.open_loop(np.zeros(15), np.zeros((1, 4)), substeps=0)


def test_the_thrust_gain_scales_the_slope_about_hover_on_every_path():
    """`thrust_gain` k: thrust ``m g + k (thrust(S) - m g)``; the hover stick stays an
    equilibrium, a collective step moves v3 k times as fast, and `rhs` of a `Parameters`,
    the numpy RK4 and the compiled loop fly the same plant."""
    p = Parameters()
    slow = p.replace(thrust_gain=0.45)
    s_hover = forces.hover_stick(p)
    x = np.zeros(15)
    at_hover = np.array([0.0, 0.0, s_hover, 0.0])
    assert abs(nonlinear.rhs(x, at_hover, slow, "S_col")[8]) < 1e-12
    step = at_hover - [0.0, 0.0, 10.0, 0.0]            # less stick: more thrust, climbs
    dv3 = [nonlinear.rhs(x, step, q, "S_col")[8] for q in (p, slow)]
    assert dv3[0] < 0 and dv3[1] == pytest.approx(0.45 * dv3[0], rel=1e-12)
    rng = np.random.default_rng(5)
    x0 = rng.normal(scale=0.2, size=(3, 15))
    u = at_hover + rng.uniform(-20, 20, size=(40, 3, 4))
    gains = np.array([0.45, 1.0, 2.0])
    per_run = type("P", (), {**{n: getattr(p, n) for n in nonlinear.KERNEL_PARAMETERS},
                             "thrust_gain": gains})()
    runs = nonlinear.kernel_parameters(per_run, 3)
    fast, ref = np.empty((41, 3, 15)), np.empty((41, 3, 15))
    args = (x0, u, runs, p.T / 2, 2, 0.0, True, False)
    nonlinear.rk4_zoh(*args, out=fast)
    nonlinear._rk4_zoh_numpy(*args, ref)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    for b, k in enumerate(gains):
        alone = nonlinear.open_loop(x0[b], u[:, b], p.replace(thrust_gain=float(k)), "S_col",
                                    2)
        np.testing.assert_allclose(alone, fast[:, b], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fast[:, 1], nonlinear.open_loop(x0[1], u[:, 1], p, "S_col",
                                                                  2))
