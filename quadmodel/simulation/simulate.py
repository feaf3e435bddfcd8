"""Closed-loop, sampled-data simulation of the nonlinear plant with a runtime controller.

The loop is the real vehicle's (ch. 1.3, ch. 11.7): every ``T = p.T`` (0.01 s) the
controller receives a Vicon measurement (positions and Euler angles, with the Gaussian noise
of ch. 5.2 when ``noise=True``) and the reference, and returns the four sticks
``[S_phi, S_theta, S_col, S_psi]``; they are held (ZOH) while the nonlinear plant
(`quadmodel.model.nonlinear.rhs` with the stick collective, optionally the battery of eq. 5.1) is
integrated by `quadmodel.model.nonlinear.open_loop` (classical RK4 at ``T / substeps``).

Batches: B independent runs are simulated together (vectorised over a leading run axis).
Run ``i`` of a call is identified by its run index ``runs[i]``; its measurement noise comes
from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(run,)))`` — the ``run``-th
child of ``SeedSequence(seed).spawn(...)`` — so a run's result depends on ``(seed, run)``
only, not on which batch it was computed in (tested: one batch of 4 equals 1 + 3). Run
indices may repeat: runs of one index draw the same noise, which is how one batch flies
several plants (`params`) on common random numbers.

Per-run plant parameters: `params` is one `Parameters` or a sequence of B of them (e.g.
different masses); the controller is one object for the whole batch (typically designed for
the nominal parameters: model mismatch is then what the batch explores).

Integration: `quadmodel.model.nonlinear.rk4_zoh`, the RK4 of `nonlinear.rhs` compiled into one loop
per run (numba), so a sample period costs microseconds per run and a run's numbers never
depend on the other runs of its batch.

Executors: with ``executor=`` (a ``dask.distributed.Client``, a
``concurrent.futures.Executor``, or any object whose ``submit(fn, arg)`` returns a future
with ``result()``), the batch is cut into chunks of `chunk_size` runs, each chunk simulated
by a `simulate` call on the executor, and the results joined in order. Since noise and
dropouts are seeded per run, the numbers are those of the local path (tested on a dask
``LocalCluster``).

Vicon dropouts (`Dropouts`, optional): the motion-capture system sometimes loses the body;
it then reports the orientation as zero (ch. 8.1.3, Fig. 8.4) and the controller flies on
that measurement. ``params.dropout_rate > 0`` builds the same model from the parameters.

Plant additions (`quadmodel.simulation.disturbances`: coloured disturbances, latency, motor
lag, drag): off unless their `Parameters` fields are set; then each sample period goes
through `disturbances.DisturbedPlant`, seeded per run like the noise.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from quadmodel.model import linear, nonlinear
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import disturbances

__all__ = ["STATE_NAMES", "MEASUREMENT_NAMES", "REFERENCE_NAMES", "INPUT_NAMES",
           "NOISE_CHUNK", "SimulationError", "SimulationResult", "Dropouts", "MixedBatch",
           "StackedParameters", "simulate"]

STATE_NAMES = linear.STATE_NAMES
MEASUREMENT_NAMES = tuple(f"meas_{n}" for n in linear.OUTPUT_NAMES)
REFERENCE_NAMES = ("x_ref", "y_ref", "z_ref", "psi_ref")
INPUT_NAMES = ("S_phi", "S_theta", "S_col", "S_psi")
#: Samples of the measurement noise drawn per generator call (any value gives the same
#: stream; it only bounds the memory of the pre-drawn noise).
NOISE_CHUNK = 256


#: Arguments a simulation cannot use (shapes, values, controllers, step sizes): one error for
#: the plant's integration and the closed loop alike.
SimulationError = nonlinear.SimulationError


class StackedParameters:
    """Duck-typed `Parameters` for `nonlinear.rhs`: a field equal over the runs is a float,
    a field that differs is an array ``(B,)`` (it broadcasts with ``x[..., i]``)."""

    def __init__(self, params: Sequence[Parameters]):
        self._values = {}
        for f in dataclasses.fields(Parameters):
            v = np.array([getattr(p, f.name) for p in params], dtype=float)
            self._values[f.name] = float(v[0]) if np.all(v == v[0]) else v
        if not isinstance(self._values["T"], float):
            raise SimulationError("all runs must share one sample time T")

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __bool__(self) -> bool:
        return True

    @property
    def hover_force(self):
        return self.m * self.g


@dataclass(frozen=True)
class SimulationResult:
    """Samples of a closed-loop simulation at the controller instants ``t_k = k T``.

    Arrays are run-first: `x` ``(B, K, 15)`` true states (order eq. 7.14), `y` ``(B, K, 6)``
    measurements the controller received, `u` ``(B, K, 4)`` sticks it returned (held from
    ``t_k`` to ``t_k + T``; the last sample, at `t_final`, was computed but not applied), `r`
    ``(B, K, 4)`` references; `t` ``(K,)`` [s]; `run` ``(B,)`` run indices.
    With ``record_every = d`` only every d-th instant (and ``t = 0``) is kept.
    """

    t: np.ndarray
    run: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    seed: int
    substeps: int
    noise: bool
    battery: bool
    #: ``(B, K)``: True where the measurement was a Vicon dropout (None without `Dropouts`).
    dropout: np.ndarray | None = None

    @property
    def n_runs(self) -> int:
        return int(self.run.shape[0])

    def to_frame(self) -> pd.DataFrame:
        """Tidy table: one row per run and instant, columns ``run, t``, the states, the
        measurements (``meas_*``), the references and the sticks."""
        B, K = self.x.shape[:2]
        cols = {"run": np.repeat(self.run, K), "t": np.tile(self.t, B)}
        for arr, names in ((self.x, STATE_NAMES), (self.y, MEASUREMENT_NAMES),
                           (self.r, REFERENCE_NAMES), (self.u, INPUT_NAMES)):
            flat = arr.reshape(B * K, -1)
            for j, n in enumerate(names):
                cols[n] = flat[:, j]
        if self.dropout is not None:
            cols["meas_dropout"] = self.dropout.reshape(B * K)
        return pd.DataFrame(cols)


@dataclass(frozen=True)
class Dropouts:
    """A seeded model of Vicon losing the body (ch. 8.1.3, Fig. 8.4).

    The report says only that Vicon "lost the orientation of the quad rotor for a short
    period of time" and that "the orientation is set to zero" then (two such spikes in
    Fig. 8.4); it gives no rate or duration, so both are parameters here and the defaults
    are illustrative, not measured. Per run, a dropout starts at each sample with
    probability ``rate * T`` (so starts are a Bernoulli process of `rate` per second while
    Vicon tracks); its length in samples is geometric with mean ``mean_duration / T``
    (at least one sample). During a dropout the measured ``phi, theta, psi`` are exactly 0
    (no noise: the value Vicon writes), the positions are measured as usual.

    Each run draws its dropouts from its own generator,
    ``default_rng(SeedSequence(seed, spawn_key=(run, 1)))``, independent of the noise
    stream ``spawn_key=(run,)``: switching dropouts on does not change the noise, and a
    run's dropouts depend on ``(seed, run)`` only. A longer simulation extends the same
    sequence (the first seconds are the same for any `t_final`).
    """

    #: Dropout starts per second of tracked flight [1/s].
    rate: float = 0.05
    #: Mean length of a dropout [s].
    mean_duration: float = 0.03

    def __post_init__(self) -> None:
        for name in ("rate", "mean_duration"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise SimulationError(f"Dropouts.{name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise SimulationError(f"Dropouts.{name} must be finite, got {v!r}")
        if self.rate < 0:
            raise SimulationError(f"Dropouts.rate must be >= 0 [1/s], got {self.rate}")
        if self.mean_duration <= 0:
            raise SimulationError(f"Dropouts.mean_duration must be > 0 [s], got "
                                  f"{self.mean_duration}")

    def mask(self, run: int, seed: int, n_samples: int, T: float) -> np.ndarray:
        """``(n_samples,)`` booleans: True at the samples of run `run` that are dropouts."""
        p_start = self.rate * T
        if p_start > 1:
            raise SimulationError(f"Dropouts.rate * T = {p_start:g} is a probability per "
                                  f"sample and must be <= 1; use rate <= {1 / T:g} 1/s")
        mask = np.zeros(n_samples, dtype=bool)
        if p_start == 0:
            return mask
        p_len = min(1.0, T / self.mean_duration)     # geometric on {1, 2, ...}: mean 1/p
        rng = np.random.default_rng(np.random.SeedSequence(int(seed),
                                                           spawn_key=(int(run), 1)))
        k = 0
        while True:
            k += int(rng.geometric(p_start))          # samples until the next start
            if k >= n_samples:
                return mask
            d = int(rng.geometric(p_len))
            mask[k:k + d] = True
            k += d


class _RowsOf:
    """A reference ``r(t)`` restricted to some rows of the batch (for one chunk)."""

    def __init__(self, reference: Callable, rows: np.ndarray, B: int):
        self.reference, self.rows, self.B = reference, rows, B

    def __call__(self, t: float) -> np.ndarray:
        value = _as_array(self.reference(t), f"reference({t:g})", 4, self.B)
        return value[self.rows] if value.ndim == 2 else value


def _simulate_chunk(kwargs: dict) -> "SimulationResult":
    """One chunk of an executor batch: `simulate` on the local path (module level, so that
    process-based executors can pickle it)."""
    return simulate(**kwargs)


def _default_chunk_size(executor, B: int) -> int:
    """``ceil(B / workers)``: dask's worker count, a concurrent.futures executor's
    ``_max_workers``, else the machine's cores."""
    workers = None
    nthreads = getattr(executor, "nthreads", None)
    if callable(nthreads):
        try:
            workers = len(nthreads())
        except Exception:              # not a dask client after all
            workers = None
    if not workers:
        workers = getattr(executor, "_max_workers", None)
    if not isinstance(workers, int) or workers < 1:
        workers = os.cpu_count() or 1
    return max(1, -(-B // workers))


class MixedBatch:
    """One controller object for a batch whose runs use different controllers.

    ``MixedBatch([(ctrl_a, rows_a), (ctrl_b, rows_b)])`` steps ``ctrl_a`` on the batch rows
    ``rows_a`` and so on; every row belongs to exactly one controller. It has the
    ``reset(y0)`` / ``step(y, r)`` protocol of `quadmodel.simulation.simulate`, so PID and LQ runs share
    one simulation (its cost is mostly per time step, not per run).
    """

    def __init__(self, parts: Sequence[tuple[object, Sequence[int]]]):
        rows = [np.asarray(r, dtype=int) for _, r in parts]
        allrows = np.concatenate(rows) if rows else np.array([], int)
        if allrows.size == 0 or np.unique(allrows).size != allrows.size:
            raise SimulationError("MixedBatch rows must be non-empty and each row in one part")
        if not np.array_equal(np.sort(allrows), np.arange(allrows.size)):
            raise SimulationError(f"MixedBatch rows must cover 0..B-1, got {sorted(allrows)}")
        self.parts = [(c, r) for (c, _), r in zip(parts, rows)]
        self.size = int(allrows.size)

    def reset(self, y0) -> None:
        y0 = np.asarray(y0, dtype=float)
        if y0.shape != (self.size, 6):
            raise SimulationError(f"y0 must have shape ({self.size}, 6), got {y0.shape}")
        for ctrl, rows in self.parts:
            ctrl.reset(y0[rows])

    def step(self, y, r) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        r = np.broadcast_to(np.asarray(r, dtype=float), (self.size, 4))
        u = np.empty((self.size, 4))
        for ctrl, rows in self.parts:
            u[rows] = ctrl.step(y[rows], r[rows])
        return u


def _as_array(value, name: str, n: int, B: int | None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"{name} must be numeric, got {value!r}") from None
    if a.ndim not in (1, 2) or a.shape[-1] != n:
        raise SimulationError(f"{name} must have shape ({n},) or (runs, {n}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SimulationError(f"{name} must be finite")
    if a.ndim == 2 and B is not None and a.shape[0] != B:
        raise SimulationError(f"{name} has {a.shape[0]} rows but the batch has {B} runs")
    return a


def _batch_size(runs, candidates: list[tuple[str, int | None]]) -> tuple[int, np.ndarray]:
    sizes = {name: b for name, b in candidates if b is not None}
    if runs is None:
        distinct = set(sizes.values())
        if len(distinct) > 1:
            raise SimulationError(f"inconsistent numbers of runs: {sizes}")
        B = distinct.pop() if distinct else 1
        return B, np.arange(B)
    if isinstance(runs, (bool, np.bool_)):
        raise SimulationError(f"runs must be an int or a sequence of run indices, got {runs!r}")
    if isinstance(runs, (int, np.integer)):
        if runs < 1:
            raise SimulationError(f"runs must be >= 1, got {runs}")
        ids = np.arange(int(runs))
    else:
        ids = np.asarray(runs)
        if ids.ndim != 1 or ids.size == 0 or not np.issubdtype(ids.dtype, np.integer):
            raise SimulationError(f"runs must be a non-empty 1-D sequence of integers, got "
                                  f"{runs!r}")
        if np.any(ids < 0):
            raise SimulationError(f"run indices must be >= 0, got {ids}")
        ids = ids.astype(np.int64)
    for name, b in sizes.items():
        if b != ids.size:
            raise SimulationError(f"{name} gives {b} runs but runs gives {ids.size}")
    return int(ids.size), ids


def _controller(controller):
    if hasattr(controller, "reset") and hasattr(controller, "step"):
        return controller
    if callable(controller):
        made = controller()
        if hasattr(made, "reset") and hasattr(made, "step"):
            return made
        raise SimulationError(f"the controller factory returned {made!r}, which has no "
                              "reset/step")
    raise SimulationError(f"controller must have reset(y0) and step(y, r) or be a factory "
                          f"returning one, got {controller!r}")


@dataclass(frozen=True)
class _Batch:
    """`simulate`'s arguments after `_validate`: checked, converted, and with the batch
    size B, the run indices and the initial states ``(B, 15)`` resolved."""

    reference: Callable | None          # r(t), or None when the reference is constant
    ref_const: np.ndarray | None        # the constant reference (4,) or (B, 4)
    t_final: float
    N: int                              # sample periods: t_final = N T
    T: float
    B: int
    run_ids: np.ndarray
    plist: list[Parameters] | None      # one Parameters per run, or None (one for all)
    nominal: Parameters
    plant: object                       # nominal, or the runs' StackedParameters
    x0: np.ndarray
    seed: int
    substeps: int
    noise: bool
    battery: bool
    record_every: int
    dropouts: Dropouts | None
    dropouts_from_params: bool = False  # built from params.dropout_rate (chunks rebuild it)


def _validate(reference, t_final, params, position, x0, runs, seed, substeps, noise,
              battery, record_every, dropouts) -> _Batch:
    """Check `simulate`'s arguments (not the controller, nor the executor) and resolve the
    batch: raises `SimulationError` naming the first bad argument."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise SimulationError(f"seed must be a non-negative int, got {seed!r}")
    for name, v in (("substeps", substeps), ("record_every", record_every)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise SimulationError(f"{name} must be an int >= 1, got {v!r}")
    for name, v in (("noise", noise), ("battery", battery)):
        if not isinstance(v, (bool, np.bool_)):
            raise SimulationError(f"{name} must be True or False, got {v!r}")
    if dropouts is not None and not isinstance(dropouts, Dropouts):
        raise SimulationError(f"dropouts must be a Dropouts or None, got {dropouts!r}")
    if params is None or isinstance(params, Parameters):
        plist = None
    else:
        plist = list(params)
        if not plist or not all(isinstance(p, Parameters) for p in plist):
            raise SimulationError("params must be a Parameters or a non-empty sequence of them")
    if position is not None and x0 is not None:
        raise SimulationError("give position or x0, not both")
    pos = _as_array(position, "position", 3, None) if position is not None else None
    x0a = _as_array(x0, "x0", nonlinear.N_STATES, None) if x0 is not None else None
    ref_const = None if callable(reference) else _as_array(reference, "reference", 4, None)

    def rows(a):
        return a.shape[0] if a is not None and a.ndim == 2 else None

    B, run_ids = _batch_size(runs, [("params", len(plist) if plist else None),
                                    ("position", rows(pos)), ("x0", rows(x0a)),
                                    ("reference", rows(ref_const))])
    nominal = params if isinstance(params, Parameters) else (plist[0] if plist else
                                                             Parameters())
    plant = StackedParameters(plist) if plist else nominal
    T = float(nominal.T)
    try:
        t_final = float(t_final)
    except (TypeError, ValueError):
        raise SimulationError(f"t_final must be a number, got {t_final!r}") from None
    if not math.isfinite(t_final) or t_final <= 0:
        raise SimulationError(f"t_final must be finite and > 0, got {t_final}")
    N = int(round(t_final / T))
    if N < 1 or abs(N * T - t_final) > 1e-9:
        raise SimulationError(f"t_final = {t_final} s is not a positive multiple of T = {T} s")
    from_params = disturbances.dropouts_of(plant)
    if from_params is not None:
        if dropouts is not None:
            raise SimulationError("Vicon dropouts are given twice: by dropouts= and by the "
                                  "parameter dropout_rate; set one of them")
        dropouts = Dropouts(*from_params)
    if disturbances.active(plant):
        disturbances.delay_of(plant, B)                 # a fractional delay is refused here
    if dropouts is not None and dropouts.rate * T > 1:
        dropouts.mask(0, 0, 1, T)                       # raises with the explanation

    x = np.zeros((B, nonlinear.N_STATES))
    if x0a is not None:
        x[:] = x0a
    elif pos is not None:
        x[:, :3] = pos
    return _Batch(reference if ref_const is None else None, ref_const, t_final, N, T, B,
                  run_ids, plist, nominal, plant, x, int(seed), int(substeps), bool(noise),
                  bool(battery), int(record_every), dropouts, from_params is not None)


def _fan_out(controller, batch: _Batch, executor, chunk_size: int | None) -> SimulationResult:
    """The batch as chunks of `chunk_size` runs, each a local `simulate` call submitted to
    `executor`, joined in run order. Each chunk gets its own controller (a factory is
    passed on, an object deep-copied) and the rows of the reference and initial states."""
    if not callable(getattr(executor, "submit", None)):
        raise SimulationError(f"executor must have submit(fn, arg) returning a future "
                              f"(dask Client, concurrent.futures), got {executor!r}")
    B = batch.B
    if chunk_size is None:
        chunk_size = _default_chunk_size(executor, B)
    if (not isinstance(chunk_size, (int, np.integer)) or isinstance(chunk_size, bool)
            or chunk_size < 1):
        raise SimulationError(f"chunk_size must be an int >= 1, got {chunk_size!r}")
    is_object = hasattr(controller, "reset") and hasattr(controller, "step")
    if not (is_object or callable(controller)):
        _controller(controller)                         # raises the usual message
    ref_const, plist = batch.ref_const, batch.plist
    futures = []
    for lo in range(0, B, int(chunk_size)):
        idx = np.arange(lo, min(B, lo + int(chunk_size)))
        if ref_const is None:
            ref = _RowsOf(batch.reference, idx, B)
        else:
            ref = ref_const[idx] if ref_const.ndim == 2 else ref_const
        kwargs = dict(controller=copy.deepcopy(controller) if is_object else controller,
                      reference=ref, t_final=batch.t_final,
                      params=[plist[i] for i in idx] if plist else batch.nominal,
                      x0=batch.x0[idx], runs=batch.run_ids[idx], seed=batch.seed,
                      substeps=batch.substeps, noise=batch.noise, battery=batch.battery,
                      record_every=batch.record_every,
                      dropouts=None if batch.dropouts_from_params else batch.dropouts)
        futures.append(executor.submit(_simulate_chunk, kwargs))
    parts = [f.result() for f in futures]
    joined = {name: np.concatenate([getattr(r, name) for r in parts])
              for name in ("run", "x", "y", "u", "r")}
    drop = (np.concatenate([r.dropout for r in parts]) if batch.dropouts is not None
            else None)
    return SimulationResult(parts[0].t, joined["run"], joined["x"], joined["y"], joined["u"],
                            joined["r"], batch.seed, batch.substeps, batch.noise,
                            batch.battery, drop)


def _loop(ctrl, batch: _Batch) -> SimulationResult:
    """The sampled-data loop of the module docstring on this process: measure (noise,
    dropouts), step the controller, hold its sticks over one period of compiled RK4."""
    B, N, T, run_ids = batch.B, batch.N, batch.T, batch.run_ids
    reference, ref_const = batch.reference, batch.ref_const
    if ref_const is not None:
        r_const = np.array(np.broadcast_to(ref_const, (B, 4)))
        r_const.setflags(write=False)         # the same array every step: nobody may edit it

    def ref_at(t: float) -> np.ndarray:
        if ref_const is not None:
            return r_const
        value = _as_array(reference(t), f"reference({t:g})", 4, B)
        return np.array(np.broadcast_to(value, (B, 4)))

    # Noise: one generator per run, drawn in chunks into one buffer and scaled there, so
    # that a sample's noise is one contiguous (B, 6) slice (the products are those of
    # sigma times each draw, whichever way they are grouped).
    sigma = np.sqrt(np.broadcast_to(np.asarray(batch.plant.vicon_variance, dtype=float), (B,)))
    gens = [np.random.default_rng(np.random.SeedSequence(batch.seed, spawn_key=(int(i),)))
            for i in run_ids] if batch.noise else []
    drawn = np.empty((B, NOISE_CHUNK, 6)) if batch.noise else None
    scaled = np.empty((NOISE_CHUNK, B, 6)) if batch.noise else None

    def noise_at(k: int) -> np.ndarray:
        j = k % NOISE_CHUNK
        if j == 0:
            for g, buf in zip(gens, drawn):
                g.standard_normal(out=buf)            # the stream of standard_normal((n, 6))
            np.multiply(sigma[:, None, None], drawn, out=scaled.transpose(1, 0, 2))
        return scaled[j]

    drop = (np.stack([batch.dropouts.mask(int(i), batch.seed, N + 1, T) for i in run_ids])
            if batch.dropouts is not None else None)
    if drop is not None:
        # The dropped rows of each sample, found once (not a boolean mask per sample).
        ks, rows = np.nonzero(drop.T)
        dropped = np.split(rows, np.searchsorted(ks, np.arange(1, N + 1)))

    keep = list(range(0, N + 1, batch.record_every))
    if keep[-1] != N:
        keep.append(N)
    K = len(keep)
    out_x = np.empty((B, K, nonlinear.N_STATES))
    out_y, out_u, out_r = np.empty((B, K, 6)), np.empty((B, K, 4)), np.empty((B, K, 4))
    # The compiled integrator's inputs, built once: parameters (19, B), two state buffers
    # used in turn (row 0 start, row 1 end of the sample period), the held sticks.
    P = nonlinear.kernel_parameters(batch.plant, B)
    added = (disturbances.DisturbedPlant(batch.plant, run_ids, batch.seed, T, batch.substeps,
                                         batch.battery)
             if disturbances.active(batch.plant) else None)
    h = T / batch.substeps
    bufs = (np.empty((2, B, nonlinear.N_STATES)), np.empty((2, B, nonlinear.N_STATES)))
    u_hold = np.empty((1, B, 4))
    x = batch.x0.copy()
    slot = 0
    for k in range(N + 1):
        t = k * T
        y = x[:, :6] + noise_at(k) if batch.noise else x[:, :6].copy()
        if drop is not None and dropped[k].size:
            y[dropped[k], 3:] = 0.0
        r = ref_at(t)
        if k == 0:
            ctrl.reset(y)
        u = np.asarray(ctrl.step(y, r), dtype=float)
        if u.shape != (B, 4) or not np.all(np.isfinite(u)):
            raise SimulationError(f"controller returned {u.shape} (finite: "
                                  f"{np.all(np.isfinite(u))}); expected finite ({B}, 4)")
        if slot < K and keep[slot] == k:
            out_x[:, slot], out_y[:, slot], out_u[:, slot], out_r[:, slot] = x, y, u, r
            slot += 1
        if k == N:
            break
        buf = bufs[k % 2]
        if added is None:
            u_hold[0] = u
            nonlinear.rk4_zoh(x, u_hold, P, h, batch.substeps, t, True, batch.battery, out=buf)
        else:
            added.step(x, u, k, t, buf)
        x = buf[1]
        if not np.all(np.isfinite(x)):
            bad = run_ids[~np.all(np.isfinite(x), axis=1)]
            raise SimulationError(f"state became non-finite at t = {t + T:g} s in run(s) "
                                  f"{bad.tolist()}")
    return SimulationResult(np.asarray(keep) * T, run_ids.copy(), out_x, out_y, out_u, out_r,
                            batch.seed, batch.substeps, batch.noise, batch.battery,
                            drop[:, keep] if drop is not None else None)


def _check_sample_time(ctrl, T: float) -> None:
    """The controller (each part of a `MixedBatch`, or the controller a wrapper holds as
    ``.controller``) must run at the plant's sample time, if it states one (``.T``)."""
    parts = ([c for c, _ in ctrl.parts] if isinstance(ctrl, MixedBatch)
             else [ctrl.controller] if hasattr(ctrl, "controller") else [])
    for part in parts:
        _check_sample_time(part, T)
    own = getattr(ctrl, "T", None)
    if own is not None and not math.isclose(float(own), T, rel_tol=1e-12):
        raise SimulationError(f"{type(ctrl).__name__} runs at T = {own} s but the plant "
                              f"samples at params.T = {T} s; build the controller from the "
                              "same Parameters")


def simulate(controller, reference, t_final: float, *,
             params: Parameters | Sequence[Parameters] | None = None,
             position=None, x0=None, runs: int | Sequence[int] | None = None,
             seed: int = 0, substeps: int = 10, noise: bool = True, battery: bool = False,
             record_every: int = 1, dropouts: Dropouts | None = None, executor=None,
             chunk_size: int | None = None) -> SimulationResult:
    """Fly `controller` on the nonlinear plant for `t_final` seconds.

    controller
        An object with ``reset(y0)`` and ``step(y, r) -> sticks`` (`lq_controller.LQController`,
        `pid.PIDController`) or a zero-argument factory returning one. It is reset at
        the first measurement and stepped with batches ``(B, 6)``, ``(B, 4)``. One that
        states its sample time ``.T`` (both do) must run at ``params.T``.
    reference
        ``[x, y, z, psi]`` [m, rad]: a constant ``(4,)`` or ``(B, 4)``, or a callable
        ``r(t) -> (4,) | (B, 4)`` evaluated at each controller instant ``t`` [s].
    t_final
        Duration [s], a positive multiple of ``T`` (within 1e-9 s).
    params
        Plant parameters: one `Parameters` (default ``Parameters()``) or one per run.
        Measurement noise uses each run's ``vicon_variance``.
    position, x0
        Initial position ``(3,)``/``(B, 3)``: hover there (all other states zero; the
        default is the origin). Or a full initial state ``x0`` ``(15,)``/``(B, 15)``; not both.
    runs
        Number of runs B, or the run indices (seed the noise, see the module docstring; a
        repeated index repeats the noise).
        Default: B from the other arguments' leading dimensions (else 1), indices ``0..B-1``.
    seed, substeps, noise, battery
        Base seed; RK4 steps per sample; Vicon noise on/off; battery discharge (eq. 5.1,
        the plant sees ``S_col - offset(t)``).
    record_every
        Keep every n-th instant (memory for long batches).
    dropouts
        A `Dropouts` model: the controller then receives zero orientation during Vicon
        dropouts (Fig. 8.4); `SimulationResult.dropout` marks them. Default: none.
    executor, chunk_size
        Run the batch as chunks of `chunk_size` runs on `executor` (see the module
        docstring; default chunk: the batch divided by the executor's workers). Each chunk
        gets its own controller: a factory is called per chunk, an object is deep-copied,
        so it must work for any batch size. With a process-based executor the controller,
        a callable reference and the parameters must be picklable (dask uses cloudpickle,
        which also takes lambdas). Default: this process, one batch.
    """
    batch = _validate(reference, t_final, params, position, x0, runs, seed, substeps, noise,
                      battery, record_every, dropouts)
    if executor is not None:
        return _fan_out(controller, batch, executor, chunk_size)
    ctrl = _controller(controller)
    _check_sample_time(ctrl, batch.T)
    return _loop(ctrl, batch)
