"""The batch split over threads (quadmodel.model.threads): the same bits on 1 and 2 threads
for the compiled RK4 (idealised and with every plant addition), the LQ step and a whole
disturbed `simulate` run; the thread count's sources and refused values."""

import threading

import numpy as np
import pytest

from quadmodel.control import lq
from quadmodel.control import lq_controller as lqc
from quadmodel.errors import QuadmodelError
from quadmodel.model import nonlinear, threads
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters
from quadmodel.simulation.simulate import simulate

EVERY_EFFECT = dict(dist_sigma_x=0.02, dist_sigma_y=0.03, dist_sigma_z=0.02,
                    dist_sigma_phi=0.3, dist_sigma_theta=0.2, dist_sigma_psi=0.3,
                    dist_tau_x=0.5, dist_tau_phi=0.2, delay_samples=3, motor_tau=0.03,
                    drag_lin=0.05, drag_quad=0.05, dropout_rate=0.1)
B = 3 * threads.MIN_RUNS_PER_THREAD + 5          # splits unevenly into 2 and 3 ranges


@pytest.fixture
def counted(monkeypatch):
    """Records the row ranges every `split_rows` call ran, by thread."""
    seen = []
    real = threads.split_rows

    def spy(kernel, n, *args):
        def wrapped(*a):
            seen.append((a[-2], a[-1], threading.current_thread() is threading.main_thread()))
            return kernel(*a)
        return real(wrapped, n, *args)

    monkeypatch.setattr(nonlinear, "split_rows", spy)
    monkeypatch.setattr(lqc, "split_rows", spy)
    return seen


def _with_threads(monkeypatch, n, fn):
    monkeypatch.setattr(threads, "THREADS", n)
    return fn()


def test_compiled_rk4_same_bits_on_1_2_3_threads(monkeypatch, counted):
    if nonlinear._rk4_zoh_compiled is None:
        pytest.skip("numba is not installed")
    p = Parameters().replace(**{k: v for k, v in EVERY_EFFECT.items() if k != "dropout_rate"})
    rng = np.random.default_rng(3)
    N = 7
    x = np.zeros((B, 15))
    x[:, 3:12] = rng.normal(0, 0.3, (B, 9))
    u = rng.normal(0, 5, (N, B, 4))
    f = rng.normal(0, 1, (N, B, 3))
    P = nonlinear.kernel_parameters(p, B)
    E = nonlinear.kernel_parameters(p, B, nonlinear.EFFECT_PARAMETERS)
    E[2, ::3] = 0.0                                  # per-run motor lag on and off

    def run():
        lag = np.linspace(-1, 1, B)
        eff = nonlinear.rk4_zoh_effects(x, u, f, P, E, lag, 0.001, 4, 2.0, True, True)
        ideal = nonlinear.rk4_zoh(x, u, P, 0.001, 4, 2.0, True, True)
        return eff, lag, ideal

    one = _with_threads(monkeypatch, 1, run)
    assert counted == [(0, B, True), (0, B, True)]
    counted.clear()
    for n in (2, 3):
        many = _with_threads(monkeypatch, n, run)
        for a, b in zip(one, many):
            np.testing.assert_array_equal(a, b)
        # n ranges per call, covering the batch, all but the first off the main thread.
        assert len(counted) == 2 * n
        assert sorted((lo, hi) for lo, hi, _ in counted[:n]) == [
            (B * i // n, B * (i + 1) // n) for i in range(n)]
        assert sum(main for *_, main in counted) == 2
        counted.clear()
    assert np.abs(one[0] - one[2]).max() > 1e-3      # the effects did something


def test_disturbed_lq_simulation_same_bits_on_1_and_2_threads(monkeypatch, counted):
    """The whole local path (LQ step and effects RK4 split, everything else serial)."""
    p = Parameters().replace(vicon_variance=VICON_PRECISION_VARIANCE)
    ctrl = lqc.LQController(p, lq.design(p))
    rng = np.random.default_rng(0)
    refs = np.column_stack([rng.uniform(-1, 1, (B, 2)), rng.uniform(-1.5, -0.5, B),
                            np.zeros(B)])
    q = p.replace(**EVERY_EFFECT)

    def run():
        return simulate(ctrl, refs, 0.5, params=q, record_every=5, substeps=4, seed=2)

    a = _with_threads(monkeypatch, 1, run)
    assert all(hi - lo == B for lo, hi, _ in counted)
    counted.clear()
    b = _with_threads(monkeypatch, 2, run)
    assert {hi - lo for lo, hi, _ in counted} == {B // 2, B - B // 2}
    for name in "xyur":
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_no_split_off_the_main_thread_or_for_small_batches(monkeypatch):
    monkeypatch.setattr(threads, "THREADS", 2)
    calls = []

    def kernel(lo, hi):
        calls.append((lo, hi))
        return hi - lo

    assert threads.split_rows(kernel, 2 * threads.MIN_RUNS_PER_THREAD - 1) == [
        2 * threads.MIN_RUNS_PER_THREAD - 1]
    t = threading.Thread(target=threads.split_rows, args=(kernel, 1000))
    t.start()
    t.join()
    assert calls[-1] == (0, 1000)
    assert threads.split_rows(kernel, 1000) == [500, 500]


def test_thread_count_sources_and_refusals(monkeypatch):
    monkeypatch.setattr(threads, "THREADS", None)
    monkeypatch.setenv("QUADMODEL_THREADS", "1")
    assert threads.threads() == 1
    monkeypatch.setenv("QUADMODEL_THREADS", "3")
    assert threads.threads() == 3
    monkeypatch.delenv("QUADMODEL_THREADS")
    assert 1 <= threads.threads() <= 8
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("QUADMODEL_THREADS", bad)
        with pytest.raises(threads.ThreadsError, match="QUADMODEL_THREADS must be"):
            threads.threads()
    monkeypatch.delenv("QUADMODEL_THREADS")
    for bad in (0, 1.5, True):
        monkeypatch.setattr(threads, "THREADS", bad)
        with pytest.raises(QuadmodelError, match="THREADS must be None or an int"):
            threads.threads()


def _rows(lo, hi):
    return (lo, hi, threading.current_thread().name)


def _split_in_child(B):
    return threads.split_rows(_rows, B)


def test_a_forked_child_makes_its_own_pool(monkeypatch):
    """A child forked after the parent made its pool inherits the pool object but none of
    its threads: without a fresh pool its split would wait forever."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    monkeypatch.setattr(threads, "THREADS", 2)
    B = 2 * threads.MIN_RUNS_PER_THREAD
    assert len(threads.split_rows(_rows, B)) == 2            # the parent's pool exists now
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
    try:
        parts = pool.submit(_split_in_child, B).result(timeout=30)
    finally:
        for process in list(pool._processes.values()):   # a hung child must not hang us
            process.kill()
        pool.shutdown(wait=False, cancel_futures=True)
    assert [p[:2] for p in parts] == [(0, B // 2), (B // 2, B)]
