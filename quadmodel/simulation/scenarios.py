"""Scenarios flown on the nonlinear plant (`quadmodel.simulation.simulate`): the LQ step
simulations of ch. 11.7 and the lambda sweeps of ch. 12.1 (eq. 12.1), and the batching
they share with the flight-test campaign of Appendix A.4 (`quadmodel.studies.campaign`).

Batching: one `simulate` call flies all runs of equal duration (B runs), PID and LQ runs
side by side through `simulate.MixedBatch` (`run_batch`); a run's numbers depend on its run
index, not on which other runs share its batch (`simulate` seeds per run index).

Ch. 11.7: Fig. 11.10 and 11.11 are flown from hover at the origin without noise or battery
(`ch11_simulations`); Table 11.1 and the yaw step are measured on them (`table_11_1`) or on
steps flown one at a time (`isolated_steps`). Step metrics are measured from the position
at the step instant to the new reference value (ch. 11.7.1: "within 2 % of the
reference"), see `step_target`.

Ch. 12.1: the report tuned lambda "by hand" ("the best results occurs with lambda around
1"). `fly_sweep` repeats that as a sweep over lambda, platform paths
(`quadmodel.simulation.platform.random_path`) and controllers in one batch;
`tracking_errors` measures Table 14.4's residuals (platform position minus vehicle
position, *not* minus the compensated reference) and `best_lambda` reads the optimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from quadmodel.control import lq
from quadmodel.control.lq_controller import LQController
from quadmodel.control.pid import PIDController
from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import Parameters, finite_number
from quadmodel.simulation import metrics
from quadmodel.simulation.platform import (Z_REF, TrackingReference, random_path,
                                           tracking_reference)
from quadmodel.simulation.simulate import (INPUT_NAMES, MEASUREMENT_NAMES, REFERENCE_NAMES,
                                           STATE_NAMES, MixedBatch, simulate)

__all__ = ["CONTROLLERS", "AXES", "HOVER", "ScenarioError", "make_controllers",
           "ConstantReference", "FlightRun", "run_batch", "step_target",
           "fig_11_10_reference", "fig_11_11_reference", "StepWindow", "CH11_CASES",
           "ch11_simulations", "table_11_1", "isolated_steps", "pitch_actuation", "LAMBDAS",
           "TRANSIENT", "SWEEP_CONTROLLERS", "ERROR_COLUMNS", "tracking_errors", "SweepRun",
           "fly_sweep", "lambda_sweep", "best_lambda"]

CONTROLLERS = ("PID", "LQ")
AXES = ("x", "y", "z", "psi")
HOVER = (0.0, 0.0, -1.0)


class ScenarioError(QuadmodelError):
    """Tests, controllers, windows, sweeps or data the scenarios cannot use."""


# --- one simulation for several controllers -----------------------------------------------

def make_controllers(params: Parameters | None = None, design: lq.Design | None = None,
                     *, drag: float = 0.0, thrust_gain: float = 1.0
                     ) -> dict[str, Callable[[], object]]:
    """Factories of fresh ``{"PID": PIDController, "LQ": LQController}`` for `params`
    (design: ``lq.design(params)`` unless given; the PID gains are ``params.pid_*``);
    `drag` [N s/m] is the horizontal drag their velocity feed-forward assumes,
    `thrust_gain` the collective-to-thrust gain their collective assumes."""
    p = params or Parameters()
    d = design if design is not None else lq.design(p)
    return {"PID": lambda: PIDController(p, drag=drag, thrust_gain=thrust_gain),
            "LQ": lambda: LQController(p, d, drag=drag, thrust_gain=thrust_gain)}


@dataclass(frozen=True)
class ConstantReference:
    """A constant reference ``[x, y, z, psi]`` as a callable; `run_batch` hands batches of
    them to `simulate` as one array (no call per sample). `value` may be any four numbers;
    it is kept as a tuple of floats."""

    value: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        try:
            value = tuple(float(v) for v in self.value)
        except (TypeError, ValueError):
            raise ScenarioError(f"a constant reference is four numbers [x, y, z, psi], got "
                                f"{self.value!r}") from None
        if len(value) != 4 or not all(math.isfinite(v) for v in value):
            raise ScenarioError(f"a constant reference is four finite numbers [x, y, z, psi], "
                                f"got {self.value!r}")
        object.__setattr__(self, "value", value)

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.value, dtype=float)


@dataclass(frozen=True)
class FlightRun:
    """One simulated flight: samples ``t`` (K,) [s], true states ``x`` (K, 15), Vicon
    measurements ``y`` (K, 6), sticks ``u`` (K, 4), references ``r`` (K, 4)."""

    test: int
    controller: str
    t: np.ndarray = field(repr=False)
    x: np.ndarray = field(repr=False)
    y: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    r: np.ndarray = field(repr=False)

    def position(self, signal: str = "true") -> np.ndarray:
        """``[x, y, z, psi]`` (K, 4): the true state or (``"measured"``) the Vicon samples."""
        if signal == "true":
            return self.x[:, [0, 1, 2, 5]]
        if signal == "measured":
            return self.y[:, [0, 1, 2, 5]]
        raise ScenarioError(f"signal must be 'true' or 'measured', got {signal!r}")

    def to_frame(self) -> pd.DataFrame:
        """Tidy samples: ``t``, the 15 states, ``meas_*``, references and sticks."""
        cols = {"test": self.test, "controller": self.controller, "t": self.t}
        for arr, names in ((self.x, STATE_NAMES), (self.y, MEASUREMENT_NAMES),
                           (self.r, REFERENCE_NAMES), (self.u, INPUT_NAMES)):
            cols.update({n: arr[:, j] for j, n in enumerate(names)})
        return pd.DataFrame(cols)


def run_batch(jobs: Sequence[tuple[str, Callable[[float], np.ndarray], int]], duration: float,
              factories: dict[str, Callable[[], object]], *, params=None, position=HOVER,
              x0=None, seed: int = 0, substeps: int = 4, noise: bool = True,
              battery: bool = True, record_every: int = 1, wrap=None):
    """Simulate ``jobs = [(controller name, reference r(t), run index), ...]`` of one
    `duration` in a single `simulate` call. `wrap` (optional) maps each controller object
    before use (e.g. ``lambda c: StickDeadZone(c, 9.0)``). Returns the `SimulationResult`."""
    names = [j[0] for j in jobs]
    parts = []
    for name in dict.fromkeys(names):
        ctrl = factories[name]()
        parts.append((wrap(ctrl) if wrap else ctrl,
                      [k for k, n in enumerate(names) if n == name]))
    # Runs sharing one reference object (a Monte-Carlo batch) evaluate it once per sample.
    unique = list({id(j[1]): j[1] for j in jobs}.values())
    which = np.array([[id(f) for f in unique].index(id(j[1])) for j in jobs])

    def batch_reference(t):
        return np.stack([f(t) for f in unique])[which]

    # One controller for the whole batch needs no dispatch (its per-sample cost is saved).
    ctrl = parts[0][0] if len(parts) == 1 else MixedBatch(parts)
    if all(isinstance(j[1], ConstantReference) for j in jobs):
        reference = np.array([j[1].value for j in jobs])
    else:
        reference = batch_reference
    return simulate(ctrl, reference, duration, params=params,
                    position=None if x0 is not None else position, x0=x0,
                    runs=[j[2] for j in jobs], seed=seed, substeps=substeps, noise=noise,
                    battery=battery, record_every=record_every)


def step_target(final: str, target: float) -> float | None:
    """The value a step is measured to (`metrics.step_metrics`' ``yfinal``): the new
    reference `target` for ``final="reference"``, or None, the window's last sample, as
    `control.step_info` does with data, for ``final="window"``."""
    if final == "reference":
        return target
    if final == "window":
        return None
    raise ScenarioError(f"final must be 'reference' or 'window', got {final!r}")


# --- ch. 11.7: the LQ steps on the nonlinear model ----------------------------------------

def _steps(t: float, base, changes) -> np.ndarray:
    """Piecewise-constant ``[x, y, z, psi]``: `base`, then each ``(t_k, index, value)``."""
    r = np.array(base, dtype=float)
    for tk, i, v in changes:
        if t >= tk - 1e-9:
            r[i] = v
    return r


def fig_11_10_reference(t: float) -> np.ndarray:
    """Fig. 11.10: from hover at the origin, z to -1 at 0 s, x to 1 at 4 s, y to 1 at 10 s,
    yaw 0."""
    return _steps(t, (0.0, 0.0, 0.0, 0.0), ((0.0, 2, -1.0), (4.0, 0, 1.0), (10.0, 1, 1.0)))


def fig_11_11_reference(t: float) -> np.ndarray:
    """Fig. 11.11: z to -1 at 0 s, yaw to 1 rad at 3 s, x to 1 at 8 s, y to 1 at 12 s."""
    return _steps(t, (0.0, 0.0, 0.0, 0.0),
                  ((0.0, 2, -1.0), (3.0, 3, 1.0), (8.0, 0, 1.0), (12.0, 1, 1.0)))


@dataclass(frozen=True)
class StepWindow:
    """A step of a ch. 11.7 simulation: `axis` (index into ``[x, y, z, psi]``) stepped at
    `t_step` to `target`, evaluated until `t_end`."""

    axis: int
    t_step: float
    t_end: float
    target: float


#: The steps of Fig. 11.10 (yaw 0) and Fig. 11.11 (yaw 1 rad from 3 s); durations and the
#: end of each window are chosen here (the figures are not in the text): each step until the
#: next one, the last one for 6 s.
CH11_CASES = {
    "Fig. 11.10 (yaw 0)": (fig_11_10_reference, 16.0,
                           (StepWindow(2, 0.0, 4.0, -1.0), StepWindow(0, 4.0, 10.0, 1.0),
                            StepWindow(1, 10.0, 16.0, 1.0))),
    "Fig. 11.11 (yaw 1 rad)": (fig_11_11_reference, 18.0,
                               (StepWindow(2, 0.0, 3.0, -1.0), StepWindow(3, 3.0, 8.0, 1.0),
                                StepWindow(0, 8.0, 12.0, 1.0),
                                StepWindow(1, 12.0, 18.0, 1.0))),
}


def ch11_simulations(params: Parameters | None = None, design: lq.Design | None = None, *,
                     noise: bool = False, seed: int = 0, substeps: int = 4,
                     battery: bool = False):
    """The LQ simulations of ch. 11.7 (Fig. 11.10 and 11.11) on the nonlinear plant, from
    hover at the origin, both cases in one batch. Noise and battery are off by default: a
    2 % band of a 1-m step is 2 cm, half the model's Vicon noise sigma, and the report's
    figures show smooth steps. Returns ``{case: FlightRun}`` (test number 11)."""
    p = params or Parameters()
    factories = make_controllers(p, design)
    longest = max(d for _, d, _ in CH11_CASES.values())
    jobs = [("LQ", ref, k) for k, (ref, _, _) in enumerate(CH11_CASES.values())]
    res = run_batch(jobs, longest, factories, params=p, position=(0.0, 0.0, 0.0), seed=seed,
                    substeps=substeps, noise=noise, battery=battery)
    out = {}
    for k, (case, (_, duration, _)) in enumerate(CH11_CASES.items()):
        keep = res.t <= duration + 1e-9
        out[case] = FlightRun(11, "LQ", res.t[keep], res.x[k][keep], res.y[k][keep],
                            res.u[k][keep], res.r[k][keep])
    return out


def table_11_1(simulations: dict | None = None, final: str = "reference", **kwargs
               ) -> pd.DataFrame:
    """Table 11.1 and the yaw step of ch. 11.7.2: rise time [s], overshoot [%], 2 % settling
    time [s] of every step of Fig. 11.10 and 11.11 (from `ch11_simulations`, run with
    `kwargs` if not given), measured from the value at the step instant to the reference
    (``final="reference"``, ch. 11.7.1: "within 2 % of the reference") or to the window's
    last sample (``final="window"``).
    One row per (case, axis); the report's Table 11.1 is the yaw-0 case, x, y, z."""
    sims = simulations if simulations is not None else ch11_simulations(**kwargs)
    rows = []
    for case, (_, _, windows) in CH11_CASES.items():
        run = sims[case]
        pos = run.position("true")
        for w in windows:
            k = int(np.searchsorted(run.t, w.t_step - 1e-9))
            m = metrics.step_metrics(run.t, pos[:, w.axis], t_step=w.t_step, t_end=w.t_end,
                                     y0=pos[k, w.axis], yfinal=step_target(final, w.target))
            rows.append(dict(case=case, axis=AXES[w.axis], t_step=w.t_step,
                             rise_time=m.rise_time, overshoot=m.overshoot,
                             settling_time=m.settling_time, settled=m.settled))
    return pd.DataFrame(rows)


def isolated_steps(params: Parameters | None = None, design: lq.Design | None = None, *,
                   duration: float = 20.0, substeps: int = 4) -> pd.DataFrame:
    """Table 11.1 and the ch. 11.7.2 yaw step on steps flown one at a time: from hover at
    (0, 0, -1) m, yaw 0, the LQ loop gets a 1-m step in x, in y, in z (upwards, to -2 m) or
    a 1-rad yaw step at t = 0, each in its own run of `duration` s (one batch, no noise, no
    battery). Metrics are measured to the reference (ch. 11.7.1: "within 2 % of the
    reference"); a long window lets the integrators' slow tail settle, which the figure
    runs' next step would cut off (`table_11_1`). One row per axis."""
    p = params or Parameters()
    factories = make_controllers(p, design)
    steps = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, HOVER[2] - 1.0), "psi": (3, 1.0)}
    refs = []
    for axis, (i, value) in steps.items():
        r = np.array([*HOVER, 0.0])
        r[i] = value
        refs.append(ConstantReference(r))
    jobs = [("LQ", ref, k) for k, ref in enumerate(refs)]
    res = run_batch(jobs, duration, factories, params=p, position=HOVER, substeps=substeps,
                    noise=False, battery=False)
    rows = []
    for k, (axis, (i, value)) in enumerate(steps.items()):
        y = res.x[k, :, i if i < 3 else 5]
        m = metrics.step_metrics(res.t, y, t_step=0.0, y0=y[0], yfinal=value)
        rows.append(dict(axis=axis, rise_time=m.rise_time, overshoot=m.overshoot,
                         settling_time=m.settling_time, settled=m.settled))
    return pd.DataFrame(rows)


