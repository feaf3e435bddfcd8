"""Closed-loop simulation (quadmodel.simulation.simulate) and the LQ runtime controller.

The compiled plant costs a few microseconds per run and sample period; what remains is the
controllers' numpy arithmetic (~0.4 ms per step at any small batch size), so runs are still
batched where possible and short.
"""

import control as ct
import numpy as np
import pytest

from quadmodel.control import closedloop, lq
from quadmodel.control.lq_controller import LQController, LQControllerError
from quadmodel.control.pid import PIDController
from quadmodel.control.frames import rotate_xy
from quadmodel.simulation.simulate import Dropouts, SimulationError, simulate


def _linear_response(p, design, refs, t):
    """Outputs ``(B, K, 6)`` and inputs ``(B, K, 4)`` of the linear discrete closed loop."""
    cl = closedloop.Loop(p, design, "intended").closed_loop()
    ys, us = [], []
    for r in refs:
        out = ct.forced_response(cl, T=t, U=np.tile(np.asarray(r, float)[:, None], (1, t.size)))
        ys.append(out.outputs[:6].T)
        us.append(out.outputs[6:].T)
    return np.array(ys), np.array(us)


def test_nonlinear_loop_agrees_with_linear_closed_loop(p, design):
    """Noise off, small steps from hover: the sampled-data nonlinear loop (RK4 plant, stick
    collective through eq. A.4) and `closedloop.Loop(..., "intended").closed_loop()` agree.

    The residual is the plant's nonlinearity (tilt reduces vertical thrust ~ theta^2/2;
    curvature of the thrust polynomial ~ dS^2; the rotation matrices), so it is second order
    in the step: with 1 cm steps it is below 1e-3 of the step (measured: 2e-9 m on x, 1e-6 m
    of z coupling, 2.2e-6 m on a z step — 2e-4 of it), and doubling the step multiplies it by
    about 4 (checked: a linear mismatch, e.g. a wrong gain or a one-sample shift, would
    scale by 2 and be orders of magnitude larger). RK4 errors are ~1e-11 m (next test).
    Controller products are row-wise (einsum), so this also checks the batched arithmetic.
    """
    unit = np.eye(4) * 0.01
    refs = np.vstack([unit, 2 * unit])
    ctrl = LQController(p, design)
    res = simulate(ctrl, refs, 5.0, params=p, position=np.zeros(3), noise=False)
    y_lin, u_lin = _linear_response(p, design, refs, res.t)
    err = np.abs(res.x[:, :, :6] - y_lin).max(axis=1)          # (8 runs, 6 outputs)
    assert err[:4].max() < 1e-3 * 0.01
    ratio = err[4:7].max(axis=1) / err[:3].max(axis=1)
    assert np.all((ratio > 3.5) & (ratio < 4.5)), ratio
    # A yaw step at zero roll and pitch meets a plant that is exactly linear (psi_dot = w3,
    # eq. 3.9): only round-off is left.
    assert err[[3, 7]].max() < 1e-10
    # The sticks, the collective compared as force.
    u_nl = res.u.copy()
    u_nl[..., 2] = ctrl.force_from_stick(res.u[..., 2])
    scale = np.abs(u_lin[:4]).max()
    assert np.abs(u_nl[:4] - u_lin[:4]).max() < 1e-3 * scale
    # Tracking actually happened (the comparison is not between two zero responses).
    assert np.allclose(res.x[:4, -1, [0, 1, 2, 5]].diagonal(), 0.01, rtol=0.05)


def test_halving_the_integration_step(p, design):
    """1-m steps in x, y and z for 10 s: substeps 10 -> 20 changes positions by < 1e-9 m and
    every state and stick by < 1e-5 (measured 1.5e-11 m, 5e-7 in the angular
    accelerations and in the sticks): RK4 at 1 ms is converged for this loop."""
    ctrl = LQController(p, design)
    ref = [1.0, 1.0, -1.0, 0.0]
    a = simulate(ctrl, ref, 10.0, params=p, noise=False, substeps=10)
    b = simulate(ctrl, ref, 10.0, params=p, noise=False, substeps=20)
    assert np.abs(a.x[..., :3] - b.x[..., :3]).max() < 1e-9
    assert np.abs(a.x - b.x).max() < 1e-5
    assert np.abs(a.u - b.u).max() < 1e-5
    assert np.allclose(a.x[0, -1, :3], ref[:3], atol=0.05)     # the step is flown


