"""The plant additions fitted to Table 14.1 alone: disturbance intensities, correlation times
and the stick-to-thrust delay, by the simulated method of moments over seeded hovers.

What is fitted, and what is not
-------------------------------
The moments are the 12 cells of Table 14.1 (Test 1: hover at ``(0, 0, -1)``, whole test,
mean and max ``|r - p|`` in x, y, z, PID and LQ; ``data/flight_tables.csv``). Both
controllers fly one vehicle, so one parameter set explains both columns:

* ``dist_sigma_x, dist_sigma_y, dist_sigma_z`` [N] (earth-frame force intensities);
* ``dist_tau_x, dist_tau_y, dist_tau_z`` [s] (correlation times);
* ``delay_samples`` (one for all axes, on the grid `DELAY_GRID`).

What Table 14.1 identifies (measured with common random numbers (CRN), truth
sigma = (0.03, 0.045, 0.05) N, tau = (1, 1, 0.5) s, delay 6, on the runs of seeds 0, 1;
``tests/test_calibrate.py``): per axis essentially **one intensity-like number**, the
closed-loop hover level, and only weakly how it splits between sigma and tau; the delay
not at all. Along tau (sigma refitted, delay at the truth) the cost of x stays at
0.0015-0.0023 for tau = 0.125-0.5 s, where two 2-seed means of the *same* parameters already
differ by 0.035 (y: 0.006-0.009 against 0.011; z, better: 0.017-0.05 against 0.006): a
ridge on which a short tau is traded for a larger sigma (sigma x 1.86 times the truth at tau
/ 8, but nearly constant for tau above the truth, where the loop sees a quasi-static force).
The delay trades against tau and sigma: delay 0 with (sigma, tau)_x = (0.042 N, 0.25 s)
meets the delay-6 target's x cells within 1.6 % with CRN. Fitted to the hovers of seeds
7, 8 (as a flight: not the fit's runs) the estimate lands at tau_x = 4 s and tau_y = 0.25 s
(truth 1 s) with every cell within 11 %, and the profile keeps delays 0 and 6. So the estimates are points on
the ridge, and the intervals (step 4) are its extent: tau and the delay span much of the
grid; an intensity is known to tens of per cent; the 12 cells are met whichever ridge point.

Fixed, with the reason: ``dist_sigma_phi = dist_sigma_theta = 0`` (a roll or pitch torque
is, in hover position data, nearly indistinguishable from a y or x force: one would only
trade against the other); ``dist_sigma_psi = 0`` (Table 14.1 has no yaw column);
``motor_tau = 0`` (confounded with the delay through the one PID/LQ ratio per axis);
``drag_lin = drag_quad = 0`` (at hover speeds of a few cm/s drag is invisible in these
moments); ``dropout_rate = 0`` (no rate is printed). Vicon noise: ch. 1.3's precision
(`campaign.FLIGHT_VICON_VARIANCE`), as the campaign flies.

The estimator
-------------
1. *Response surface* (simulated): hovers of Test 1's length (450 s, ch. 14.1; battery from
   full, every 5th sample recorded, as `campaign.run_campaign` flies Test 1) at the unit
   intensity `SIGMA_UNIT` on x, y and z together, over the correlation-time grid `TAU_GRID`
   and the delays `DELAY_GRID`, plus the *floor* (no disturbance) per delay; both
   controllers and the seeds `SEEDS`. Every grid point flies the same runs `run_ids`
   (CRN; the grid points of one delay in one batch, `fly_hovers_many`). Per axis the
   statistics are averaged over the seeds.
2. *Grid fit*: at every (delay, tau) and per axis, the intensity (scipy least_squares on
   the 4 log residuals ``log(sim / flown)`` of the axis) with
   ``sim = sqrt(floor^2 + (sigma / SIGMA_UNIT)^2 (unit^2 - floor^2))``: the disturbance's
   response scales with sigma (exact in x, y with CRN, 0.5 %) and adds in variance to the
   floor's. Not a pure scale: in z the PID floor (the battery's slow altitude drift, 8 mm
   mean, 23 mm max) would make a pure scaling err by 30 %; with the floor the means are met
   within 2.5 %, the maxima within 6-14 % (a maximum does not add in quadrature). The best
   tau per axis and delay, then the delay of the smallest total cost.
3. *Refinement* on the full simulator (`refine`): Gauss-Newton per axis on
   ``(log sigma, log tau)`` from the grid fit, the delay fixed, on the runs `run_ids` (so
   with a synthetic target made on those runs the residuals vanish at the truth, a fixed
   point whatever the Jacobian's error). A block-diagonal Jacobian from two forward-
   difference flights (`H_LOG`), a trust region `MAX_STEP`, and an axis whose cost rose goes
   back half way to its best point (the ridge makes full steps overshoot). Stops when every
   step is below `XTOL` or after `MAX_ITER` iterations; the reported cells are its final
   flight. With CRN and the delay given it recovers the truth to 1e-4 (tested: < `XTOL`).
4. *Intervals* (`profile`): a profile over the grid. The variance of one flight about the
   mean of the seeds, ``s2 = sd^2 (1 + 1/n)`` (sd: the log spread over the seeds at the
   estimate, pooled over the axis's 4 cells), scales the grid costs to
   ``chi2 = cost / s2``; for each axis's (delay, tau) the other axes take their best tau at
   that delay. Every grid point within `CHI2_95` (chi-square, 1 dof, 95 %) of the minimum is
   consistent with the flight: the tau and delay intervals are the range of those grid
   points (to the grid's resolution), the intensity's the union of their best intensities
   widened by its own profile, ``exp(+-sqrt((CHI2_95 - dchi2) s2 / 4))``. The intervals
   always contain the estimate.

Deterministic: every simulation is seeded. About 50 s on 2 cores (4 batches of 64 hovers
for the surface, three of 8 per refinement iteration); progress on stderr.
``make calibrate`` writes `CALIBRATED`; `load_calibrated` reads it back as `Parameters`.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import least_squares
from scipy.stats import chi2

from quadmodel import published
from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import metrics
from quadmodel.simulation.scenarios import CONTROLLERS, make_controllers, run_batch
from quadmodel.studies.campaign import FLIGHT_VICON_VARIANCE, flight_tests

__all__ = ["CALIBRATED", "AXES", "FITTED", "SIGMA_UNIT", "TAU_GRID", "DELAY_GRID", "SEEDS",
           "SEED", "CHI2_95", "H_LOG", "XTOL", "MAX_STEP", "MAX_ITER",
           "CalibrationError", "Fit", "targets", "hover_errors", "hover_statistics", "run_ids",
           "fly_hovers", "fly_hovers_many", "fit_intensity",
           "response_surface", "fit_surface", "refine", "profile", "fit", "write",
           "load_fit", "load_calibrated", "calibrated_cells", "hover_cells",
           "printed_design_parameters", "common_design"]

#: The computed parameter set (regenerated by ``make calibrate``).
CALIBRATED = published.DATA / "calibrated" / "table_14_1_fit.toml"
AXES = ("x", "y", "z")
#: The fitted fields, in the order of the output file.
FITTED = ("dist_sigma_x", "dist_sigma_y", "dist_sigma_z", "dist_tau_x", "dist_tau_y",
          "dist_tau_z", "delay_samples")
#: Intensity of the response surface [N] (near the fitted values: the scaling is short).
SIGMA_UNIT = 0.02
#: Correlation times of the surface [s]: geometric, 0.125-8 s.
TAU_GRID = tuple(2.0 ** k for k in range(-3, 4))
#: Candidate delays [samples of T = 10 ms]: 0-120 ms.
DELAY_GRID = (0, 4, 8, 12)
#: Seeds of the hovers (`simulate`'s seed; each gives every run new noise and disturbance).
SEEDS = (0, 1, 2, 3)
#: The `simulate` seed of the calibration's runs (the run index varies within a batch).
SEED = 11
#: Refinement (step 3): forward-difference step, convergence threshold and the largest
#: step, all in log units, and the iteration cap.
H_LOG = 0.02
XTOL = 0.01
MAX_STEP = 0.5
MAX_ITER = 10
#: The 95 % point of chi-square with one degree of freedom: the profile's threshold.
CHI2_95 = float(chi2.ppf(0.95, 1))
_FIRST_RUN = 1000                       # run indices of the calibration: 1000 + ...


class CalibrationError(QuadmodelError):
    """A calibration input or file that cannot be used (a missing cell, a malformed file)."""


def _say(message: str, progress: bool) -> None:
    if progress:
        sys.stderr.write(f"calibrate: {message}\n")
        sys.stderr.flush()


def targets() -> pd.DataFrame:
    """The 12 calibration cells of Table 14.1 (``data/flight_tables.csv``): controller,
    axis, metric (``mean_abs`` / ``max_abs``), flown [m]."""
    rows = [dict(controller=c, axis=a, metric=m, flown=published.flight_value("14.1", c, a, m))
            for c in CONTROLLERS for a in AXES for m in ("mean_abs", "max_abs")]
    return pd.DataFrame(rows)


def hover_errors(plants: list[Parameters], run_ids: list[int], controllers: list[str],
                 *, seed: int = SEED, base: Parameters | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Fly Test 1 (450 s hover at (0, 0, -1), battery from full, ch. 1.3 Vicon noise, every
    5th sample recorded) once per ``(plant, run index, controller)`` in one batch, with the
    controllers designed for `base` (default: the first plant without its additions,
    `printed_design_parameters`): the recorded times [s] ``(n,)`` and the true position
    errors ``r - p`` [m] ``(runs, n, 3)`` (x, y, z)."""
    base = base or printed_design_parameters(plants[0])
    test = flight_tests()[1]
    plist = [q.replace(vicon_variance=FLIGHT_VICON_VARIANCE) for q in plants]
    jobs = [(c, test.reference, int(r)) for c, r in zip(controllers, run_ids)]
    res = run_batch(jobs, test.duration, make_controllers(base), params=plist, seed=seed,
                    record_every=5)
    return res.t, np.stack([res.r[b][:, :3] - res.x[b][:, :3] for b in range(len(jobs))])