def pitch_actuation(simulations: dict) -> tuple[float, float]:
    """Extremes of the pitch angle [rad] during the x step of Fig. 11.10 (4-10 s): the
    accelerating (min) and decelerating (max) pitch, printed in ch. 11.7.1 as -0.15, 0.1."""
    run = simulations["Fig. 11.10 (yaw 0)"]
    sel = (run.t >= 4.0) & (run.t <= 10.0)
    theta = run.x[sel, 4]
    return float(theta.min()), float(theta.max())


# --- ch. 12.1: the lambda sweep (eq. 12.1) and Table 14.4's residuals ---------------------

#: The sweep's default grid of lambda [s] and settling time left out of the errors [s].
LAMBDAS = tuple(np.round(np.arange(0.0, 2.01, 0.25), 2))
TRANSIENT = 10.0
#: The sweep's controllers, in run order (LQ first, as in notebook 12).
SWEEP_CONTROLLERS = ("LQ", "PID")
ERROR_COLUMNS = ("mean_abs_rx", "mean_abs_ry", "max_abs_rx", "max_abs_ry", "mean_distance",
                 "max_distance", "rms_distance")


def tracking_errors(result, reference: TrackingReference, *, transient: float = TRANSIENT,
                    signal: str = "true") -> pd.DataFrame:
    """Table 14.4's residuals of a simulated tracking flight, one row per run.

    ``r_x = x_o - x``, ``r_y = y_o - y``: the *platform* position minus the vehicle position
    (Table 14.4's caption), not the compensated reference. Columns: ``run``, ``lam`` [s],
    ``seed`` (the platform path's), mean and max ``|r_x|``, ``|r_y|`` and of the horizontal
    distance ``sqrt(r_x^2 + r_y^2)`` [m], its RMS [m], over ``t >= transient`` [s]
    (`metrics.error_stats`). `signal`: ``"true"`` uses the simulated vehicle's true
    position, ``"measured"`` the simulated Vicon measurement. `result` is a
    `quadmodel.simulation.simulate.SimulationResult` flown with `reference`.
    """
    if signal not in ("true", "measured"):
        raise ScenarioError(f"signal must be 'true' or 'measured', got {signal!r}")
    transient = finite_number(transient, "transient", ScenarioError, nonnegative=True)
    B = result.x.shape[0]
    if B != reference.n_runs:
        raise ScenarioError(f"the result has {B} runs but the reference {reference.n_runs}: "
                            "give the reference the simulation was flown with")
    t = np.asarray(result.t, dtype=float)
    if t[-1] > reference.duration + 1e-9:
        raise ScenarioError(f"the result lasts {t[-1]:g} s, beyond the platform path "
                            f"({reference.duration:g} s)")
    if not transient < t[-1]:
        raise ScenarioError(f"transient = {transient} s leaves no samples of a "
                            f"{t[-1]:g}-s flight")
    k = np.round(t / reference.T).astype(int)
    pos = result.x if signal == "true" else result.y
    rows = []
    for i in range(B):
        r = reference.samples[reference.path_index[i], :2][:, k] - pos[i, :, :2].T
        ex = metrics.error_stats(t, r[0], t_start=transient)
        ey = metrics.error_stats(t, r[1], t_start=transient)
        ed = metrics.error_stats(t, np.hypot(r[0], r[1]), t_start=transient)
        q = reference.paths[i]
        rows.append({"run": int(result.run[i]), "lam": float(reference.lam[i]),
                     "seed": q.seed, "mean_abs_rx": ex.mean_abs, "mean_abs_ry": ey.mean_abs,
                     "max_abs_rx": ex.max_abs, "max_abs_ry": ey.max_abs,
                     "mean_distance": ed.mean_abs, "max_distance": ed.max_abs,
                     "rms_distance": ed.rms})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class SweepRun:
    """A flown lambda sweep: the error `table` (`tracking_errors` plus a ``controller``
    column), the `simulate` `result` and the `reference` it flew; row ``i`` of `table` is
    run ``i`` of both."""

    table: pd.DataFrame
    result: object
    reference: TrackingReference

    def run(self, controller: str, lam: float, seed: int) -> int:
        """The batch row of (controller, lambda, seed)."""
        t = self.table
        hit = np.flatnonzero((t["controller"] == controller) & np.isclose(t["lam"], lam)
                             & (t["seed"] == seed))
        if hit.size != 1:
            raise ScenarioError(f"no single run for controller={controller!r}, lam={lam}, "
                                f"seed={seed} in this sweep")
        return int(hit[0])