def test_determinism_and_batch_split(p, design):
    ctrl = LQController(p, design)
    refs = np.array([[0.2, 0, 0, 0], [0, 0.2, 0, 0], [0, 0, -0.2, 0], [0, 0, 0, 0.2]])
    kw = dict(params=p, seed=7, substeps=2)
    all4 = simulate(ctrl, refs, 1.0, **kw)
    again = simulate(ctrl, refs, 1.0, **kw)
    first = simulate(ctrl, refs[:1], 1.0, runs=[0], **kw)
    rest = simulate(ctrl, refs[1:], 1.0, runs=[1, 2, 3], **kw)
    for name in ("x", "y", "u", "r"):
        assert np.array_equal(getattr(all4, name), getattr(again, name))
        split = np.concatenate([getattr(first, name), getattr(rest, name)])
        assert np.array_equal(getattr(all4, name), split), name
    assert np.array_equal(all4.run, [0, 1, 2, 3])
    other = simulate(ctrl, refs, 1.0, params=p, seed=8, substeps=2)
    assert not np.array_equal(all4.y, other.y)
    # The noise is the Vicon noise of ch. 5.2.
    noise = all4.y - all4.x[..., :6]
    assert abs(noise.std() - np.sqrt(p.vicon_variance)) < 0.1 * np.sqrt(p.vicon_variance)


def test_a_repeated_run_index_flies_other_plants_on_the_same_noise(p, design):
    # Common random numbers in one batch: run 5 of two plants (one with coloured
    # disturbances and a delay) is, bit for bit, run 5 of each flown alone.
    ctrl = LQController(p, design)
    disturbed = p.replace(dist_sigma_x=0.05, dist_tau_x=0.5, delay_samples=4.0, drag_lin=0.4)
    kw = dict(seed=3, substeps=2)
    both = simulate(ctrl, [0.2, 0, -1, 0], 1.0, params=[p, disturbed], runs=[5, 5], **kw)
    for b, q in enumerate((p, disturbed)):
        alone = simulate(ctrl, [0.2, 0, -1, 0], 1.0, params=q, runs=[5], **kw)
        for name in ("x", "y", "u"):
            assert np.array_equal(getattr(both, name)[b], getattr(alone, name)[0]), name
    noise = both.y - both.x[..., :6]
    assert np.array_equal(noise[0, :1], noise[1, :1])      # the same draw, before any delay
    assert not np.array_equal(both.x[0], both.x[1])


def test_pid_flies_a_one_metre_step(p):
    """The ch. 10 cascade on the nonlinear plant: a 1-m x step, noise off. Settles to < 1 cm
    after 20 s (measured 6.7 mm at 20 s, 2.7 mm at 25 s), stays inside the 5 x 6 m room."""
    res = simulate(PIDController(params=p), [1.0, 0.0, 0.0, 0.0], 25.0, params=p,
                   noise=False, substeps=4, record_every=5)
    err = np.abs(res.x[0, :, 0] - 1.0)
    assert err[res.t >= 20].max() < 0.01
    assert np.all(np.abs(res.x[0, :, 0]) < 2.5) and np.all(np.abs(res.x[0, :, 1]) < 3.0)
    assert np.abs(res.x[0, :, 1:3]).max() < 0.1


def test_sticks_saturate(p, design):
    """A 3-m step in x and z drives the LQ sticks to their limits; they stay within +-100."""
    res = simulate(LQController(p, design), [3.0, 0.0, -3.0, 0.0], 1.0, params=p,
                   noise=False, substeps=2)
    assert np.abs(res.u).max() <= 100.0
    assert np.isclose(np.abs(res.u).max(), 100.0)


def test_per_run_parameters_match_single_runs(p, design):
    """A batch with per-run masses equals the runs simulated one at a time."""
    ps = [p, p.replace(m=0.45)]
    ctrl = LQController(p, design)
    both = simulate(ctrl, [0.0, 0.0, -0.5, 0.0], 1.0, params=ps, substeps=2, noise=False)
    heavy = simulate(ctrl, [0.0, 0.0, -0.5, 0.0], 1.0, params=ps[1], substeps=2, noise=False)
    assert np.allclose(both.x[1], heavy.x[0], rtol=0, atol=1e-12)
    assert not np.allclose(both.x[0], both.x[1])