def hover_statistics(plants: list[Parameters], run_ids: list[int], controllers: list[str],
                     *, seed: int = SEED, base: Parameters | None = None) -> pd.DataFrame:
    """The `hover_errors` flights' statistics, one row per run and axis: ``run``,
    ``controller``, ``axis``, ``mean_abs``, ``max_abs`` of the true position error [m] (as
    `campaign.table_14_1`)."""
    t, errors = hover_errors(plants, run_ids, controllers, seed=seed, base=base)
    rows = []
    for err, c, r in zip(errors, controllers, run_ids):
        for j, a in enumerate(AXES):
            s = metrics.error_stats(t, err[:, j])
            rows.append(dict(run=int(r), controller=c, axis=a, mean_abs=s.mean_abs,
                             max_abs=s.max_abs))
    return pd.DataFrame(rows)


def printed_design_parameters(p: Parameters) -> Parameters:
    """`p` without its plant additions (every field the additions use at its default): what
    the printed PID and LQ designs are designed for, whatever disturbs the plant."""
    defaults = Parameters()
    fields = [f for f in Parameters.__dataclass_fields__
              if f.startswith(("dist_", "drag_", "dropout_")) or f in ("delay_samples",
                                                                        "motor_tau",
                                                                        "thrust_gain")]
    return p.replace(**{f: getattr(defaults, f) for f in fields})


