"""The plant additions of quadmodel.simulation.disturbances against analytic cases: the
Gauss-Markov variance and correlation, the delay as a pure shift, the motor lag's time
constant, the drag's terminal velocity; each effect off leaves the idealised plant's code
path; batches stay independent of how they are split."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from quadmodel.control import lq
from quadmodel.control.lq_controller import LQController
from quadmodel.errors import QuadmodelError
from quadmodel.model import forces, nonlinear
from quadmodel.model.parameters import ParameterError, Parameters
from quadmodel.simulation import disturbances
from quadmodel.simulation.simulate import Dropouts, SimulationError, simulate

ALL_ON = dict(dist_sigma_x=0.05, dist_sigma_y=0.04, dist_sigma_z=0.03, dist_sigma_phi=0.5,
              dist_sigma_theta=0.4, dist_sigma_psi=0.3, dist_tau_x=0.5, dist_tau_phi=0.2,
              delay_samples=3, motor_tau=0.04, drag_lin=0.1, drag_quad=0.05,
              dropout_rate=0.5)
REFS = np.array([[0.5, -0.3, -1.0, 0.1], [0, 0, -1, 0], [1, 1, -0.5, 0], [0.2, 0, -1, 0.3]])


@pytest.fixture(scope="module")
def ctrl():
    p = Parameters()
    return LQController(p, lq.design(p))


class Playback:
    """An open-loop 'controller': plays a stick sequence whatever it measures."""

    T = 0.01

    def __init__(self, seq):
        self.seq, self.k = np.asarray(seq, dtype=float), 0

    def reset(self, y0):
        self.k = 0

    def step(self, y, r):
        u = self.seq[min(self.k, len(self.seq) - 1)]
        self.k += 1
        return np.tile(u, (len(y), 1))


def _same(a, b):
    for n in "xyur":
        np.testing.assert_array_equal(getattr(a, n), getattr(b, n), err_msg=n)


def test_gauss_markov_variance_and_lag1_correlation():
    """Over 200,000 seeded samples the stationary variance is sigma^2 and the lag-1
    correlation exp(-T/tau), within four standard errors of an AR(1) estimate; channels
    switched off stay exactly 0 and the channels are uncorrelated."""
    p = Parameters().replace(dist_sigma_x=2.0, dist_tau_x=0.05, dist_sigma_phi=3.0,
                             dist_tau_phi=0.5)
    n = 200_000
    d = disturbances.sequence(p, n, seed=7, run=3)
    assert d.shape == (n, 6)
    assert np.all(d[:, [1, 2, 4, 5]] == 0.0)
    for col, sigma, tau in ((0, 2.0, 0.05), (3, 3.0, 0.5)):
        a = np.exp(-p.T / tau)
        x = d[:, col]
        var = x.var()
        se_var = sigma ** 2 * np.sqrt(2 * (1 + a * a) / (1 - a * a) / n)
        assert abs(var - sigma ** 2) < 4 * se_var, (col, var, se_var)
        rho = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert abs(rho - a) < 4 * np.sqrt((1 - a * a) / n) + 1e-4, (col, rho, a)
    assert abs(np.corrcoef(d[:, 0], d[:, 3])[0, 1]) < 0.02


def test_gauss_markov_stream_does_not_depend_on_length_or_block():
    """The first samples are the same for any length (blocks of CHUNK), and the compiled
    recursion equals the numpy one."""
    p = Parameters().replace(dist_sigma_y=1.0, dist_tau_y=0.1)
    long = disturbances.sequence(p, 3 * disturbances.CHUNK + 5, seed=1, run=2)
    short = disturbances.sequence(p, 100, seed=1, run=2)
    np.testing.assert_array_equal(long[:100], short)
    other = disturbances.sequence(p, 100, seed=1, run=3)
    assert not np.array_equal(other, short)
    rng = np.random.default_rng(0)
    w = rng.standard_normal((3, 50, 6))
    a, b = disturbances.gauss_markov_coefficients(rng.uniform(0.1, 2, (3, 6)),
                                                  rng.uniform(0.01, 1, (3, 6)), 0.01)
    sigma = rng.uniform(0.1, 2, (3, 6))
    d1, d2 = np.zeros((3, 6)), np.zeros((3, 6))
    np.testing.assert_array_equal(disturbances._recursion_numpy(w, a, b, sigma, d1, True),
                                  disturbances.gauss_markov(w, a, b, sigma, d2, True))
    np.testing.assert_array_equal(d1, d2)


def _hover_sequence(p, n=300, start=40):
    """Hover sticks, then a roll pulse and a collective step (an open-loop test input)."""
    seq = np.tile(nonlinear.hover_input(p, "S_col"), (n, 1))
    seq[start:start + 20, 0] = 5.0
    seq[start + 10:, 2] -= 4.0
    seq[start + 30:start + 60, 3] = -8.0
    return seq


def test_delay_is_a_pure_shift_of_the_open_loop_response():
    p = Parameters()
    seq = _hover_sequence(p)
    D = 7
    kw = dict(reference=np.zeros(4), t_final=2.5, noise=False)
    base = simulate(Playback(seq), params=p, **kw)
    late = simulate(Playback(seq), params=p.replace(delay_samples=D), **kw)
    # Starting from hover, the delayed plant is the idealised one D samples later.
    np.testing.assert_allclose(late.x[0, D:], base.x[0, :-D], rtol=0, atol=1e-12)
    # Exactly: delaying the plant equals feeding the idealised plant the shifted commands
    # (the first command fills the delay line).
    shifted = np.concatenate([np.tile(seq[:1], (D, 1)), seq[:-D]])
    _same_x = simulate(Playback(shifted), params=p, **kw).x
    np.testing.assert_array_equal(late.x, _same_x)
    np.testing.assert_array_equal(late.u, base.u)            # u records the commands


def test_motor_lag_step_response_has_its_time_constant():
    """A collective step of dF through the lag tau_m, no inflow damping: v3(t) =
    dF/m (t - tau_m (1 - exp(-t/tau_m))) (exact), and the asymptote's offset is tau_m."""
    tau, dF = 0.05, 0.1
    p = Parameters().replace(If=0.0, motor_tau=tau)
    N, B = 100, 1
    u = np.zeros((N, B, 4))
    u[:, :, 2] = dF
    f = np.zeros((N, B, 3))
    P = nonlinear.kernel_parameters(p, B)
    E = nonlinear.kernel_parameters(p, B, nonlinear.EFFECT_PARAMETERS)
    lag = np.zeros(B)                          # the motor ran at the hover force
    out = nonlinear.rk4_zoh_effects(np.zeros((B, 15)), u, f, P, E, lag, p.T / 10, 10, 0.0,
                                    False, False)
    t = np.arange(N + 1) * p.T
    v3 = dF / p.m * (t - tau * (1 - np.exp(-t / tau)))
    np.testing.assert_allclose(out[:, 0, 8], v3, rtol=1e-9, atol=1e-13)
    tau_est = t[-1] - out[-1, 0, 8] * p.m / dF
    assert tau_est == pytest.approx(tau, rel=1e-6)
    assert lag[0] == pytest.approx(dF * (1 - np.exp(-t[-1] / tau)), rel=1e-12)


