"""Held-out validation of the calibrated plant: Tables 14.2-14.4 and the ch. 14.3 lags, which
the calibration on Table 14.1 (`quadmodel.studies.calibrate`) never sees.

`held_out` flies Tests 3-6 and 8 of Appendix A.4 (as `campaign.run_campaign` does: battery
from full, ch. 1.3 Vicon noise, true-position metrics, platform path seed 0, simulate seed
14) for one plant over several seeds and gives the median of each printed cell over the
seeds: the flight is one draw of the disturbed vehicle, the median the model's prediction
of it. Seed ``s`` runs Test ``n`` with controller ``c`` at run index
``campaign.run_index(n, c) + 100 s``, so seed 0 is the scorecard's campaign run for run.
A settling time that never settles within its 15-s window counts as infinite in the median.

Tolerance rule (`published.flight_tolerance`, the same for every held-out cell): the flight's
own variability where the report shows it, half the spread between the two printed
siblings of the cell (positive and negative step of the same axis, Tables 14.2-14.3; x and
y of the same controller, Table 14.4 and the ch. 14.3 lags), and at least 20 % of the
printed value (the reading of a plot, "found through inspection", ch. 14).

`ablation` counts the held-out cells each plant meets: idealised; + measured noise; +
latency; + drag; + disturbances; the calibrated set; all (`ablation_plants`).

`gain_diagnosis` is a diagnosis, not a validation: it flies the step tests with the
printed gains scaled (PID position loops, LQ integral gains ``K_i``) to measure how rise
and overshoot move with the gains, the test of the hypothesis that the flown gains were
not the printed ones (ch. 15: the LQ integral action was hand-tuned after the design).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from quadmodel.memo import memo
from quadmodel import published
from quadmodel.control import lq
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import platform
from quadmodel.simulation.scenarios import CONTROLLERS, FlightRun, make_controllers, run_batch
from quadmodel.studies.campaign import (FLIGHT_VICON_VARIANCE, Campaign, flight_tests,
                                        run_index, side_by_side, sine_table, step_table,
                                        table_14_4)

__all__ = ["TESTS", "SEEDS", "SEED", "HELD_OUT_TABLES", "fly", "fly_many",
           "held_out", "held_out_many", "cell_key",
           "within_tolerance", "ablation_plants", "ablation", "PID_POSITION_GAINS",
           "gain_diagnosis"]

#: The held-out tests: steps (3-5), sinusoids (6), platform tracking (8).
TESTS = (3, 4, 5, 6, 8)
SEEDS = (0, 1, 2, 3)
#: `simulate`'s seed (the scorecard's flight campaign uses 14 too).
SEED = 14
HELD_OUT_TABLES = ("14.2", "14.3", "14.4", "ch-14.3")


def fly(p: Parameters, seeds=SEEDS, *, noise: bool = True, path_seed: int = 0,
        design: lq.Design | None = None, tests=TESTS, base: Parameters | None = None
        ) -> list[Campaign]:
    """One `Campaign` of `tests` per seed for the plant `p` (controllers designed for
    `design`, default the printed design for `p` without its additions; the PID's gains
    those of `base`, default `p` without its additions).
    One `simulate` call per test duration for all seeds and controllers."""
    return fly_many([p], seeds, noise=noise, path_seed=path_seed, design=design, tests=tests,
                    base=base)[0]


def fly_many(plants: list[Parameters], seeds=SEEDS, *, noise: bool = True,
             path_seed: int = 0, design: lq.Design | None = None, tests=TESTS,
             base: Parameters | None = None) -> list[list[Campaign]]:
    """`fly` of each of `plants`, all in one `simulate` call per test duration: every plant
    flies the same runs (common random numbers; a run's numbers do not depend on its
    batch, so each plant's campaigns are those `fly` gives it alone). Without `base`, the
    plants must share their printed design (one batch has one set of controllers)."""
    from quadmodel.studies.calibrate import common_design

    common = common_design(plants)        # also when `base` is given: one design flies all
    base = base if base is not None else common
    design = design if design is not None else lq.design(base)
    qs = [q.replace(vicon_variance=FLIGHT_VICON_VARIANCE) for q in plants]
    path = platform.random_path(platform.DURATION_TEST8, path_seed, T=qs[0].T)
    defs = flight_tests(path)
    factories = make_controllers(base, design)
    groups: dict[float, list[int]] = {}
    for n in tests:
        groups.setdefault(defs[n].duration, []).append(n)
    runs: list[dict[int, dict]] = [{s: {} for s in seeds} for _ in qs]
    for duration, numbers in sorted(groups.items(), reverse=True):
        keys = [(k, s, n, c) for k in range(len(qs)) for s in seeds for n in numbers
                for c in CONTROLLERS]
        jobs = [(c, defs[n].reference, run_index(n, c) + 100 * s) for _, s, n, c in keys]
        res = run_batch(jobs, duration, factories, params=[qs[k] for k, *_ in keys],
                        seed=SEED, noise=noise)
        for b, (k, s, n, c) in enumerate(keys):
            runs[k][s][(n, c)] = FlightRun(n, c, res.t, res.x[b], res.y[b], res.u[b],
                                           res.r[b])
    settings = dict(seed=SEED, noise=noise, path_seed=path_seed)
    flown = {n: defs[n] for n in tests}
    return [[Campaign({key: mine[s][key] for key in sorted(mine[s])}, flown, path,
                      settings | {"seeds_index": s}) for s in seeds] for mine in runs]


_KEYS = ["table", "controller", "axis", "direction", "metric"]


def _cells(c: Campaign) -> pd.DataFrame:
    tables = [step_table(c), sine_table(c), table_14_4(c)]
    return pd.concat([side_by_side(t) for t in tables], ignore_index=True)


def _median_cells(seeds, campaigns: list[Campaign]) -> pd.DataFrame:
    per_seed = [_cells(c).assign(seed=s) for s, c in zip(seeds, campaigns)]
    cells = pd.concat(per_seed, ignore_index=True)
    cells["simulated"] = cells["simulated"].astype(float).fillna(np.inf)
    out = cells.groupby(_KEYS, sort=False).agg(
        simulated=("simulated", "median"), lo=("simulated", "min"),
        hi=("simulated", "max"), flight=("flight", "first"), unit=("unit", "first"),
        qualifier=("qualifier", "first")).reset_index()
    out["tolerance"] = [published.flight_tolerance(*k) for k in
                        out[_KEYS].itertuples(index=False)]
    out["error"] = (out["simulated"] - out["flight"]).abs()
    out["within"] = np.isfinite(out["simulated"]) & (out["error"] <= out["tolerance"] + 1e-12)
    return out


@memo(16, copy=True)
def _held_out(p: Parameters, seeds: tuple, noise: bool) -> pd.DataFrame:
    return _median_cells(seeds, fly(p, seeds, noise=noise))


def held_out_many(plants: list[Parameters], seeds=SEEDS, *, noise: bool = True
                  ) -> list[pd.DataFrame]:
    """`held_out` of each of `plants`, flown together (`fly_many`): the same tables."""
    seeds = tuple(seeds)
    return [_median_cells(seeds, c) for c in fly_many(plants, seeds, noise=noise)]


def held_out(p: Parameters, seeds=SEEDS, *, noise: bool = True) -> pd.DataFrame:
    """The 50 held-out cells for plant `p`: keys (table, controller, axis, direction,
    metric), ``simulated`` (median over `seeds`; inf when most seeds never settle), ``lo`` /
    ``hi`` (range over the seeds), ``flight``, ``tolerance`` (the rule of the module
    docstring), ``error`` and ``within``. Memoised per (plant, seeds, noise): a copy."""
    return _held_out(p, tuple(seeds), bool(noise))


def cell_key(table: str, controller: str, axis: str, metric: str, direction: str = ""
             ) -> tuple:
    """The key of one held-out cell, as the rows of `held_out` and ``flight_tables.csv``."""
    return (table, controller, axis, direction, metric)


def within_tolerance(cells: pd.DataFrame) -> pd.Series:
    """Held-out cells within tolerance per controller (of `held_out`'s rows)."""
    return cells.groupby("controller")["within"].sum()


def ablation_plants(calibrated: Parameters) -> dict[str, tuple[Parameters, bool]]:
    """The plants of the ablation, ``name -> (parameters, Vicon noise on)``: idealised (no
    noise, no additions); + measured noise (ch. 1.3 Vicon precision); + latency (the
    calibrated delay and motor lag); + drag (assumption: ``drag_lin = |I_f|``, the
    model's vertical inflow damping of eq. 3.27, the one translational damping the model
    has; in-plane drag is not identifiable from Table 14.1); + disturbances (the calibrated
    ones); calibrated (noise, delay, disturbances: the scorecard's plant); all (calibrated
    + drag)."""
    base = Parameters()
    latency = {k: getattr(calibrated, k) for k in ("delay_samples", "motor_tau")}
    dist = {k: getattr(calibrated, k) for k in Parameters.__dataclass_fields__
            if k.startswith("dist_")}
    drag = {"drag_lin": abs(float(base.If))}
    return {"idealised": (base, False), "+ measured noise": (base, True),
            "+ latency": (base.replace(**latency), True),
            "+ drag": (base.replace(**drag), True),
            "+ disturbances": (base.replace(**dist), True),
            "calibrated": (calibrated, True),
            "all": (calibrated.replace(**drag), True)}


def ablation(calibrated: Parameters, seeds=SEEDS) -> pd.DataFrame:
    """Held-out cells within tolerance per plant (`ablation_plants`) and controller, of
    how many; one row per plant."""
    rows = []
    for name, (p, noise) in ablation_plants(calibrated).items():
        cells = held_out(p, seeds, noise=noise)
        n = within_tolerance(cells)
        total = cells.groupby("controller").size()
        rows.append(dict(plant=name, **{f"{c} within": int(n[c]) for c in CONTROLLERS},
                         **{f"{c} cells": int(total[c]) for c in CONTROLLERS}))
    return pd.DataFrame(rows).set_index("plant")


#: The PID's position-loop gains (Table 10.1) that `gain_diagnosis` scales.
PID_POSITION_GAINS = tuple(f"pid_{k}_{a}" for k in ("kp", "ki") for a in "xyz")


def gain_diagnosis(p: Parameters, factors, seeds=(0,)) -> pd.DataFrame:
    """Diagnosis, not validation: Tests 3-5 flown on plant `p` with the printed gains
    scaled by each of `factors` (the PID's `PID_POSITION_GAINS`, the LQ's integral gains
    ``K_i`` of eq. 11.71; the rest of each design as printed). One row per (factor,
    controller, axis, direction, metric) of rise time and overshoot: ``simulated`` (median
    over `seeds`), ``flight``, and ``toward`` (the scaled gains' cell closer to the flight
    than the printed gains' cell, for factor != 1)."""
    from quadmodel.studies.calibrate import printed_design_parameters

    base = printed_design_parameters(p)
    printed = lq.design(base)
    frames = []
    for k in sorted(set(float(f) for f in factors) | {1.0}):
        pid = base.replace(**{g: k * getattr(base, g) for g in PID_POSITION_GAINS})
        design = replace(printed, Ki=k * printed.Ki)
        runs = fly(p, seeds, design=design, tests=(3, 4, 5), base=pid)
        cells = pd.concat([side_by_side(step_table(c)).assign(seed=s)
                           for s, c in zip(seeds, runs)], ignore_index=True)
        cells = cells[cells["metric"].isin(["rise_time", "overshoot"])]
        frames.append(cells.groupby(_KEYS[1:], sort=False).agg(
            simulated=("simulated", "median"), flight=("flight", "first"))
            .reset_index().assign(factor=k))
    out = pd.concat(frames, ignore_index=True)
    ref = out[out["factor"] == 1.0].set_index(_KEYS[1:])["simulated"]
    at_one = ref.reindex(pd.MultiIndex.from_frame(out[_KEYS[1:]])).to_numpy()
    out["toward"] = ((out["simulated"] - out["flight"]).abs() < (at_one - out["flight"]).abs())
    out.loc[out["factor"] == 1.0, "toward"] = False
    return out[["factor"] + _KEYS[1:] + ["simulated", "flight", "toward"]]