def common_design(plants: list[Parameters]) -> Parameters:
    """The `printed_design_parameters` that all of `plants` share: one batch flies one
    set of controllers, so plants flown together may differ in their additions only."""
    if not plants:
        raise CalibrationError("a batch of plants needs at least one plant")
    design = printed_design_parameters(plants[0])
    if any(printed_design_parameters(q) != design for q in plants[1:]):
        raise CalibrationError("the plants of one batch must differ in their plant additions "
                               "only (one printed design flies them all); fly the others "
                               "apart")
    return design


def _plant(sigmas, taus, delay: int, base: Parameters | None = None) -> Parameters:
    base = base or Parameters()
    return base.replace(**{f"dist_sigma_{a}": float(s) for a, s in zip(AXES, sigmas)},
                        **{f"dist_tau_{a}": float(t) for a, t in zip(AXES, taus)},
                        delay_samples=float(delay))


def _long(stats: pd.DataFrame) -> pd.DataFrame:
    return stats.melt(id_vars=[c for c in stats.columns if c not in ("mean_abs", "max_abs")],
                      value_vars=["mean_abs", "max_abs"], var_name="metric",
                      value_name="value")


def run_ids(seeds=SEEDS) -> list[int]:
    """The run indices of the calibration's hovers, one per ``(seed, controller)`` (seed-
    major): the same for every plant the fit flies (common random numbers)."""
    return [_FIRST_RUN + 10 * int(s) + CONTROLLERS.index(c) for s in seeds for c in CONTROLLERS]