def fly_sweep(lams: Sequence[float] = LAMBDAS, seeds: Sequence[int] = (0, 1, 2),
              controllers: Sequence[str] = SWEEP_CONTROLLERS, *, duration: float = 60.0,
              transient: float = TRANSIENT, params=None, design=None,
              noise: bool = False, substeps: int = 2, sim_seed: int = 0,
              path_kwargs: dict | None = None) -> SweepRun:
    """The hand tuning of ch. 12.1 as a sweep, keeping the simulation (see `lambda_sweep`)."""
    try:
        lam_a = np.array(lams, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"lams must be numbers, got {lams!r}") from None
    if lam_a.ndim != 1 or lam_a.size == 0 or not np.all(np.isfinite(lam_a)):
        raise ScenarioError(f"lams must be a non-empty 1-D sequence of finite numbers, got "
                            f"{lams!r}")
    seeds = list(seeds)
    names = [controllers] if isinstance(controllers, str) else list(controllers)
    if not seeds or not names:
        raise ScenarioError("seeds and controllers must be non-empty")
    if len(set(names)) != len(names):
        raise ScenarioError(f"controllers must be distinct, got {names}")
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise ScenarioError(f"controller must be one of {CONTROLLERS}, got {unknown[0]!r}")
    params = params or Parameters()
    factories = make_controllers(params, design)
    ctrls = [factories[n]() for n in names]
    paths = [random_path(duration, s, params.T, **(path_kwargs or {})) for s in seeds]
    # Run order: controller-major, then seed, then lambda.
    n = lam_a.size * len(seeds)
    run_paths = [paths[j] for j in np.repeat(np.arange(len(seeds)), lam_a.size)] * len(names)
    run_lams = np.tile(lam_a, len(seeds) * len(names))
    ref = tracking_reference(run_paths, run_lams, Z_REF, 0.0)
    if len(names) == 1:
        ctrl = ctrls[0]
    else:
        ctrl = MixedBatch([(c, range(i * n, (i + 1) * n)) for i, c in enumerate(ctrls)])
    B = n * len(names)
    start = np.tile([paths[0].center[0], paths[0].center[1], Z_REF], (B, 1))
    res = simulate(ctrl, ref, duration, params=params, position=start, seed=sim_seed,
                   substeps=substeps, noise=noise)
    table = tracking_errors(res, ref, transient=transient)
    table.insert(0, "controller", np.repeat(names, n))
    return SweepRun(table, res, ref)