def test_yaw_scheduling_keeps_the_response(p, design):
    """ch. 11.7.2: at psi = 1 rad the scheduled loop flies an x step like at psi = 0 (within
    1 cm, measured 7.5 mm); without scheduling (gains and observer of psi = 0) it diverges."""
    def ref(psi):
        return lambda t: [1.0 if t >= 1.0 else 0.0, 0.0, 0.0, psi]
    x0 = np.zeros(15)
    x0[5] = 1.0
    kw = dict(params=p, noise=False, substeps=2)
    base = simulate(LQController(p, design), ref(0.0), 6.0, **kw)
    turned = simulate(LQController(p, design), ref(1.0), 6.0, x0=x0, **kw)
    assert np.abs(turned.x[0, :, :3] - base.x[0, :, :3]).max() < 0.01
    unscheduled = LQController(p, design, yaw_scheduling=False)
    try:
        off = simulate(unscheduled, ref(1.0), 6.0, x0=x0, **kw)
        assert np.abs(off.x[0, :, :3] - base.x[0, :, :3]).max() > 0.1
    except SimulationError:
        pass                                                  # diverged to non-finite


def test_rotate_xy_is_yaw_scheduled_gain():
    rng = np.random.default_rng(3)
    K, v, psi = rng.normal(size=(4, 15)), rng.normal(size=15), 0.7
    assert np.allclose(lq.yaw_scheduled(K, psi, (0, 1)) @ v, K @ rotate_xy(v, psi))


def test_lq_controller_basics(p, design):
    ctrl = LQController(p, design)
    y0 = np.array([0.1, -0.2, -1.0, 0.0, 0.0, 0.3])
    ctrl.reset(y0)
    assert np.array_equal(ctrl.observer_state[:6], y0)
    assert not ctrl.observer_state[6:].any() and not ctrl.integrators.any()
    y, r = y0.copy(), np.r_[y0[:3], y0[5]]
    u = ctrl.step(y, r)
    assert np.array_equal(y, y0) and np.array_equal(r, np.r_[y0[:3], y0[5]])  # untouched
    assert np.allclose(u, [0, 0, ctrl.s_hover, 0], atol=1e-9)   # at rest: hover
    # Yaw error is wrapped: a reference 2 pi away is the same reference.
    ctrl.reset(y0)
    u_wrapped = ctrl.step(y0, r + [0, 0, 0, 2 * np.pi])
    assert np.allclose(u_wrapped, u, atol=1e-9)
    # Batched reset/step equals per-vehicle runs.
    Y = np.stack([y0, y0 + 0.05])
    R = np.array([[0.5, 0, -1, 0.3], [0.0, 0.4, -1.2, 0.1]])
    ctrl.reset(Y)
    U = np.array([ctrl.step(Y, R) for _ in range(3)])
    for i in range(2):
        ctrl.reset(Y[i])
        Ui = np.array([ctrl.step(Y[i], R[i]) for _ in range(3)])
        assert np.allclose(U[:, i], Ui, atol=1e-12)


def test_lq_controller_rejects_bad_inputs(p, design):
    ctrl = LQController(p, design)
    with pytest.raises(LQControllerError, match="reset"):
        ctrl.step(np.zeros(6), np.zeros(4))
    with pytest.raises(LQControllerError, match="6 entries"):
        ctrl.reset(np.zeros(5))
    ctrl.reset(np.zeros((2, 6)))
    with pytest.raises(LQControllerError, match="shape"):
        ctrl.step(np.zeros(6), np.zeros(4))
    with pytest.raises(LQControllerError, match="non-finite"):
        ctrl.step(np.full((2, 6), np.nan), np.zeros(4))
    with pytest.raises(LQControllerError, match="fit the batch"):
        ctrl.step(np.zeros((2, 6)), np.zeros((3, 4)))
    with pytest.raises(LQControllerError, match="limit"):
        LQController(p, design, limit=-1)