def fly_hovers(plant: Parameters, seeds) -> pd.DataFrame:
    """The Table 14.1 statistics of plant `plant` on the calibration's runs of `seeds`
    (`run_ids`), long form: controller, axis, metric (``mean_abs`` / ``max_abs``), value
    [m], seed."""
    return fly_hovers_many([plant], seeds)[0]


def fly_hovers_many(plants: list[Parameters], seeds) -> list[pd.DataFrame]:
    """`fly_hovers` of each of `plants`, all in one batch: every plant flies the same runs
    (common random numbers; a run's numbers do not depend on its batch, so each frame is
    the one `fly_hovers` gives). The plants must share their printed design
    (`printed_design_parameters`): one batch has one set of controllers."""
    design = common_design(plants)
    ids, controllers = run_ids(seeds), [c for _ in seeds for c in CONTROLLERS]
    stats = hover_statistics([q for q in plants for _ in ids], ids * len(plants),
                             controllers * len(plants), base=design)
    rows = len(ids) * len(AXES)
    out = []
    for k in range(len(plants)):
        one = stats.iloc[k * rows:(k + 1) * rows].drop(columns="run").reset_index(drop=True)
        one["seed"] = np.repeat([s for s in seeds for _ in CONTROLLERS], len(AXES))
        out.append(_long(one))
    return out


def response_surface(taus=TAU_GRID, delays=DELAY_GRID, seeds=SEEDS, *,
                     progress: bool = True) -> pd.DataFrame:
    """Step 1 of the estimator (module docstring): the Test 1 statistics at intensity
    `SIGMA_UNIT` on x, y, z for every (delay, tau, seed, controller), and without
    disturbance (the floor, ``tau = 0``), every grid point on the same runs `run_ids`
    (common random numbers: one batch per delay, `fly_hovers_many`). Long format: delay,
    tau, seed, controller, axis, metric, value [m]."""
    out = []
    for d in delays:
        start = time.perf_counter()
        # The floor (tau 0): no disturbance (Vicon noise, and in z the battery's drift under
        # PID).
        plants = [*(_plant([SIGMA_UNIT] * 3, [t] * 3, d) for t in taus),
                  _plant([0.0] * 3, [1.0] * 3, d)]
        flights = fly_hovers_many(plants, seeds)
        out += [f.assign(tau=t, delay=d) for f, t in zip(flights, (*taus, 0.0))]
        _say(f"surface: delay {d} samples, {(len(taus) + 1) * len(seeds) * len(CONTROLLERS)} "
             f"hovers of 450 s in {time.perf_counter() - start:.1f} s", progress)
    return pd.concat(out, ignore_index=True)


def _surface_means(surface: pd.DataFrame) -> pd.DataFrame:
    return surface.groupby(["delay", "axis", "controller", "metric", "tau"])["value"].mean()


def fit_intensity(floor: np.ndarray, unit: np.ndarray, flown: np.ndarray
                  ) -> tuple[float, float]:
    """Step 2's law for one axis (module docstring): the intensity sigma [N] whose
    statistics ``sqrt(floor^2 + (sigma / SIGMA_UNIT)^2 (unit^2 - floor^2))`` best meet the
    `flown` cells in log least squares, given the same cells without disturbance (`floor`)
    and at `SIGMA_UNIT` (`unit`); returns ``(sigma, cost)``, the cost the sum of squared
    log residuals."""
    target = np.log(np.asarray(flown, dtype=float))
    f2 = np.asarray(floor, dtype=float) ** 2
    u2 = np.asarray(unit, dtype=float) ** 2
    e2 = np.maximum(u2 - f2, 1e-12 * u2)

    def res(ls):
        return 0.5 * np.log(f2 + np.exp(2 * (ls[0] - math.log(SIGMA_UNIT))) * e2) - target

    x0 = math.log(SIGMA_UNIT) + float(np.mean(target - 0.5 * np.log(u2)))
    r = least_squares(res, [x0])
    return float(np.exp(r.x[0])), 2 * float(r.cost)