@pytest.mark.parametrize("kind", ["linear", "quadratic"])
def test_drag_terminal_velocity(kind):
    """A constant earth-frame force F on a level vehicle: v1 -> F/k_l (linear drag) or
    sqrt(F/k_q) (quadratic); v2 stays 0."""
    F, k = 0.2, 0.5
    p = Parameters().replace(**({"drag_lin": k} if kind == "linear" else {"drag_quad": k}))
    N, B = 1500, 1
    u = np.zeros((N, B, 4))
    f = np.zeros((N, B, 3))
    f[:, :, 0] = F
    P = nonlinear.kernel_parameters(p, B)
    E = nonlinear.kernel_parameters(p, B, nonlinear.EFFECT_PARAMETERS)
    out = nonlinear.rk4_zoh_effects(np.zeros((B, 15)), u, f, P, E, np.zeros(B), p.T / 10,
                                    10, 0.0, False, False)
    v_term = F / k if kind == "linear" else np.sqrt(F / k)
    assert out[-1, 0, 6] == pytest.approx(v_term, rel=1e-6)
    assert np.all(out[:, 0, 7] == 0.0) and abs(out[-1, 0, 8]) < 1e-12


def test_compiled_effects_kernel_equals_numpy_reference():
    """Every effect on, random states and inputs, battery and stick collective: the compiled
    loop and `rhs` on numpy give the same numbers (bit for bit on x86-64 Linux)."""
    p = Parameters().replace(**{k: v for k, v in ALL_ON.items() if k != "dropout_rate"})
    rng = np.random.default_rng(1)
    B, N = 3, 20
    x = np.zeros((B, 15))
    x[:, 3:6] = rng.normal(0, 0.2, (B, 3))
    x[:, 6:12] = rng.normal(0, 1, (B, 6))
    u = np.ascontiguousarray(rng.normal(0, 5, (N, B, 4)))
    f = rng.normal(0, 1, (N, B, 3))
    P = nonlinear.kernel_parameters(p, B)
    E = nonlinear.kernel_parameters(p, B, nonlinear.EFFECT_PARAMETERS)
    lag_c, lag_n = np.full(B, 0.5), np.full(B, 0.5)
    a, b = np.empty((N + 1, B, 15)), np.empty((N + 1, B, 15))
    nonlinear.rk4_zoh_effects(x, u, f, P, E, lag_c, 0.001, 10, 3.0, True, True, out=a)
    nonlinear._rk4_effects_numpy(x, u, f, P, E, lag_n, 0.001, 10, 3.0, True, True, b)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(lag_c, lag_n, rtol=1e-14)
    # With every effect 0 the effects loop is the idealised loop.
    c, d = np.empty_like(a), np.empty_like(a)
    nonlinear.rk4_zoh_effects(x, u, 0 * f, P, 0 * E, lag_c, 0.001, 10, 3.0, True, True, out=c)
    nonlinear.rk4_zoh(x, u, P, 0.001, 10, 3.0, True, True, out=d)
    np.testing.assert_array_equal(c, d)