def test_simulate_rejects_bad_inputs(p, design):
    ctrl = LQController(p, design)
    ref = np.zeros(4)
    bad = [
        (dict(t_final=0.015), "multiple of T"),
        (dict(t_final=-1.0), "> 0"),
        (dict(reference=np.zeros(3)), "shape"),
        (dict(reference=np.zeros((2, 4)), position=np.zeros((3, 3))), "inconsistent"),
        (dict(position=np.zeros(3), x0=np.zeros(15)), "not both"),
        (dict(substeps=0), "substeps"),
        (dict(seed=-1), "seed"),
        (dict(runs=[0, -1]), ">= 0"),
        (dict(runs=2, reference=np.zeros((3, 4))), "runs"),
        (dict(noise="yes"), "noise"),
        (dict(controller=object()), "reset"),
        (dict(reference=lambda t: [0.0, np.inf, 0.0, 0.0]), "finite"),
        (dict(params=[p, "m"]), "Parameters"),
    ]
    for changes, match in bad:
        kw = dict(controller=ctrl, reference=ref, t_final=0.05)
        kw.update(changes)
        with pytest.raises(SimulationError, match=match):
            simulate(kw.pop("controller"), kw.pop("reference"), kw.pop("t_final"), **kw)


def test_result_frame_and_factory(p, design):
    res = simulate(lambda: LQController(p, design), np.zeros((2, 4)), 0.05, params=p,
                   substeps=1, record_every=2)
    assert np.allclose(res.t, [0.0, 0.02, 0.04, 0.05])
    df = res.to_frame()
    assert len(df) == 2 * 4 and set(df["run"]) == {0, 1}
    assert {"t", "x", "psi", "v1", "meas_x", "meas_psi", "x_ref", "S_col"} <= set(df.columns)
    assert len(df.columns) == 2 + 15 + 6 + 4 + 4
    assert np.array_equal(df.loc[df["run"] == 1, "x"], res.x[1, :, 0])


def _sweep_kwargs(p, design):
    """A small sweep exercising every per-run input: masses, references r(t) of shape
    (B, 4), start positions, noise and dropouts."""
    B = 5
    refs = np.array([[0.3 * i, -0.2, -1.0 + 0.1 * i, 0.2 * i] for i in range(B)])
    return dict(controller=LQController(p, design),
                reference=lambda t: refs * min(1.0, t),
                t_final=0.5, params=[p.replace(m=0.38 + 0.01 * i) for i in range(B)],
                position=np.column_stack([np.zeros(B), np.zeros(B), -np.ones(B)]),
                runs=[3, 9, 1, 4, 7], seed=5, substeps=2,
                dropouts=Dropouts(rate=8.0, mean_duration=0.02))