def _grid_costs(surface: pd.DataFrame, flown: pd.DataFrame, means=None) -> pd.DataFrame:
    # Per (axis, delay, grid tau): the best intensity and the cost (sum of squared log
    # residuals of the axis's 4 cells) under the floor-plus-scale model of step 2.
    means = _surface_means(surface) if means is None else means
    rows = []
    for d in sorted(surface["delay"].unique()):
        for a in AXES:
            cells = flown[flown["axis"] == a]
            keys = list(zip(cells["controller"], cells["metric"]))
            floor = np.array([means.loc[(d, a, c, m, 0.0)] for c, m in keys])
            for t in sorted(x for x in surface["tau"].unique() if x > 0):
                unit = np.array([means.loc[(d, a, c, m, t)] for c, m in keys])
                sigma, cost = fit_intensity(floor, unit, cells["flown"].to_numpy())
                rows.append(dict(axis=a, delay=int(d), tau=float(t), sigma=sigma, cost=cost))
    return pd.DataFrame(rows)


def fit_surface(surface: pd.DataFrame, flown: pd.DataFrame | None = None, means=None
                ) -> dict:
    """Step 2 (module docstring): at every grid point (delay, tau) and per axis, the
    intensity whose statistics ``sqrt(floor^2 + (sigma / SIGMA_UNIT)^2 (unit^2 - floor^2))``
    best meet the axis's 4 cells in log least squares (``unit``: the surface at
    `SIGMA_UNIT`, ``floor``: without disturbance); per delay the best tau of each axis, and
    the delay of the smallest total cost. Returns ``{"sigma": {axis: N}, "tau": {axis: s},
    "delay": int, "cost": {delay: total cost}}``. `flown` defaults to `targets`."""
    flown = targets() if flown is None else flown
    g = _grid_costs(surface, flown, means)
    best = g.loc[g.groupby(["delay", "axis"])["cost"].idxmin()]
    costs = {int(d): float(c) for d, c in best.groupby("delay")["cost"].sum().items()}
    d = min(costs, key=costs.get)
    pick = best[best["delay"] == d].set_index("axis")
    return dict(sigma={a: float(pick.loc[a, "sigma"]) for a in AXES},
                tau={a: float(pick.loc[a, "tau"]) for a in AXES}, delay=d, cost=costs)


def _sol_plant(sol: dict) -> Parameters:
    return _plant([sol["sigma"][a] for a in AXES], [sol["tau"][a] for a in AXES],
                  sol["delay"])


def _residuals(flights: pd.DataFrame, flown: pd.DataFrame) -> dict:
    """Per axis the 4 residuals ``log(simulated / flown)`` (simulated: mean over seeds)."""
    c = hover_cells(flights, flown)
    return {a: np.log(c.loc[c["axis"] == a, "ratio"].to_numpy()) for a in AXES}