def test_effects_off_take_the_idealised_path(ctrl, monkeypatch):
    """Default parameters never build the disturbed plant, and every effect switched on and
    off again gives the default numbers bit for bit (the disturbance stream is separate
    from the noise, so the noise is unchanged too)."""
    base = simulate(ctrl, REFS, 1.0)

    def refuse(*a, **k):
        raise AssertionError("the disturbed plant was built with every effect off")

    monkeypatch.setattr(disturbances, "DisturbedPlant", refuse)
    _same(simulate(ctrl, REFS, 1.0, params=Parameters().replace(dist_tau_x=3.0)), base)
    monkeypatch.undo()
    for name, value in ALL_ON.items():
        if name.startswith("dist_tau_"):           # a correlation time alone switches nothing
            continue
        on = simulate(ctrl, REFS, 1.0, params=Parameters().replace(**{name: value}))
        assert not np.array_equal(on.x, base.x), name
    # The disturbances draw their own stream: the measurement noise is unchanged.
    dist = simulate(ctrl, REFS, 1.0, params=Parameters().replace(dist_sigma_x=0.1))
    np.testing.assert_allclose(dist.y - dist.x[..., :6], base.y - base.x[..., :6], rtol=0,
                               atol=1e-15)              # (x + n) - x is n to round-off


