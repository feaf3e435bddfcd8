"""The simulated flight-test campaign: Tests 1-8 of Appendix A.4 evaluated as in ch. 14
(Tables 14.1-14.4, the phase lags of ch. 14.3) and a Monte Carlo over uncertain plants, for
the PID (ch. 10) and LQ (ch. 11) controllers on the nonlinear plant
(`quadmodel.simulation.simulate`, batched by `quadmodel.simulation.scenarios.run_batch`).

What is simulated, and how it departs from the flights
------------------------------------------------------
* Every flight test starts in hover at ``(0, 0, -1)`` (A.4.1 procedure, step 4: the vehicle is
  flown there by hand and autonomous flight engaged) with a fresh battery (step 3): each
  test runs with ``battery=True`` from ``t = 0`` (eq. 5.1) and the Vicon noise of ch. 5.2.
* Durations: Tests 1-2 hover for 450 s, "the flight time of a fully charged battery"
  (ch. 14.1; A.4.1 says "about 10 minutes"); Tests 3-7 last 60 s (A.4.1); Test 8 180 s
  with the platform's yaw tracked from 135 s (A.4.2).
* Vicon noise: `FLIGHT_VICON_VARIANCE` (ch. 1.3's +-1 mm), not the variance 0.002 of
  ch. 5.2, with which the simulated LQ loop saturates and drifts (pass
  ``vicon_variance=None`` to keep the value of `params`).
* Metrics are computed from the *true* position of the simulated vehicle, not from the
  simulated Vicon measurement: the flights' residuals come from the real Vicon, whose noise
  is far smaller than the variance 0.002 (sigma 4.5 cm) the model of ch. 5.2 adds (the LQ
  flight's max |r_z| is 3.9 cm, Table 14.1); against the noisy measurement every error
  metric would mostly measure the model's noise. ``signal="measured"`` gives that version.
* Step metrics (Tables 14.2, 14.3) are measured from the position at the step instant
  to the new reference value (not to where the response ends up: the LQ integrator is slow,
  ch. 14.2). "Positive" is the first step of Tests 3-5 (at 30 s: +1 m in x, +1 m in y,
  0.5 m up, i.e. z from -1 to -1.5), "negative" the return at 45 s; the negative direction
  is normalised as in `quadmodel.simulation.metrics`.
* The report's tables are "found through inspection" of plots; these are computed.

Batching: all runs of equal duration are one `simulate` call (B runs), PID and LQ runs
together (`scenarios.run_batch`). Each (test, controller) has a fixed run index
(`run_index`), so its noise, and hence its result, does not depend on which other tests
are run with it (`simulate` seeds per run index).
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from quadmodel.control import lq
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters
from quadmodel import published
from quadmodel.simulation import metrics, platform
from quadmodel.simulation.scenarios import (AXES, CONTROLLERS, HOVER, ConstantReference,
                                            FlightRun, ScenarioError, make_controllers,
                                            run_batch, step_target)

__all__ = ["SINE_OMEGA", "SINE_WINDOW", "FLIGHT_VICON_VARIANCE", "FLIGHT_TABLES",
           "StickDeadZone", "sine_reference", "FlightTest", "flight_tests", "run_index",
           "Campaign", "run_campaign", "table_14_1", "step_table", "sine_table",
           "platform_positions", "table_14_4", "flight_values", "side_by_side", "MC_RANGES",
           "perturbed_parameters", "progress_bar", "monte_carlo"]

#: Angular frequency of the sinusoids of Tests 6 and 7 (A.4.1, ch. 14.3) [rad/s].
SINE_OMEGA = math.pi / 4
#: Window of the phase-lag fit [s]: the first 20 s (the jump of the y reference from 0 to
#: 0.5 m at t = 0 and the integrators' transient) are left out; 40 s = 5 whole periods.
SINE_WINDOW = (20.0, 60.0)
#: Vicon noise variance of the campaign [m^2, rad^2]: `parameters.VICON_PRECISION_VARIANCE`
#: (ch. 1.3). The variance 0.002 of ch. 5.2 (sigma 4.5 cm, 2.6 deg) drives the LQ sticks into
#: saturation and the vehicle off its hover point by ~1 m within 20 s (measured; notebook
#: 14), which no flight of ch. 14 shows.
FLIGHT_VICON_VARIANCE = VICON_PRECISION_VARIANCE
FLIGHT_TABLES = published.FLIGHT_TABLES


# --- Tests 1-8 (Appendix A.4.1, A.4.2) ----------------------------------------------------

class StickDeadZone:
    """Wrap a controller so that the plant sees one stick through a dead zone.

    ``S -> 0`` for ``|S| <= band`` and ``S -> S - sign(S) band`` outside: a candidate for the
    yaw behaviour of ch. 14.1 ("movement does not occur until the yaw angle reaches about
    0.18 rad"), which the model of ch. 4-5 does not have. The wrapped controller does not
    know about it (its observer, for the LQ, sees its own command), as on the vehicle.
    With the PID's ``Kp = 50`` per rad (Table 10.1) 0.18 rad is a band of 9 stick units.
    """

    def __init__(self, controller, band: float, channel: int = 3):
        if not (isinstance(band, (int, float)) and math.isfinite(band) and band >= 0):
            raise ScenarioError(f"band must be a finite number >= 0 stick units, got {band!r}")
        if channel not in (0, 1, 2, 3):
            raise ScenarioError(f"channel must be 0-3 (S_phi, S_theta, S_col, S_psi), got "
                                f"{channel!r}")
        self.controller, self.band, self.channel = controller, float(band), channel

    def reset(self, y0) -> None:
        self.controller.reset(y0)

    def step(self, y, r) -> np.ndarray:
        u = np.array(self.controller.step(y, r), dtype=float)
        s = u[..., self.channel]
        u[..., self.channel] = np.sign(s) * np.maximum(np.abs(s) - self.band, 0.0)
        return u


def sine_reference(t: float, yaw_ramp: bool = False) -> np.ndarray:
    """Tests 6 and 7 (A.4.1): ``(0.5 sin(w t), 0.5 sin(w t + pi/2), 0.3 sin(w t) - 1, psi)``
    with ``w = pi/4`` rad/s; ``psi = 0`` or, for Test 7, the ramp "that rises from -pi to
    pi over 8 seconds", repeating (on the circle a constant yaw rate of pi/4 rad/s)."""
    w = SINE_OMEGA
    psi = -math.pi + 2 * math.pi * ((t / 8.0) % 1.0) if yaw_ramp else 0.0
    return np.array([0.5 * math.sin(w * t), 0.5 * math.sin(w * t + math.pi / 2),
                     0.3 * math.sin(w * t) - 1.0, psi])


@dataclass(frozen=True)
class FlightTest:
    """One test of Appendix A.4.1: `number`, `title`, `duration` [s], `reference` r(t) ->
    ``[x, y, z, psi]``, and for the step tests the stepped `axis` (index into ``[x, y, z]``)."""

    number: int
    title: str
    duration: float
    reference: Callable[[float], np.ndarray] = field(repr=False)
    axis: int | None = None
    source: str = "Appendix A.4.1"


def _step_test(axis: int, value: float):
    moved = list(HOVER) + [0.0]
    moved[axis] = value
    return lambda t: np.array(moved if 30.0 <= t + 1e-9 < 45.0 else list(HOVER) + [0.0])


def flight_tests(path=None, lam: float = 1.0) -> dict[int, FlightTest]:
    """Tests 1-8 of Appendix A.4.1 / A.4.2. Test 8 needs a platform `path`
    (`quadmodel.simulation.platform.random_path`); without one it is left out. `lam` is the velocity
    compensation of eq. 12.1 (ch. 12: about 1)."""
    tests = {
        1: FlightTest(1, "hover at (0, 0, -1), yaw 0", 450.0,
                      ConstantReference(HOVER + (0.0,)),
                      source="A.4.1 Test 1; 450 s: ch. 14.1"),
        2: FlightTest(2, "hover at (0, 0, -1), yaw 3 pi/4", 450.0,
                      ConstantReference(HOVER + (3 * math.pi / 4,)),
                      source="A.4.1 Test 2; 450 s: ch. 14.1"),
        3: FlightTest(3, "step in x: 1 m at 30 s, back at 45 s", 60.0, _step_test(0, 1.0),
                      axis=0),
        4: FlightTest(4, "step in y: 1 m at 30 s, back at 45 s", 60.0, _step_test(1, 1.0),
                      axis=1),
        5: FlightTest(5, "step in z: to -1.5 m at 30 s, back at 45 s", 60.0,
                      _step_test(2, -1.5), axis=2),
        6: FlightTest(6, "sinusoids in x, y, z", 60.0, sine_reference),
        7: FlightTest(7, "sinusoids in x, y, z and a yaw ramp", 60.0,
                      lambda t: sine_reference(t, yaw_ramp=True)),
    }
    if path is not None:
        ref = platform.tracking_reference(path, lam=lam, z=HOVER[2], psi=0.0,
                                          yaw_from=platform.YAW_FROM_TEST8)
        duration = min(platform.DURATION_TEST8, round(float(path.t[-1]) / path.T) * path.T)
        tests[8] = FlightTest(8, "tracking the moving platform (yaw tracked from 135 s)",
                              duration, ref, source="A.4.2")
    return tests


def _check_path_sample_time(path, p: Parameters) -> None:
    """A platform path sampled at another rate than the loop would be read off its samples
    (`scenarios.tracking_errors`): one sample time, ``p.T``."""
    if path is not None and not math.isclose(path.T, p.T, rel_tol=1e-12):
        raise ScenarioError(f"the platform path samples at T = {path.T} s but params.T = "
                            f"{p.T} s; build it with platform.random_path(..., T=params.T)")


def run_index(test: int, controller: str) -> int:
    """The fixed run index (noise seed key) of (test, controller): ``10 test + k``."""
    return 10 * int(test) + CONTROLLERS.index(controller)


# --- the campaign -------------------------------------------------------------------------

def _check_choice(values, allowed, name):
    values = tuple(values)
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        raise ScenarioError(f"{name} must be a non-empty selection of {tuple(allowed)}, got "
                            f"{values}")
    return values


@dataclass(frozen=True)
class Campaign:
    """Simulated Tests of Appendix A.4: ``runs[(test, controller)]`` -> `FlightRun`; the
    `tests` definitions; the platform `path` of Test 8 (or None); simulation settings."""

    runs: dict = field(repr=False)
    tests: dict = field(repr=False)
    path: object = field(repr=False)
    settings: dict

    def run(self, test: int, controller: str) -> FlightRun:
        try:
            return self.runs[(test, controller)]
        except KeyError:
            raise ScenarioError(f"Test {test} with {controller} was not run; run it with "
                                f"run_campaign(tests=[..., {test}])") from None


@dataclass(frozen=True)
class _Flight:
    """One `simulate` call of a campaign: tests of equal duration for some controllers.
    Everything a worker process needs, picklable (references are rebuilt from the numbers)."""

    numbers: tuple[int, ...]
    controllers: tuple[str, ...]
    duration: float
    params: Parameters
    design: lq.Design
    path: object
    lam: float
    seed: int
    substeps: int
    noise: bool
    battery: bool
    record_every: int
    yaw_dead_zone: float | None


def _fly(job: _Flight) -> list[FlightRun]:
    defs = flight_tests(job.path if 8 in job.numbers else None, job.lam)
    factories = make_controllers(job.params, job.design)
    wrap = (lambda c: StickDeadZone(c, job.yaw_dead_zone)) if job.yaw_dead_zone else None
    jobs = [(c, defs[n].reference, run_index(n, c)) for n in job.numbers
            for c in job.controllers]
    res = run_batch(jobs, job.duration, factories, params=job.params, seed=job.seed,
                    substeps=job.substeps, noise=job.noise, battery=job.battery,
                    record_every=job.record_every, wrap=wrap)
    return [FlightRun(job.numbers[k // len(job.controllers)], c, res.t, res.x[k], res.y[k],
                      res.u[k], res.r[k]) for k, (c, _, _) in enumerate(jobs)]


def run_campaign(tests: Sequence[int] = (1, 2, 3, 4, 5, 6, 7, 8),
                 controllers: Sequence[str] = CONTROLLERS, *, params: Parameters | None = None,
                 design: lq.Design | None = None,
                 path=None, path_seed: int = 0, lam: float = 1.0, seed: int = 0,
                 substeps: int = 4, noise: bool = True, battery: bool = True,
                 hover_record_every: int = 5, yaw_dead_zone: float | None = None,
                 vicon_variance: float | None = FLIGHT_VICON_VARIANCE,
                 executor=None) -> Campaign:
    """Fly Tests 1-8 (A.4.1, A.4.2) in simulation with the PID and/or LQ controller.

    Without `executor`: one `simulate` call per duration (450 s, 60 s, Test 8), PID and LQ
    runs together. With an executor (``concurrent.futures.ProcessPoolExecutor``, or any
    object with ``submit(fn, arg)`` returning a future): one call per duration and
    controller, submitted longest first, so the two 450-s hovers run side by side. The
    cost of a sample is mostly the controllers' Python, so splitting by controller is what
    parallelises. Results are the same either way (runs are seeded by `run_index`, and each
    run's arithmetic does not depend on its batch; tested).

    `path`: the platform path of Test 8 (default ``platform.random_path(180, path_seed)``).
    `substeps`: RK4 steps per 10-ms sample (4, i.e. 2.5 ms: over 40 s of Tests 3, 5 and 6
    the positions differ from those with 10 substeps by 4e-10 m, the sticks by 1e-5).
    `hover_record_every`: keep every n-th sample of the 450-s hovers (the true position
    varies slowly at that scale). `yaw_dead_zone`: optional
    stick band on ``S_psi`` (`StickDeadZone`), both controllers. `vicon_variance`: the
    plant's measurement noise (module docstring); None keeps ``params.vicon_variance``. The
    controllers are designed for `params` either way (the design does not use the noise).
    """
    tests = _check_choice(tests, (1, 2, 3, 4, 5, 6, 7, 8), "tests")
    controllers = _check_choice(controllers, CONTROLLERS, "controllers")
    p = params or Parameters()
    design = design if design is not None else lq.design(p)
    if vicon_variance is not None:
        p = p.replace(vicon_variance=vicon_variance)
    if 8 in tests and path is None:
        path = platform.random_path(platform.DURATION_TEST8, path_seed, T=p.T)
    _check_path_sample_time(path if 8 in tests else None, p)
    defs = flight_tests(path if 8 in tests else None, lam)
    groups: dict[float, list[int]] = {}
    for n in tests:
        groups.setdefault(defs[n].duration, []).append(n)
    split = [(c,) for c in controllers] if executor is not None else [controllers]
    flights = [_Flight(tuple(numbers), cs, duration, p, design,
                       path if 8 in numbers else None, lam, seed, substeps, noise, battery,
                       hover_record_every if duration >= 450.0 else 1, yaw_dead_zone)
               for duration, numbers in sorted(groups.items(), reverse=True)
               for cs in split]
    if executor is None:
        done = [_fly(f) for f in flights]
    else:
        done = [fut.result() for fut in [executor.submit(_fly, f) for f in flights]]
    runs = {(r.test, r.controller): r for batch in done for r in batch}
    runs = {(n, c): runs[(n, c)] for n in tests for c in controllers}
    settings = dict(seed=seed, substeps=substeps, noise=noise, battery=battery, lam=lam,
                    vicon_variance=p.vicon_variance,
                    hover_record_every=hover_record_every, yaw_dead_zone=yaw_dead_zone)
    return Campaign(runs, {n: defs[n] for n in tests}, path, settings)


# --- ch. 14 tables ------------------------------------------------------------------------

def table_14_1(campaign: Campaign, signal: str = "true", tests: Sequence[int] = (1, 2)
               ) -> pd.DataFrame:
    """Table 14.1: mean and max ``|r - p|`` per axis (x, y, z [m]; also psi [rad]) over the
    whole hover test, for each controller and hover test run. Tidy: one row per (test,
    controller, axis)."""
    rows = []
    for (n, c), run in campaign.runs.items():
        if n not in tests:
            continue
        err = run.r - run.position(signal)
        err[:, 3] = np.angle(np.exp(1j * err[:, 3]))              # wrapped yaw error
        for j, ax in enumerate(AXES):
            s = metrics.error_stats(run.t, err[:, j])
            rows.append(dict(table="14.1", test=n, controller=c, axis=ax,
                             mean_abs=s.mean_abs, max_abs=s.max_abs, rms=s.rms,
                             unit="rad" if ax == "psi" else "m"))
    return pd.DataFrame(rows)


def step_table(campaign: Campaign, signal: str = "true", final: str = "reference", *,
               settling: float = 0.02, smooth: float = 0.0) -> pd.DataFrame:
    """Tables 14.2 (PID) and 14.3 (LQ): rise time [s], overshoot [%] and 2 % settling time
    [s] of the positive (30 s) and negative (45 s) steps of Tests 3-5. One row per
    (controller, axis, direction); `settled` False means still outside the 2 % band at the
    end of the 15-s window (settling time NaN; the report prints such a case as "8+ s").
    `final`: measure to the new reference (default) or to the window's last sample.
    `settling`: another band (a fraction of the step); `smooth` > 0: measured off a centred
    moving average of that many seconds of the position (a reading off smoothed data)."""
    if not smooth >= 0:
        raise ScenarioError(f"smooth is a window in seconds >= 0, got {smooth!r}")
    rows = []
    for (n, c), run in campaign.runs.items():
        test = campaign.tests[n]
        if test.axis is None:
            continue
        pos = run.position(signal)[:, test.axis]
        if smooth > 0:
            window = max(1, int(round(smooth / float(run.t[1] - run.t[0]))))
            pos = pd.Series(pos).rolling(window, center=True, min_periods=1).mean().to_numpy()
        for direction, t0, t1 in (("positive", 30.0, 45.0), ("negative", 45.0, 60.0)):
            k = int(np.searchsorted(run.t, t0 - 1e-9))
            target = test.reference(t0)[test.axis]
            m = metrics.step_metrics(run.t, pos, t_step=t0, t_end=t1, y0=pos[k],
                                     yfinal=step_target(final, target), settling=settling)
            rows.append(dict(table="14.2" if c == "PID" else "14.3", test=n, controller=c,
                             axis=AXES[test.axis], direction=direction,
                             rise_time=m.rise_time, overshoot=m.overshoot,
                             settling_time=m.settling_time, settled=m.settled,
                             peak=m.peak, start=m.y0, target=m.yfinal))
    return pd.DataFrame(rows)


def sine_table(campaign: Campaign, window: tuple[float, float] = SINE_WINDOW,
               signal: str = "true") -> pd.DataFrame:
    """ch. 14.3: phase lag [deg] (positive: behind) and amplitude ratio of x, y, z behind
    the pi/4-rad/s references of Tests 6 and 7, fitted over `window` [s]; also the mean
    |error| there."""
    rows = []
    for (n, c), run in campaign.runs.items():
        if n not in (6, 7):
            continue
        pos = run.position(signal)
        for j, ax in enumerate(AXES[:3]):
            lag = metrics.phase_lag(run.t, run.r[:, j], pos[:, j], SINE_OMEGA,
                                    t_start=window[0], t_end=window[1])
            err = metrics.error_stats(run.t, run.r[:, j] - pos[:, j], t_start=window[0],
                                      t_end=window[1])
            rows.append(dict(table="ch-14.3", test=n, controller=c, axis=ax,
                             lag_deg=lag.lag_deg, amplitude_ratio=lag.amplitude_ratio,
                             mean_abs=err.mean_abs, max_abs=err.max_abs))
    return pd.DataFrame(rows)


def platform_positions(path, t: np.ndarray) -> np.ndarray:
    """The platform's ``(x, y)`` at times `t` (linear interpolation of the path) (K, 2)."""
    return np.column_stack([np.interp(t, path.t, path.x), np.interp(t, path.t, path.y)])


def table_14_4(campaign: Campaign, signal: str = "true",
               window: tuple[float | None, float | None] = (None, None)) -> pd.DataFrame:
    """Table 14.4: mean and max of the residual platform position minus vehicle position in
    x and y [m] over Test 8 (default: the whole test, like the flights)."""
    if 8 not in campaign.tests:
        raise ScenarioError("Test 8 was not run: include 8 in run_campaign(tests=...)")
    rows = []
    for (n, c), run in campaign.runs.items():
        if n != 8:
            continue
        res = platform_positions(campaign.path, run.t) - run.position(signal)[:, :2]
        for j, ax in enumerate(("x", "y")):
            s = metrics.error_stats(run.t, res[:, j], t_start=window[0], t_end=window[1])
            rows.append(dict(table="14.4", test=8, controller=c, axis=ax,
                             mean_abs=s.mean_abs, max_abs=s.max_abs, rms=s.rms, unit="m"))
    return pd.DataFrame(rows)


# --- flight values of the report ----------------------------------------------------------

def flight_values(path: Path | str = FLIGHT_TABLES) -> pd.DataFrame:
    """The flight values printed in Tables 14.1-14.4 and ch. 14.3 (`data/flight_tables.csv`),
    one row per number: table, controller, axis, direction, metric, value, unit, qualifier,
    source. The rows are `quadmodel.published.flight_values`, which reads and checks the file."""
    return pd.DataFrame(published.flight_values(path))


_TABLE_METRICS = {"14.1": ("mean_abs", "max_abs"), "14.2": ("rise_time", "overshoot",
                  "settling_time"), "14.3": ("rise_time", "overshoot", "settling_time"),
                  "14.4": ("mean_abs", "max_abs"), "ch-14.3": ("lag_deg",)}


def side_by_side(simulated: pd.DataFrame, flight: pd.DataFrame | None = None,
                 test: int | None = None) -> pd.DataFrame:
    """A simulated table (`table_14_1`, `step_table`, `sine_table`, `table_14_4`) next to
    the flight values of the report: one row per printed number, columns ``simulated``,
    ``flight``, ``difference`` (simulated - flight). `test` selects one test where a table
    has several (Table 14.1: Test 1, the test the report prints; ch. 14.3: Test 6)."""
    flight = flight_values() if flight is None else flight
    if simulated.empty:
        raise ScenarioError("the simulated table is empty")
    sim = simulated
    if test is None:
        test = {"14.1": 1, "ch-14.3": 6}.get(str(sim["table"].iloc[0]))
    if test is not None and "test" in sim:
        sim = sim[sim["test"] == test]
    long = []
    for _, row in sim.iterrows():
        for metric in _TABLE_METRICS[str(row["table"])]:
            long.append(dict(table=row["table"], controller=row["controller"],
                             axis=row["axis"], direction=row.get("direction", ""),
                             metric=metric, simulated=row[metric]))
    long = pd.DataFrame(long)
    keys = ["table", "controller", "axis", "direction", "metric"]
    out = flight.merge(long, on=keys, how="inner")
    out = out.rename(columns={"value": "flight"})
    out["difference"] = out["simulated"] - out["flight"]
    return out[keys + ["simulated", "flight", "difference", "unit", "qualifier", "source"]]


# --- Monte Carlo --------------------------------------------------------------------------

#: Uncertainty of the Monte-Carlo runs (uniform, independent), as relative factors:
#: mass: not printed, inferred (0.407 kg, quadmodel.model.calibration) -> +-10 %;
#: attitude transfer functions of eq. 4.4-4.6: gain b0 +-10 %, pole pair a1, a0 +-20 %
#: (identification determines the gain and low-frequency lag better than the pole pair).
MC_RANGES = {"m": 0.10, "b0": 0.10, "a1": 0.20, "a0": 0.20}


def perturbed_parameters(n: int, seed: int, base: Parameters | None = None,
                         ranges: dict[str, float] | None = None) -> list[Parameters]:
    """`n` plant parameter sets with mass and attitude transfer functions drawn uniformly
    within `ranges` (relative half-widths, default `MC_RANGES`) around `base`; run ``i``
    uses ``default_rng(SeedSequence(seed, spawn_key=(i,)))``, so it does not depend on n."""
    base = base or Parameters()
    ranges = {**MC_RANGES, **(ranges or {})}
    bad = sorted(set(ranges) - set(MC_RANGES))
    if bad or any(not (0 <= v < 1) for v in ranges.values()):
        raise ScenarioError(f"ranges must map {sorted(MC_RANGES)} to fractions in [0, 1), "
                            f"got {ranges}")
    out = []
    for i in range(int(n)):
        g = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(i,)))
        f = 1 + g.uniform(-1, 1, 10) * np.array([ranges["m"]] + [ranges["b0"], ranges["a1"],
                                                 ranges["a0"]] * 3)
        changes = {"m": base.m * f[0]}
        for k, ax in enumerate(("phi", "theta", "psi")):
            b0, a1, a0 = base.transfer_function(ax)
            changes.update({f"b0_{ax}": b0 * f[1 + 3 * k], f"a1_{ax}": a1 * f[2 + 3 * k],
                            f"a0_{ax}": a0 * f[3 + 3 * k]})
        out.append(base.replace(**changes))
    return out