def refine(sol: dict, flown: pd.DataFrame, seeds=SEEDS, tau_bounds=(TAU_GRID[0],
           TAU_GRID[-1]), *, progress: bool = True) -> tuple[dict, pd.DataFrame, dict]:
    """Step 3 (module docstring): Gauss-Newton on the full simulator from the surface fit
    `sol`, per axis on ``(log sigma, log tau)`` with the delay fixed, every flight on the runs
    `run_ids` (common random numbers). The Jacobian is block-diagonal (each axis's 4
    residuals on its own two parameters, from two forward-difference flights of step `H_LOG`
    that perturb all axes at once); a zero of the residuals is a fixed point whatever the
    Jacobian's error. Stops when every step is below `XTOL` (log units) or after `MAX_ITER`
    iterations; tau stays within `tau_bounds` [s]. Returns the refined solution, the flights
    at it, and ``{"iterations", "last_step"}``."""
    theta = {a: np.log([sol["sigma"][a], sol["tau"][a]]) for a in AXES}
    lo, hi = np.log(tau_bounds)

    def fly(shift):
        s = dict(sigma={a: float(np.exp(theta[a][0] + shift[0])) for a in AXES},
                 tau={a: float(np.exp(theta[a][1] + shift[1])) for a in AXES},
                 delay=sol["delay"])
        return fly_hovers(_sol_plant(s), seeds)

    step, best = np.inf, {a: (np.inf, None) for a in AXES}
    for it in range(1, MAX_ITER + 1):
        r0 = _residuals(fly((0.0, 0.0)), flown)
        retry = []
        for a in AXES:
            c = float(r0[a] @ r0[a])
            if c <= best[a][0]:
                best[a] = (c, theta[a].copy())
            else:
                retry.append(a)
        # An axis whose cost rose goes back half way to its best point (the ridge makes
        # full Gauss-Newton steps overshoot); the others take a Gauss-Newton step.
        rs = _residuals(fly((H_LOG, 0.0)), flown)
        # Perturb tau towards the inside of the bounds (a forward difference at the edge).
        ht = H_LOG if max(theta[a][1] for a in AXES) + H_LOG <= hi else -H_LOG
        rt = _residuals(fly((0.0, ht)), flown)
        step = 0.0
        for a in AXES:
            if a in retry:
                dx = 0.5 * (best[a][1] - theta[a])
            else:
                J = np.column_stack([(rs[a] - r0[a]) / H_LOG, (rt[a] - r0[a]) / ht])
                dx = -np.linalg.lstsq(J, r0[a], rcond=None)[0]
                dx *= min(1.0, MAX_STEP / np.max(np.abs(dx)))   # a trust region
                new_tau = float(np.clip(theta[a][1] + dx[1], lo, hi))
                if new_tau != theta[a][1] + dx[1]:
                    # tau at its bound: the best intensity for the bounded tau
                    dt = new_tau - theta[a][1]
                    dx = np.array([-np.linalg.lstsq(J[:, :1], r0[a] + J[:, 1] * dt,
                                                    rcond=None)[0][0], dt])
            theta[a] = theta[a] + dx
            step = max(step, float(np.max(np.abs(dx))))
        _say(f"refine: iteration {it}, cost {sum(float(r @ r) for r in r0.values()):.4g}, "
             f"largest step {step:.3g} (log){', halved on ' + ''.join(retry) if retry else ''}",
             progress)
        if step < XTOL:
            break
    out = dict(sigma={a: float(np.exp(theta[a][0])) for a in AXES},
               tau={a: float(np.exp(theta[a][1])) for a in AXES}, delay=sol["delay"],
               cost=sol["cost"])
    return out, fly_hovers(_sol_plant(out), seeds), dict(iterations=it, last_step=step)


def hover_cells(flights: pd.DataFrame, flown: pd.DataFrame) -> pd.DataFrame:
    """The Table 14.1 cells of hover statistics `flights` (`fly_hovers`) against the
    `flown` ones (`targets`): controller, axis, metric, flown, simulated (mean over the
    seeds), seed_sd_log, ratio."""
    g = flights.groupby(["controller", "axis", "metric"])["value"]
    out = flown.set_index(["controller", "axis", "metric"]).copy()
    out["simulated"] = g.mean()
    out["seed_sd_log"] = (flights.assign(value=np.log(flights["value"]))
                          .groupby(["controller", "axis", "metric"])["value"].std(ddof=1))
    out["ratio"] = out["simulated"] / out["flown"]
    return out.reset_index()


@dataclass(frozen=True)
class Fit:
    """The calibration's result: `params` (the calibrated `Parameters`), `estimates` and
    `intervals` (2.5, 97.5 %) of `FITTED`, `cells` (the 12 cells: flown, simulated (mean
    over the seeds), seed_sd_log, ratio), `delay_cost` (surface cost per delay), the
    `settings` used, and the wall time [s]."""

    params: Parameters = field(repr=False)
    estimates: dict
    intervals: dict
    cells: pd.DataFrame = field(repr=False)
    delay_cost: dict
    settings: dict
    seconds: float = 0.0
    profile: pd.DataFrame | None = field(default=None, repr=False)


def profile(surface: pd.DataFrame, flown: pd.DataFrame, s2: dict) -> pd.DataFrame:
    """Step 4 (module docstring): per axis, delay and grid tau the surface's best intensity
    (step 2's model) and ``chi2 = cost / s2[axis]``, `s2` the variance [log^2] of one flight
    about the mean of the seeds. ``dchi2``: the profile of (delay, tau) of the axis, the
    other axes at their best tau for that delay, less its minimum. One row per
    (axis, delay, tau)."""
    out = _grid_costs(surface, flown)
    out["chi2"] = out["cost"] / out["axis"].map(s2)
    best = out.groupby(["axis", "delay"])["chi2"].min().unstack("axis")
    others = {a: best.drop(columns=a).sum(axis=1) for a in AXES}
    out["dchi2"] = out["chi2"] + [others[a][d] for a, d in zip(out["axis"], out["delay"])]
    out["dchi2"] -= out.groupby("axis")["dchi2"].transform("min")
    return out