def lambda_sweep(lams: Sequence[float] = LAMBDAS, seeds: Sequence[int] = (0, 1, 2),
                 controllers: Sequence[str] = SWEEP_CONTROLLERS, **kwargs) -> pd.DataFrame:
    """The hand tuning of ch. 12.1 as a sweep: tracking errors against lambda.

    For every controller (``"LQ"``: `lq_controller.LQController` with `design`, default
    ``lq.design(params)``; ``"PID"``: `pid.PIDController` of `params`), every
    lambda of `lams` [s] and every platform seed of `seeds` (`random_path` of `duration`
    s, default 60, with `path_kwargs`), the vehicle starts in hover at ``(0, 0, -1)`` above
    the platform and tracks eq. 12.1's reference at ``z = -1``, yaw 0. All runs are one
    `simulate` call (the controllers side by side through `simulate.MixedBatch`). Returns
    the tidy table of `tracking_errors` (after `transient` s, default 10) with a
    ``controller`` column, one row per (controller, lambda, seed); `best_lambda` reads it.

    `noise` is off by default: with the ch. 5.2 variance (0.002 m^2, sigma 4.5 cm) the
    simulated LQ loop saturates its sticks even in hover, which would swamp the lag that
    eq. 12.1 removes. `substeps` (RK4 steps per 10-ms sample, default 2): the errors agree
    with 10 substeps to 1 mm (notebook 12). Other keywords: those of `fly_sweep`.
    """
    return fly_sweep(lams, seeds, controllers, **kwargs).table