def test_batch_split_and_executor_with_every_effect_on(ctrl):
    p = Parameters().replace(**ALL_ON)
    kw = dict(controller=ctrl, t_final=3.0, params=p, seed=5)
    whole = simulate(reference=REFS, **kw)
    first = simulate(reference=REFS[:1], runs=[0], **kw)
    rest = simulate(reference=REFS[1:], runs=[1, 2, 3], **kw)
    for n in "xyur":
        np.testing.assert_array_equal(getattr(whole, n),
                                      np.concatenate([getattr(first, n), getattr(rest, n)]))
    np.testing.assert_array_equal(whole.dropout, np.concatenate([first.dropout, rest.dropout]))
    assert whole.dropout.any()
    with ThreadPoolExecutor(max_workers=2) as pool:
        for chunk in (1, 3):
            remote = simulate(reference=REFS, executor=pool, chunk_size=chunk, **kw)
            _same(remote, whole)
            np.testing.assert_array_equal(remote.dropout, whole.dropout)
    # Per-run parameters: run 2 alone with its own disturbance equals its row in the batch.
    plist = [p, p, p.replace(dist_sigma_x=0.2, delay_samples=5), p]
    mixed = simulate(reference=REFS, **dict(kw, params=plist))
    alone = simulate(reference=REFS[2:3], runs=[2], **dict(kw, params=[plist[2]]))
    np.testing.assert_array_equal(mixed.x[2:3], alone.x)


def test_dropouts_from_parameters_are_the_dropouts_model(ctrl):
    p = Parameters().replace(dropout_rate=2.0, dropout_duration=0.05)
    by_param = simulate(ctrl, REFS, 2.0, params=p)
    by_arg = simulate(ctrl, REFS, 2.0, dropouts=Dropouts(rate=2.0, mean_duration=0.05))
    _same(by_param, by_arg)
    np.testing.assert_array_equal(by_param.dropout, by_arg.dropout)
    assert by_param.dropout.any()
    with pytest.raises(SimulationError, match="given twice"):
        simulate(ctrl, REFS, 1.0, params=p, dropouts=Dropouts())


def test_bad_plant_additions_are_refused(ctrl):
    with pytest.raises(disturbances.DisturbanceError, match="whole number of samples"):
        simulate(ctrl, REFS, 1.0, params=Parameters().replace(delay_samples=2.5))
    assert issubclass(disturbances.DisturbanceError, QuadmodelError)
    for name, bad in (("dist_sigma_x", -0.1), ("dist_tau_phi", 0.0), ("delay_samples", -1),
                      ("motor_tau", 2.0), ("drag_lin", -1.0), ("drag_quad", 6.0),
                      ("dropout_rate", -1.0), ("dropout_duration", 0.0)):
        with pytest.raises(ParameterError, match=name):
            Parameters().replace(**{name: bad})
    with pytest.raises(disturbances.DisturbanceError, match="share dropout_rate"):
        simulate(ctrl, REFS[:2], 1.0, params=[Parameters(),
                                               Parameters().replace(dropout_rate=1.0)])


def test_hover_stick_holds_the_delayed_plant_still():
    """The delay line starts full of the first command: from hover at the hover stick the
    delayed plant does not move before its first delayed command (no start transient)."""
    p = Parameters().replace(delay_samples=10, motor_tau=0.05)
    seq = np.tile([0.0, 0.0, forces.hover_stick(p), 0.0], (50, 1))
    r = simulate(Playback(seq), np.zeros(4), 0.5, params=p, noise=False)
    assert np.abs(r.x).max() < 1e-12