def fit(*, taus=TAU_GRID, delays=DELAY_GRID, seeds=SEEDS, flown: pd.DataFrame | None = None, progress: bool = True) -> Fit:
    """Calibrate the plant additions on Table 14.1 (the estimator of the module docstring).
    `flown` replaces the 12 flown cells (columns controller, axis, metric, flown), e.g. by
    a synthetic target the simulator made (the test of the estimator)."""
    start = time.perf_counter()
    flown = targets() if flown is None else flown.copy()
    if len(flown) != 12 or not np.all(np.isfinite(flown["flown"])) or np.any(
            flown["flown"] <= 0):
        raise CalibrationError("the calibration needs the 12 Table 14.1 cells (PID and LQ, "
                               "x, y, z, mean_abs and max_abs), each a positive number [m]")
    taus, delays, seeds = tuple(taus), tuple(delays), tuple(seeds)
    surface = response_surface(taus, delays, seeds, progress=progress)
    sol = fit_surface(surface, flown)
    _say(f"surface fit: delay {sol['delay']} samples, costs "
         f"{ {d: round(c, 3) for d, c in sol['cost'].items()} }", progress)
    sol, flights, info = refine(sol, flown, seeds, (min(taus), max(taus)), progress=progress)
    cells = hover_cells(flights, flown)
    # One flight's variance about the mean of n seeds: sd^2 (1 + 1/n), pooled over the
    # axis's 4 cells (the fit weighs them equally).
    var = cells.assign(v=cells["seed_sd_log"] ** 2 * (1 + 1 / len(seeds)))
    s2 = var.groupby("axis")["v"].mean().to_dict()
    prof = profile(surface, flown, s2)
    inside = prof[prof["dchi2"] <= CHI2_95]
    estimates = {**{f"dist_sigma_{a}": sol["sigma"][a] for a in AXES},
                 **{f"dist_tau_{a}": sol["tau"][a] for a in AXES},
                 "delay_samples": float(sol["delay"])}
    intervals = {}
    for a in AXES:
        pa = inside[inside["axis"] == a]
        # At a grid point the cost rises by 4 delta^2 (4 cells of slope ~1 in log sigma)
        # when log sigma moves delta off its best: the intensity's own profile range.
        half = np.sqrt((CHI2_95 - pa["dchi2"]) * s2[a] / 4)
        ranges = {"sigma": (pa["sigma"] * np.exp(-half), pa["sigma"] * np.exp(half)),
                  "tau": (pa["tau"], pa["tau"])}
        for kind, (lo, hi) in ranges.items():
            est = estimates[f"dist_{kind}_{a}"]
            intervals[f"dist_{kind}_{a}"] = (float(min(lo.min(), est)),
                                             float(max(hi.max(), est)))
    delays_in = inside["delay"].unique()
    intervals["delay_samples"] = (float(min(delays_in.min(), sol["delay"])),
                                  float(max(delays_in.max(), sol["delay"])))
    params = _plant([sol["sigma"][a] for a in AXES], [sol["tau"][a] for a in AXES],
                    sol["delay"])
    settings = dict(tau_grid=list(taus), delay_grid=list(delays), seeds=list(seeds),
                    seed=SEED, sigma_unit=SIGMA_UNIT, chi2_95=CHI2_95,
                    h_log=H_LOG, xtol=XTOL, max_iter=MAX_ITER,
                    iterations=info["iterations"], last_step=round(info["last_step"], 6))
    seconds = time.perf_counter() - start
    _say(f"done in {seconds:.0f} s", progress)
    return Fit(params, estimates, intervals, cells, sol["cost"], settings, seconds, prof)


# --- the output file ------------------------------------------------------------------------

_UNITS = {"dist_sigma": "N", "dist_tau": "s", "delay_samples": "samples of T"}


def _unit(name: str) -> str:
    return next((u for k, u in _UNITS.items() if name.startswith(k)), "")


