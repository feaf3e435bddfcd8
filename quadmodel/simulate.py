"""Closed-loop, sampled-data simulation of the nonlinear plant with a runtime controller.

The loop is the real vehicle's (ch. 1.3, ch. 11.7): every ``T = p.T`` (0.01 s) the
controller receives a Vicon measurement (positions and Euler angles, with the Gaussian noise
of ch. 5.2 when ``noise=True``) and the reference, and returns the four sticks
``[S_phi, S_theta, S_col, S_psi]``; they are held (ZOH) while the nonlinear plant
(`quadmodel.nonlinear.rhs` with the stick collective, optionally the battery of eq. 5.1) is
integrated by `quadmodel.nonlinear.open_loop` (classical RK4 at ``T / substeps``).

Batches: B independent runs are simulated together (vectorised over a leading run axis).
Run ``i`` of a call is identified by its run index ``runs[i]``; its measurement noise comes
from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(run,)))`` — the ``run``-th
child of ``SeedSequence(seed).spawn(...)`` — so a run's result depends on ``(seed, run)``
only, not on which batch it was computed in (tested: one batch of 4 equals 1 + 3).

Per-run plant parameters: `params` is one `Parameters` or a sequence of B of them (e.g.
different masses); the controller is one object for the whole batch (typically designed for
the nominal parameters: model mismatch is then what the batch explores).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from quadmodel import linear, nonlinear
from quadmodel.parameters import Parameters

STATE_NAMES = linear.STATE_NAMES
MEASUREMENT_NAMES = tuple(f"meas_{n}" for n in linear.OUTPUT_NAMES)
REFERENCE_NAMES = ("x_ref", "y_ref", "z_ref", "psi_ref")
INPUT_NAMES = ("S_phi", "S_theta", "S_col", "S_psi")
#: Samples of the measurement noise drawn per generator call (any value gives the same
#: stream; it only bounds the memory of the pre-drawn noise).
NOISE_CHUNK = 256


class SimulationError(nonlinear.SimulationError):
    """Arguments a closed-loop simulation cannot use (shapes, values, controllers)."""


class _StackedParameters:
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
        return pd.DataFrame(cols)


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
        if np.any(ids < 0) or np.unique(ids).size != ids.size:
            raise SimulationError(f"run indices must be distinct and >= 0, got {ids}")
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


def simulate(controller, reference, t_final: float, *,
             params: Parameters | Sequence[Parameters] | None = None,
             position=None, x0=None, runs: int | Sequence[int] | None = None,
             seed: int = 0, substeps: int = 10, noise: bool = True, battery: bool = False,
             record_every: int = 1) -> SimulationResult:
    """Fly `controller` on the nonlinear plant for `t_final` seconds.

    controller
        An object with ``reset(y0)`` and ``step(y, r) -> sticks`` (`controllers.LQController`,
        `controllers.PIDController`) or a zero-argument factory returning one. It is reset at
        the first measurement and stepped with batches ``(B, 6)``, ``(B, 4)``.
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
        Number of runs B, or the run indices (seeds the noise, see the module docstring).
        Default: B from the other arguments' leading dimensions (else 1), indices ``0..B-1``.
    seed, substeps, noise, battery
        Base seed; RK4 steps per sample; Vicon noise on/off; battery discharge (eq. 5.1,
        the plant sees ``S_col - offset(t)``).
    record_every
        Keep every n-th instant (memory for long batches).
    """
    # --- validate ----------------------------------------------------------------------
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise SimulationError(f"seed must be a non-negative int, got {seed!r}")
    for name, v in (("substeps", substeps), ("record_every", record_every)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise SimulationError(f"{name} must be an int >= 1, got {v!r}")
    for name, v in (("noise", noise), ("battery", battery)):
        if not isinstance(v, (bool, np.bool_)):
            raise SimulationError(f"{name} must be True or False, got {v!r}")
    if params is None:
        plist = None
    elif isinstance(params, Parameters):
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
    plant = _StackedParameters(plist) if plist else nominal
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

    def ref_at(t: float) -> np.ndarray:
        value = reference(t) if ref_const is None else ref_const
        if ref_const is None:
            value = _as_array(value, f"reference({t:g})", 4, B)
        return np.array(np.broadcast_to(value, (B, 4)))

    x = np.zeros((B, nonlinear.N_STATES))
    if x0a is not None:
        x[:] = x0a
    elif pos is not None:
        x[:, :3] = pos
    ctrl = _controller(controller)

    # --- noise: one generator per run, drawn in chunks ---------------------------------
    sigma = np.sqrt(np.broadcast_to(np.asarray(plant.vicon_variance, dtype=float), (B,)))
    gens = [np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(i),)))
            for i in run_ids]
    chunk = np.zeros((B, 0, 6))

    def noise_at(k: int) -> np.ndarray:
        nonlocal chunk
        if not noise:
            return np.zeros((B, 6))
        j = k % NOISE_CHUNK
        if j == 0:
            chunk = np.stack([g.standard_normal((NOISE_CHUNK, 6)) for g in gens])
        return sigma[:, None] * chunk[:, j]

    # --- loop --------------------------------------------------------------------------
    keep = list(range(0, N + 1, record_every))
    if keep[-1] != N:
        keep.append(N)
    K = len(keep)
    out_x = np.empty((B, K, nonlinear.N_STATES))
    out_y, out_u, out_r = np.empty((B, K, 6)), np.empty((B, K, 4)), np.empty((B, K, 4))
    slot = 0
    for k in range(N + 1):
        t = k * T
        y = x[:, :6] + noise_at(k)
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
        x = nonlinear.open_loop(x, u[None], plant, "S_col", substeps, t, battery)[1]
        if not np.all(np.isfinite(x)):
            bad = run_ids[~np.all(np.isfinite(x), axis=1)]
            raise SimulationError(f"state became non-finite at t = {t + T:g} s in run(s) "
                                  f"{bad.tolist()}")
    return SimulationResult(np.asarray(keep) * T, run_ids.copy(), out_x, out_y, out_u, out_r,
                            int(seed), int(substeps), bool(noise), bool(battery))