def test_dask_local_cluster_equals_local_with_every_effect_on(ctrl):
    """The disturbed plant on a dask LocalCluster (2 thread workers, chunks of 3 runs) gives
    the local path's numbers bit for bit: every stream is seeded per run."""
    distributed = pytest.importorskip("dask.distributed")
    kw = dict(controller=ctrl, reference=REFS, t_final=2.0,
              params=Parameters().replace(**ALL_ON), seed=9)
    local = simulate(**kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = simulate(**kw, executor=client, chunk_size=3)
    _same(remote, local)
    np.testing.assert_array_equal(remote.dropout, local.dropout)


def _ground_step(load, p=None, x=None):
    """One sample period of the plant from hover at the hover stick with `load`."""
    p = p or Parameters().replace(If=0.0)
    B = 1 if load is None else load.thrust.size
    plant = disturbances.DisturbedPlant(p, np.arange(B), 0, p.T, 10, False)
    u = np.tile([0.0, 0.0, forces.hover_stick(p), 0.0], (B, 1))
    x = np.zeros((B, 15)) if x is None else x
    out = np.empty((2, B, 15))
    plant.step(x, u, 0, 0.0, out, ground=load)
    return out[1]


def _load(thrust=1.0, roll=0.0, pitch=0.0, turbulence=1.0):
    return disturbances.GroundLoad(*(np.atleast_1d(np.asarray(v, dtype=float))
                                     for v in (thrust, roll, pitch, turbulence)))


def test_a_neutral_ground_load_changes_nothing_bit_for_bit():
    np.testing.assert_array_equal(_ground_step(_load()), _ground_step(None))
    p = Parameters().replace(dist_sigma_x=0.05, dist_tau_x=0.5)
    np.testing.assert_array_equal(_ground_step(_load(), p), _ground_step(None, p))


def test_ground_thrust_ratio_accelerates_upwards_by_its_extra_thrust():
    """From hover at the hover stick, T_IGE/T_OGE = k adds (k - 1) m g upwards: after one
    period (no inflow damping) v3 = -(k - 1) g T exactly (constant force, level)."""
    p = Parameters().replace(If=0.0)
    k = 1.2
    x = _ground_step(_load(thrust=k), p)
    np.testing.assert_allclose(x[0, 8], -(k - 1) * p.g * p.T, rtol=1e-9)
    np.testing.assert_allclose(x[0, [6, 7, 9, 10, 11]], 0.0, atol=1e-15)


def test_ground_moments_roll_and_pitch_the_way_the_thrust_differs():
    """k_4 > k_2 (more lift on the -y_b side) rolls positive; k_1 > k_3 pitches so the +x_b
    side rises (positive theta). The stick offset is a1 tau / (I b0) (GroundLoad)."""
    p = Parameters().replace(If=0.0)
    x = _ground_step(_load(roll=0.1, pitch=0.0), p)
    assert x[0, 9] > 0 and abs(x[0, 10]) < 1e-15
    x = _ground_step(_load(roll=0.0, pitch=0.1), p)
    assert x[0, 10] > 0 and abs(x[0, 9]) < 1e-15
    # The offset is exact in stick units: compare with the same stick added by hand.
    tau = 0.1 * p.arm_length * p.m * p.g / 4
    offset = p.a1_phi * tau / (p.inertia_xy * p.b0_phi)
    plant = disturbances.DisturbedPlant(p, [0], 0, p.T, 10, False)
    out = np.empty((2, 1, 15))
    plant.step(np.zeros((1, 15)), np.array([[offset, 0.0, forces.hover_stick(p), 0.0]]), 0,
               0.0, out)
    np.testing.assert_allclose(_ground_step(_load(roll=0.1), p)[0], out[1, 0], rtol=1e-12,
                               atol=1e-15)


def test_ground_turbulence_scales_every_disturbance_channel():
    p = Parameters().replace(dist_sigma_x=0.05, dist_tau_x=0.5, dist_sigma_phi=0.5,
                             dist_tau_phi=0.5)
    calm, rough = _ground_step(_load(), p), _ground_step(_load(turbulence=3.0), p)
    # Velocity and roll-rate derivative respond linearly to the held disturbance.
    np.testing.assert_allclose(rough[0, 6], 3.0 * calm[0, 6], rtol=1e-9)
    np.testing.assert_allclose(rough[0, 12], 3.0 * calm[0, 12], rtol=1e-9)