def write(result: Fit, path: Path | str = CALIBRATED) -> Path:
    """Write `result` as TOML (the file `load_fit` reads): a header saying it is computed
    output and how to regenerate it, ``[parameters]`` (the calibrated fields, the fixed
    ones included), ``[interval]`` (2.5, 97.5 %), ``[[cell]]`` the 12 cells' fit quality,
    ``[delay_cost]`` and ``[settings]``. Numbers to 6 significant digits."""
    from quadmodel import files

    path = Path(path)
    fixed = {n: getattr(result.params, n) for n in
             ("dist_sigma_phi", "dist_sigma_theta", "dist_sigma_psi", "motor_tau", "drag_lin",
              "drag_quad", "dropout_rate")}
    lines = ["# COMPUTED OUTPUT - do not edit. Regenerate with `make calibrate`",
             "# (python -m quadmodel calibrate); the estimator is documented in",
             "# quadmodel/studies/calibrate.py. Plant additions fitted to Table 14.1 alone",
             "# (Test 1 hover, mean and max |r| in x, y, z, PID and LQ; data/flight_tables.csv).",
             "", "[parameters]"]
    lines += [f"{n} = {result.estimates[n]:.6g}  # {_unit(n)}" for n in FITTED]
    lines += ["# fixed (see the module docstring for why)"]
    lines += [f"{n} = {float(v):.6g}" for n, v in fixed.items()]
    lines += ["", "[interval]  # 95 % profile range over the grid (chi-square 1 dof, one flight's",
              "  # seed spread); tau and delay only to the grid's resolution"]
    lines += [f"{n} = [{lo:.6g}, {hi:.6g}]" for n, (lo, hi) in result.intervals.items()]
    lines += ["", "[delay_cost]  # response-surface cost (sum of squared log residuals)"]
    lines += [f'"{d}" = {c:.6g}' for d, c in result.delay_cost.items()]
    if result.profile is not None:
        dp = result.profile.groupby("delay")["dchi2"].min()
        lines += ["", "[delay_profile]  # profile chi-square of each delay less its minimum"]
        lines += [f'"{d}" = {c:.6g}' for d, c in dp.items()]
    lines += ["", "[settings]"]
    for k, v in result.settings.items():
        lines.append(f"{k} = {v!r}".replace("(", "[").replace(")", "]"))
    for row in result.cells.itertuples():
        lines += ["", "[[cell]]", f'controller = "{row.controller}"', f'axis = "{row.axis}"',
                  f'metric = "{row.metric}"', f"flown = {row.flown:.6g}",
                  f"simulated = {row.simulated:.6g}", f"ratio = {row.ratio:.6g}",
                  f"seed_sd_log = {row.seed_sd_log:.6g}"]
    files.write_text(path, "\n".join(lines) + "\n")
    return path


def load_fit(path: Path | str = CALIBRATED) -> dict:
    """The calibration file as a dict (``parameters``, ``interval``, ``cell``, ...)."""
    import tomllib

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the calibration ({exc.strerror}); "
                               "regenerate it with `make calibrate`") from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{path}: not valid TOML ({exc}); regenerate it with "
                               "`make calibrate`") from None


def load_calibrated(path: Path | str = CALIBRATED, base: Parameters | None = None
                    ) -> Parameters:
    """`base` (default `Parameters()`) with the calibrated plant additions of `path`."""
    values = load_fit(path).get("parameters")
    if not values:
        raise CalibrationError(f"{path}: no [parameters] table; regenerate it with "
                               "`make calibrate`")
    return (base or Parameters()).replace(**values)


def calibrated_cells(p: Parameters, seeds=SEEDS) -> pd.DataFrame:
    """The 12 Table 14.1 cells flown with plant `p` on the fit's runs `run_ids` (so the
    calibrated parameters give the file's ``simulated`` column): controller, axis,
    metric, flown, simulated (mean over `seeds`), seed_sd_log, ratio."""
    return hover_cells(fly_hovers(p, seeds), targets())


if __name__ == "__main__":
    # The command is `python -m quadmodel calibrate [OUT]` (help, path checks, Ctrl-C); a
    # module of the simulator does not import the command line, so it only points there.
    print("error: the calibration is a command now: python -m quadmodel calibrate [OUT] "
          "(--help for its options)", file=sys.stderr)
    raise SystemExit(2)