def best_lambda(sweep: pd.DataFrame, metric: str = "mean_distance") -> pd.DataFrame:
    """Per controller: the lambda [s] minimising the seed-average of `metric` on the sweep's
    grid (``lam_grid``), a refinement by the parabola through it and its two neighbours
    (``lam_parabola``; NaN at the grid's ends), and the metric at the optimum, at lambda = 0
    and at lambda = 1 (the report's choice, ch. 12.1), if on the grid."""
    if metric not in ERROR_COLUMNS:
        raise ScenarioError(f"metric must be one of {ERROR_COLUMNS}, got {metric!r}")
    missing = {"controller", "lam", metric} - set(sweep.columns)
    if missing:
        raise ScenarioError(f"sweep lacks column(s) {sorted(missing)}: pass lambda_sweep's "
                            "table")
    rows = []
    for name, g in sweep.groupby("controller", sort=False):
        m = g.groupby("lam")[metric].mean()
        lam, val = m.index.to_numpy(float), m.to_numpy(float)
        i = int(np.argmin(val))
        refined = math.nan
        if 0 < i < lam.size - 1:
            c2, c1, _ = np.polyfit(lam[i - 1:i + 2], val[i - 1:i + 2], 2)
            if c2 > 0:
                refined = float(-c1 / (2 * c2))
        rows.append({"controller": name, "metric": metric, "lam_grid": float(lam[i]),
                     "lam_parabola": refined, "at_optimum": float(val[i]),
                     "at_lam_0": float(m.get(0.0, math.nan)),
                     "at_lam_1": float(m.get(1.0, math.nan)), "seeds": int(g["seed"].nunique())})
    return pd.DataFrame(rows)