def progress_bar(total: int, desc: str):
    """tqdm when installed, else a one-line text bar on stderr."""
    if importlib.util.find_spec("tqdm") is not None:
        from tqdm.auto import tqdm
        return tqdm(total=total, desc=desc)

    class Bar:
        def __init__(self):
            self.n, self.start = 0, time.perf_counter()

        def update(self, k):
            self.n += k
            done = int(30 * self.n / total)
            sys.stderr.write(f"\r{desc} [{'#' * done}{'.' * (30 - done)}] {self.n}/{total} "
                             f"{time.perf_counter() - self.start:.0f} s")
            sys.stderr.flush()

        def close(self):
            sys.stderr.write("\n")

    return Bar()


def monte_carlo(n: int, *, kind: str = "hover", controllers: Sequence[str] = CONTROLLERS,
                duration: float | None = None, seed: int = 0, params: Parameters | None = None,
                design: lq.Design | None = None, ranges: dict[str, float] | None = None,
                path=None, path_seed: int = 0, chunk: int = 50, substeps: int = 4,
                progress: bool = True,
                vicon_variance: float | None = FLIGHT_VICON_VARIANCE) -> pd.DataFrame:
    """Hover (Test 1) or tracking (Test 8) over `n` perturbed plants (`perturbed_parameters`),
    with controllers designed for the nominal `params`: one row per (run, controller) with
    the sampled parameters and the Table 14.1 (x, y, z) or 14.4 (x, y) mean / max |error|.

    `duration` defaults to the test's (450 s hover, 180 s tracking); runs are simulated in
    chunks of `chunk` (one `simulate` call each, PID and LQ together) with a progress bar.
    Run ``i`` uses the noise of run index ``i`` and the platform `path` (default
    ``platform.random_path(180, path_seed)``) is the same for all runs. `vicon_variance`
    as in `run_campaign`.
    """
    if kind not in ("hover", "tracking"):
        raise ScenarioError(f"kind must be 'hover' or 'tracking', got {kind!r}")
    controllers = _check_choice(controllers, CONTROLLERS, "controllers")
    p = params or Parameters()
    factories = make_controllers(p, design)
    if vicon_variance is not None:
        p = p.replace(vicon_variance=vicon_variance)
    plants = perturbed_parameters(n, seed, p, ranges)
    if kind == "tracking":
        if path is None:
            path = platform.random_path(platform.DURATION_TEST8, path_seed, T=p.T)
        _check_path_sample_time(path, p)
        test = flight_tests(path)[8]
    else:
        test = flight_tests()[1]
    duration = test.duration if duration is None else float(duration)
    every = 5 if kind == "hover" else 1
    rows = []
    bar = progress_bar(n, f"Monte Carlo {kind}") if progress else None
    for start in range(0, n, chunk):
        ids = list(range(start, min(n, start + chunk)))
        jobs = [(c, test.reference, i * len(controllers) + k) for i in ids
                for k, c in enumerate(controllers)]
        plist = [plants[i] for i in ids for _ in controllers]
        res = run_batch(jobs, duration, factories, params=plist, seed=seed,
                        substeps=substeps, record_every=every)
        for b, (c, _, _) in enumerate(jobs):
            i = ids[b // len(controllers)]
            pos = res.x[b][:, [0, 1, 2]]
            if kind == "hover":
                err, axes = res.r[b][:, :3] - pos, ("x", "y", "z")
            else:
                err, axes = platform_positions(path, res.t) - pos[:, :2], ("x", "y")
            row = dict(run=i, controller=c, m=plants[i].m,
                       **{f"{k}_{ax}": getattr(plants[i], f"{k}_{ax}")
                          for ax in ("phi", "theta", "psi") for k in ("b0", "a1", "a0")})
            for j, ax in enumerate(axes):
                s = metrics.error_stats(res.t, err[:, j])
                row[f"mean_abs_{ax}"], row[f"max_abs_{ax}"] = s.mean_abs, s.max_abs
            rows.append(row)
        if bar is not None:
            bar.update(len(ids))
    if bar is not None:
        bar.close()
    return pd.DataFrame(rows)