def _assert_same(a, b):
    for name in ("t", "run", "x", "y", "u", "r", "dropout"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_executor_dask_local_cluster_equals_local(p, design):
    """The same sweep on a dask LocalCluster (2 workers; threads, which need no process
    start-up and no pickling of the test's lambda) in chunks of 2 runs: the numbers are the
    local path's bit for bit, because noise and dropouts are seeded per run."""
    distributed = pytest.importorskip("dask.distributed")
    kw = _sweep_kwargs(p, design)
    local = simulate(**kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        fresh = LQController(p, design)
        remote = simulate(**dict(kw, controller=fresh), executor=client, chunk_size=2)
        default_chunks = simulate(**kw, executor=client)         # ceil(5 / 2 workers)
    _assert_same(local, remote)
    _assert_same(local, default_chunks)
    assert local.dropout.any()                                   # the sweep had dropouts
    # The controller passed in was copied per chunk, never stepped itself.
    assert fresh.batch_shape is None


def test_executor_protocol_and_errors(p, design):
    """Any object with submit(fn, arg) -> future works (here concurrent.futures threads,
    and a factory for the controller); bad executors and chunk sizes are refused."""
    import pickle
    from concurrent.futures import Future, ThreadPoolExecutor

    kw = _sweep_kwargs(p, design)
    kw["controller"] = lambda: LQController(p, design)
    local = simulate(**kw)
    with ThreadPoolExecutor(max_workers=2) as pool:
        _assert_same(local, simulate(**kw, executor=pool, chunk_size=3))
    # Worker processes get the chunk function and its arguments pickled (plain pickle: a
    # constant reference, no lambdas). A process pool costs ~20 s of imports here, so the
    # round trip is checked with an executor that pickles and runs in this process.
    class PicklingExecutor:
        def submit(self, fn, arg):
            fn, arg = pickle.loads(pickle.dumps((fn, arg)))
            done = Future()
            done.set_result(fn(arg))
            return done

    kw_p = dict(kw, reference=[0.5, 0.0, -1.0, 0.1], controller=LQController(p, design))
    _assert_same(simulate(**kw_p), simulate(**kw_p, executor=PicklingExecutor(), chunk_size=3))
    with pytest.raises(SimulationError, match="submit"):
        simulate(**kw, executor=object())
    with ThreadPoolExecutor(max_workers=1) as pool:
        with pytest.raises(SimulationError, match="chunk_size"):
            simulate(**kw, executor=pool, chunk_size=0)


def test_dropout_model_is_seeded_and_has_the_stated_statistics():
    """Per run: starts at `rate` per second of tracking, geometric lengths with mean
    `mean_duration` (checked on 2000 s), depending on (seed, run) only, and a prefix of
    the longer record."""
    T, n = 0.01, 200_000
    d = Dropouts(rate=0.5, mean_duration=0.05)
    m = d.mask(run=3, seed=1, n_samples=n, T=T)
    assert np.array_equal(m, d.mask(3, 1, n, T))
    assert np.array_equal(m[:1000], d.mask(3, 1, 1000, T))
    assert not np.array_equal(m, d.mask(4, 1, n, T))
    assert not np.array_equal(m, d.mask(3, 2, n, T))
    edges = np.diff(m.astype(int))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    lengths = (ends - starts[:ends.size]) * T
    tracked = (~m).sum() * T
    assert starts.size / tracked == pytest.approx(d.rate, rel=0.1)   # ~1000 events
    assert lengths.mean() == pytest.approx(d.mean_duration, rel=0.1)
    assert not Dropouts(rate=0.0).mask(0, 0, n, T).any()
    for bad, match in ((dict(rate=-1.0), "rate"), (dict(mean_duration=0.0), "mean_duration"),
                       (dict(rate=float("nan")), "finite"), (dict(rate="1"), "number")):
        with pytest.raises(SimulationError, match=match):
            Dropouts(**bad)
    with pytest.raises(SimulationError, match="rate <= 100"):
        Dropouts(rate=150.0).mask(0, 0, 10, T)


def test_dropouts_reach_the_controller(p, design):
    """During a dropout the measured orientation is exactly 0 and the positions are
    measured as usual; the noise stream is the one without dropouts; the LQ controller
    flies on the zeroed angles (its sticks differ from the first dropout on)."""
    ctrl = LQController(p, design)
    x0 = np.zeros(15)
    x0[[2, 5]] = -1.0, 0.5                                  # hover at z = -1 with yaw 0.5
    kw = dict(params=p, x0=x0, seed=2, substeps=2)
    ref = [0.0, 0.0, -1.0, 0.5]
    plain = simulate(ctrl, ref, 2.0, **kw)
    lost = simulate(ctrl, ref, 2.0, dropouts=Dropouts(rate=2.0, mean_duration=0.05), **kw)
    assert plain.dropout is None and lost.dropout.shape == lost.x.shape[:2]
    d = lost.dropout[0]
    first = np.flatnonzero(d)[0]
    assert d.sum() >= 3
    assert np.all(lost.y[0, d, 3:] == 0.0)
    assert np.all(lost.y[0, ~d, 5] != 0.0)
    # Positions: true position + the same noise as without dropouts.
    noise_lost = lost.y[0, :, :3] - lost.x[0, :, :3]
    noise_plain = plain.y[0, :, :3] - plain.x[0, :, :3]
    np.testing.assert_allclose(noise_lost, noise_plain, rtol=0, atol=1e-12)
    assert np.array_equal(lost.u[0, :first], plain.u[0, :first])
    assert np.abs(lost.u[0, first] - plain.u[0, first]).max() > 1.0
    assert "meas_dropout" in lost.to_frame().columns
    with pytest.raises(SimulationError, match="Dropouts"):
        simulate(ctrl, ref, 0.05, dropouts=0.1, **kw)
