"""The flight twin's physics judged on what its fit never saw: folds of the ch. 14 cells.

The calibrated plant (`calibrate`) is fitted to Table 14.1 alone and meets few held-out
cells (`validation`). The physics a hover cannot show (drag, the in-flight collective-to-
thrust gain, latency) moves the steps, sines and tracking of Tables 14.2-14.4 and the ch.
14.3 lags. This module searches that physics on a grid, with the Table 14.1 disturbances
re-fitted for every candidate (one vehicle flew both controllers, so one plant explains
both), and judges each candidate on declared folds:

- ``pid-lq``: fitted to Table 14.1 and the PID's held-out cells, judged on the LQ's;
- ``lq-pid``: the reverse;
- ``tables``: fitted to Tables 14.1 and 14.2, judged on 14.3, 14.4 and the ch. 14.3 lags;
- ``all``: fitted to everything, judged in-sample (an upper bound, not evidence).

The loss of a plant on a set of cells is in tolerance units: ``sum min((error /
tolerance)^2, CAP^2)``, the held-out tolerance of `published.flight_tolerance`, and 20 %
for a Table 14.1 cell (the rule of the calibration's scorecard entries); a cell the plant
cannot meet at all (a settling time that never settles) costs `CAP`^2, so that no single
unreachable cell decides the fit.

The disturbance refit (`refit_disturbances`) is the calibration's response-surface law,
flown for the candidate: per axis ``sqrt(floor^2 + (sigma / SIGMA_UNIT)^2 (unit^2 -
floor^2))`` from a hover without and one with the unit intensity (the correlation times
and the delay of the candidate), sigma by least squares on the axis's 4 log residuals.
Then the candidate's Table 14.1 cells are flown at the fitted sigma. Candidates are flown
`CHUNK` at a time, their hovers in one batch (`calibrate.fly_hovers_many`): every plant flies
the same runs, and a run's numbers do not depend on its batch, so the results are those of
one plant at a time, in about half the time.

A fold's result: the plant of least loss on its fit cells, how many judged cells it meets
(on the grid's seeds, and over `REPLICATES` other seed sets: mean and range), and how many
judged cells are reachable (met by at least one admissible grid plant: one that meets
Table 14.1 within one cell of the grid's best). The fold's plant is admissible too.

The ensemble (`select_ensemble`) is the set of plants the flights cannot tell apart, drawn
by rejection as in approximate Bayesian computation with a uniform prior on `ENSEMBLE_BOX`:
`ENSEMBLE_CANDIDATES` candidates of a scrambled Sobol sequence, each with its disturbances
re-fitted, kept when admissible and when their loss on all 62 cells is within `ENSEMBLE_K`
standard deviations of the best one's (`loss_noise`: the loss's spread over seed sets).
Rejection needs no likelihood, which capped tolerances read off plots do not give; the
threshold is the loss's own seed noise, the resolution of four seeded flights.
Deterministic: every flight is seeded.
"""

from __future__ import annotations

import itertools
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import Parameters
from quadmodel.studies import calibrate, validation

__all__ = ["TwinError", "FOLDS", "CAP", "GRID", "REPLICATES", "TABLE_14_1_TOLERANCE",
           "fit_labels", "fold_masks", "refit_disturbances", "refit_many", "plant_cells",
           "plants_cells", "CHUNK", "grid_point", "grid_points", "grid_cells", "loss",
           "FoldResult", "fold_result", "folds", "ABLATION", "ablation", "fold_plant",
           "GRID_FILE", "FOLDS_FILE", "write_results", "load_grid", "load_results",
           "load_ablation", "ENSEMBLE_BOX", "ENSEMBLE_CANDIDATES", "ENSEMBLE_SEED",
           "ENSEMBLE_K", "ensemble_candidates", "loss_noise", "select_ensemble",
           "ENSEMBLE_FILE", "write_ensemble", "load_ensemble_table", "load_ensemble",
           "ENSEMBLE_CELLS_FILE", "members_cells", "ensemble_cells", "write_ensemble_cells",
           "load_ensemble_cells", "load_twin", "RESULT_FILES", "recompute", "ensemble_plant"]

#: fold -> (tables and controllers fitted, tables and controllers judged), as
#: ``(table, controller)`` pairs; "*" is any controller.
FOLDS = {
    "pid-lq": ({("14.1", "*"), ("14.2", "PID"), ("14.4", "PID"), ("ch-14.3", "PID")},
               {("14.3", "LQ"), ("14.4", "LQ"), ("ch-14.3", "LQ")}),
    "lq-pid": ({("14.1", "*"), ("14.3", "LQ"), ("14.4", "LQ"), ("ch-14.3", "LQ")},
               {("14.2", "PID"), ("14.4", "PID"), ("ch-14.3", "PID")}),
    "tables": ({("14.1", "*"), ("14.2", "PID")},
               {("14.3", "LQ"), ("14.4", "*"), ("ch-14.3", "*")}),
    "all": ({("14.1", "*"), ("14.2", "PID"), ("14.3", "LQ"), ("14.4", "*"), ("ch-14.3", "*")},
            {("14.2", "PID"), ("14.3", "LQ"), ("14.4", "*"), ("ch-14.3", "*")}),
}
#: A cell's loss saturates at CAP tolerances.
CAP = 3.0
#: Table 14.1 cells: within 20 % of the flown value (the calibration's rule).
TABLE_14_1_TOLERANCE = 0.20
#: The physics searched (field -> values); the rest of the plant is the calibrated one.
GRID = {"drag_lin": (0.0, 0.2, 0.4, 0.8), "thrust_gain": (0.35, 0.45, 0.6, 0.8, 1.0),
        "delay_samples": (0.0, 12.0), "motor_tau": (0.0, 0.04)}
#: Seed sets of the replicate flights of a fold's plant (the grid flies validation.SEEDS).
REPLICATES = ((4, 5, 6, 7), (8, 9, 10, 11), (12, 13, 14, 15))
_KEYS = ["table", "controller", "axis", "direction", "metric"]


class TwinError(QuadmodelError):
    """A fold, grid or cell table the twin's search cannot use."""


def fit_labels(fold: str) -> list[str]:
    """The fitted set of `fold` as sorted labels: ``"14.1"``, ``"14.2 PID"``, ..."""
    return sorted(f"{t} {c}" if c != "*" else t for t, c in FOLDS[fold][0])


def fold_masks(cells: pd.DataFrame, fold: str) -> tuple[pd.Series, pd.Series]:
    """Boolean masks (fitted, judged) of the rows of `cells` (columns table, controller)
    for `fold` (a key of `FOLDS`)."""
    if fold not in FOLDS:
        raise TwinError(f"fold must be one of {list(FOLDS)}, got {fold!r}")

    def member(pairs):
        return pd.Series([(t, c) in pairs or (t, "*") in pairs
                          for t, c in zip(cells["table"], cells["controller"])], cells.index)
    fitted, judged = FOLDS[fold]
    return member(fitted), member(judged)


def refit_disturbances(p: Parameters, seeds=calibrate.SEEDS) -> Parameters:
    """`p` with its x, y, z disturbance intensities [N] re-fitted to Table 14.1 for its own
    physics, correlation times and delay: the calibration's law (`calibrate.fit_intensity`)
    on two hovers of `p`, without disturbance and at `calibrate.SIGMA_UNIT`."""
    return refit_many([p], seeds)[0]


def refit_many(plants: list[Parameters], seeds=calibrate.SEEDS) -> list[Parameters]:
    """`refit_disturbances` of each of `plants`, their hovers flown in one batch
    (`calibrate.fly_hovers_many`: the same numbers, in a fraction of the time)."""
    flown = calibrate.targets().set_index(["controller", "axis", "metric"])["flown"]
    sig = {f"dist_sigma_{a}": 0.0 for a in calibrate.AXES}
    unit = {k: calibrate.SIGMA_UNIT for k in sig}
    hovers = calibrate.fly_hovers_many([q.replace(**sig) for q in plants]
                                       + [q.replace(**unit) for q in plants], seeds)
    means = [h.groupby(["controller", "axis", "metric"])["value"].mean() for h in hovers]
    out = []
    for q, floor, at_unit in zip(plants, means[:len(plants)], means[len(plants):]):
        fitted = {}
        for a in calibrate.AXES:
            rows = [k for k in flown.index if k[1] == a]
            f, u, y = (np.array([m[k] for k in rows]) for m in (floor, at_unit, flown))
            fitted[f"dist_sigma_{a}"] = calibrate.fit_intensity(f, u, y)[0]
        out.append(q.replace(**fitted))
    return out


def plant_cells(p: Parameters, seeds=validation.SEEDS) -> pd.DataFrame:
    """The 62 cells of plant `p` (Table 14.1 flown on the calibration's seeds, the 50
    held-out cells of `validation.held_out` on `seeds`): keys (table, controller, axis,
    direction, metric), simulated, flight, tolerance, error, within."""
    return plants_cells([p], seeds)[0]


def plants_cells(plants: list[Parameters], seeds=validation.SEEDS) -> list[pd.DataFrame]:
    """`plant_cells` of each of `plants`, their Table 14.1 hovers flown in one batch and
    their held-out tests in one batch per test duration (`validation.held_out_many`)."""
    flown = calibrate.targets()
    out = []
    for hovers, held in zip(calibrate.fly_hovers_many(plants, calibrate.SEEDS),
                            validation.held_out_many(plants, seeds)):
        t141 = calibrate.hover_cells(hovers, flown).rename(columns={"flown": "flight"})
        t141 = t141.assign(table="14.1", direction="",
                           tolerance=TABLE_14_1_TOLERANCE * t141["flight"])
        t141["error"] = (t141["simulated"] - t141["flight"]).abs()
        t141["within"] = t141["error"] <= t141["tolerance"] + 1e-12
        cols = _KEYS + ["simulated", "flight", "tolerance", "error", "within"]
        out.append(pd.concat([t141[cols], held[cols]], ignore_index=True))
    return out


def loss(cells: pd.DataFrame) -> float:
    """``sum min((error / tolerance)^2, CAP^2)`` over `cells` (module docstring)."""
    e = (cells["error"] / cells["tolerance"]).to_numpy(dtype=float)
    return float(np.sum(np.minimum(np.nan_to_num(np.abs(e), nan=np.inf), CAP) ** 2))


#: Plants flown per task of `grid_cells` and `ensemble_cells`: their hovers share a batch,
#: whose cost grows far slower than its size (measured: 8 hovers 2.1 s, 96 hovers 7.9 s).
CHUNK = 8


def grid_point(base: Parameters, physics: dict, plant: int) -> pd.DataFrame:
    """One grid plant: `base` with `physics`, its disturbances re-fitted
    (`refit_disturbances`), and its 62 cells (`plant_cells`), with ``plant``, the physics
    and the fitted intensities as columns."""
    return grid_points(base, [physics], plant)[0]


def grid_points(base: Parameters, points: list[dict], first: int) -> list[pd.DataFrame]:
    """`grid_point` of each of `points`, numbered from `first`, flown together."""
    plants = refit_many([base.replace(**physics) for physics in points])
    out = []
    for i, (physics, p, cells) in enumerate(zip(points, plants, plants_cells(plants))):
        fitted = {k: getattr(p, k) for k in ("dist_sigma_x", "dist_sigma_y", "dist_sigma_z")}
        out.append(cells.assign(plant=first + i, **physics, **fitted))
    return out


def grid_cells(base: Parameters | None = None, grid: dict | None = None, *,
               points: list[dict] | None = None, executor=None, progress: bool = True
               ) -> pd.DataFrame:
    """`grid_point` of every plant of `grid` (default `GRID`; fields of `base`, default
    the calibrated plant), or of the explicit `points` (dicts of fields) when given, on
    `executor` when given (a ``concurrent.futures`` executor; every flight is seeded, so
    the table is the same either way), one row per (plant, cell), ``plant`` numbering the
    points (the grid's in `itertools.product` order)."""
    base = calibrate.load_calibrated() if base is None else base
    grid = GRID if grid is None else grid
    if points is None:
        points = [dict(zip(grid, map(float, values)))
                  for values in itertools.product(*grid.values())]
    bad = sorted({k for q in points for k in q} - set(Parameters.__dataclass_fields__))
    if bad:
        raise TwinError(f"grid names no parameter(s) {bad}; see Parameters")
    start = time.perf_counter()
    chunks = [(points[i:i + CHUNK], i) for i in range(0, len(points), CHUNK)]
    if executor is None:
        pending = (grid_points(base, part, i) for part, i in chunks)
    else:
        pending = (f.result() for f in [executor.submit(grid_points, base, part, i)
                                        for part, i in chunks])
    frames = []
    for part in pending:
        frames += part
        if progress:
            print(f"twin: plants {len(frames)}/{len(points)} "
                  f"({time.perf_counter() - start:.0f} s)", file=sys.stderr, flush=True)
    return pd.concat(frames, ignore_index=True)


@dataclass(frozen=True)
class FoldResult:
    """One fold: its `plant` (the grid's fields and fitted intensities), the number of
    `fitted` and `judged` cells, judged cells `within` tolerance on the grid's seeds and
    over the replicate seed sets (`within_mean`, `within_range`), and how many judged cells
    are `reachable`."""

    fold: str
    plant: dict
    fitted: int
    judged: int
    within: int
    within_mean: float
    within_range: tuple[int, int]
    reachable: int
    loss: float


def _fields(columns) -> list[str]:
    # The columns that are plant parameters: a grid point's physics and fitted intensities.
    return [c for c in columns if c in Parameters.__dataclass_fields__]


def _admissible(cells: pd.DataFrame) -> tuple[pd.Series, pd.Index]:
    """Table 14.1 cells within tolerance per plant of `cells`, and the admissible plants:
    those within one cell of the best plant's count."""
    t141 = cells[cells["table"] == "14.1"].groupby("plant")["within"].sum()
    return t141, t141[t141 >= t141.max() - 1].index


def fold_result(cells: pd.DataFrame, fold: str, base: Parameters | None = None,
                replicates=None) -> FoldResult:
    """`FoldResult` of `fold` on the grid `cells` (of `grid_cells`): the admissible plant
    of least `loss` on the fit cells, flown again on each seed set of `replicates`
    (default `REPLICATES`)."""
    base = calibrate.load_calibrated() if base is None else base
    replicates = REPLICATES if replicates is None else replicates
    one = cells[cells["plant"] == cells["plant"].iloc[0]]
    fit_mask, judged_mask = fold_masks(one, fold)
    fit_keys = set(map(tuple, one.loc[fit_mask, _KEYS].to_numpy()))
    judged_keys = set(map(tuple, one.loc[judged_mask, _KEYS].to_numpy()))
    key = pd.Series(list(map(tuple, cells[_KEYS].to_numpy())), cells.index)
    # The fold's plant is the admissible plant of least loss; a judged cell is reachable
    # when some admissible plant meets it.
    _, admissible = _admissible(cells)
    fit_rows = cells[key.isin(fit_keys) & cells["plant"].isin(admissible)]
    losses = fit_rows.groupby("plant").apply(loss, include_groups=False)
    best = int(losses.idxmin())
    row = cells[cells["plant"] == best].iloc[0]
    physics = {k: float(row[k]) for k in _fields(cells.columns)}
    p = base.replace(**physics)
    judged = key.isin(judged_keys)
    within = int(cells[(cells["plant"] == best) & judged]["within"].sum())
    reach = cells[judged & cells["plant"].isin(admissible)].groupby(_KEYS)["within"].any()
    counts = [int(validation.held_out(p, seeds).set_index(_KEYS).loc[list(judged_keys),
                                                                     "within"].sum())
              for seeds in replicates]
    return FoldResult(fold, physics, len(fit_keys),
                      len(judged_keys), within, float(np.mean(counts)),
                      (min(counts), max(counts)), int(reach.sum()), float(losses[best]))


def folds(cells: pd.DataFrame, base: Parameters | None = None) -> list[FoldResult]:
    """`fold_result` of every fold of `FOLDS`."""
    return [fold_result(cells, f, base) for f in FOLDS]


#: The effects the ablation removes from the fitted plant, each to its value in the
#: report's model (``Parameters()``).
ABLATION = ("drag_lin", "thrust_gain", "delay_samples", "motor_tau")


def ablation(p: Parameters, effects=ABLATION) -> pd.DataFrame:
    """Each effect of `effects` that `p` has, removed from it (set to its ``Parameters()``
    value, the disturbances re-fitted to Table 14.1, `refit_disturbances`), and `p`: one
    row per plant (``removed``: the field, "none" for `p`; ``value``: its value in `p`),
    with the Table 14.1 cells within 20 % (of 12) and the held-out cells within tolerance
    per controller (of 25)."""
    defaults = Parameters()
    rows = []
    present = [e for e in effects if getattr(p, e) != getattr(defaults, e)]
    names = ("none", *present)
    plants = [p, *refit_many([p.replace(**{n: getattr(defaults, n)}) for n in present])]
    for name, cells in zip(names, plants_cells(plants)):
        held = cells[cells["table"] != "14.1"].groupby("controller")["within"].sum()
        rows.append({"removed": name,
                     "value": float("nan") if name == "none" else float(getattr(p, name)),
                     "14.1 within": int(cells.loc[cells["table"] == "14.1", "within"].sum()),
                     **{f"{c} within": int(held.get(c, 0)) for c in ("PID", "LQ")}})
    return pd.DataFrame(rows)


def fold_plant(result: FoldResult, base: Parameters | None = None) -> Parameters:
    """The plant of a fold's result: `base` (default the calibrated plant) with its fields."""
    base = calibrate.load_calibrated() if base is None else base
    return base.replace(**result.plant)


# --- the ensemble: the plants the flights cannot tell apart ---------------------------------
#: The box the ensemble is drawn from (field -> (low, high)): around the ``all`` fold's
#: plant, wide enough that its edges are rejected (drag 0.2 and 0.8 N s/m are, on the grid).
ENSEMBLE_BOX = {"drag_lin": (0.25, 0.6), "thrust_gain": (0.2, 0.7),
                "delay_samples": (0.0, 12.0), "motor_tau": (0.0, 0.06)}
#: Candidates drawn (a scrambled Sobol sequence, a power of 2: even cover of the box) and
#: its seed.
ENSEMBLE_CANDIDATES = 128
ENSEMBLE_SEED = 18
#: A candidate is kept when its loss on every cell is within this many standard deviations
#: of the loss's seed-to-seed noise (`loss_noise`) of the best plant's.
ENSEMBLE_K = 2.0


def ensemble_candidates(n: int = ENSEMBLE_CANDIDATES, seed: int = ENSEMBLE_SEED,
                        box: dict | None = None) -> list[dict]:
    """`n` candidate plants' physics drawn from `box` (default `ENSEMBLE_BOX`) by a
    scrambled Sobol sequence of `seed`; the delay rounded to whole samples (the simulator
    delays by whole samples)."""
    from scipy.stats import qmc

    box = ENSEMBLE_BOX if box is None else box
    unit = qmc.Sobol(len(box), scramble=True, seed=seed).random(n)
    lo, hi = (np.array([b[i] for b in box.values()]) for i in (0, 1))
    values = qmc.scale(unit, lo, hi)
    out = []
    for row in values:
        q = dict(zip(box, map(float, row)))
        if "delay_samples" in q:
            q["delay_samples"] = float(round(q["delay_samples"]))
        out.append(q)
    return out


def loss_noise(p: Parameters, seed_sets=None) -> float:
    """The seed-to-seed standard deviation of plant `p`'s `loss` on all 62 cells: the
    held-out cells flown on `validation.SEEDS` and each set of `REPLICATES` (default)."""
    seed_sets = [validation.SEEDS, *REPLICATES] if seed_sets is None else seed_sets
    losses = [loss(plant_cells(p, seeds=s)) for s in seed_sets]
    return float(np.std(losses, ddof=1))


def select_ensemble(cells: pd.DataFrame, noise: float, k: float = ENSEMBLE_K
                    ) -> pd.DataFrame:
    """The plants of `cells` (of `grid_cells`) that meet Table 14.1 within one cell of the
    best and whose `loss` on every cell is within ``k * noise`` of the least: one row per
    plant with its fields, ``loss``, ``delta`` (over the least), ``t141_within`` and the
    held-out cells ``PID_within``, ``LQ_within``, sorted by loss."""
    if not (np.isfinite(noise) and noise > 0):
        raise TwinError(f"the loss noise must be a positive number, got {noise!r}")
    t141, admissible = _admissible(cells)
    ok = cells[cells["plant"].isin(admissible)]
    losses = ok.groupby("plant").apply(loss, include_groups=False)
    fields = cells.groupby("plant")[_fields(cells.columns)].first()
    held = (cells[cells["table"] != "14.1"].groupby(["plant", "controller"])["within"].sum()
            .unstack("controller"))
    table = fields.loc[losses.index].assign(
        loss=losses, delta=losses - losses.min(), t141_within=t141.loc[losses.index],
        PID_within=held.loc[losses.index, "PID"], LQ_within=held.loc[losses.index, "LQ"])
    keep = table[table["delta"] <= k * noise].sort_values("loss")
    return keep.reset_index()


#: The committed search (computed output of `python -m quadmodel validate --recompute`).
GRID_FILE = calibrate.CALIBRATED.parent / "twin_grid.csv.gz"
FOLDS_FILE = calibrate.CALIBRATED.parent / "twin_folds.json"
ENSEMBLE_FILE = calibrate.CALIBRATED.parent / "twin_ensemble.csv"
ENSEMBLE_CELLS_FILE = calibrate.CALIBRATED.parent / "twin_ensemble_cells.csv.gz"


def write_ensemble(members: pd.DataFrame, noise: float, candidates: int,
                   path=ENSEMBLE_FILE) -> None:
    """Write the ensemble (`select_ensemble`) as CSV under a header saying how it was drawn."""
    from quadmodel import files

    header = (f"# COMPUTED OUTPUT - do not edit; python -m quadmodel validate --recompute "
              f"(quadmodel/studies/twin.py)\n"
              f"# The flight twin's ensemble: {len(members)} of {candidates} candidates "
              f"(scrambled Sobol, seed {ENSEMBLE_SEED}) from the box {ENSEMBLE_BOX}, each with "
              f"the Table 14.1 disturbances re-fitted, kept when Table 14.1 is met within one "
              f"cell of the best and the loss on all 62 cells is within {ENSEMBLE_K:g} x "
              f"{noise:.4g} (its seed-to-seed standard deviation) of the least.\n")
    # Every digit: the plants loaded back (`load_ensemble`) are the plants that were flown.
    files.write_text(path, header + members.to_csv(index=False, float_format="%.17g"))


def load_ensemble_table(path=ENSEMBLE_FILE) -> pd.DataFrame:
    """The committed ensemble, one row per plant (`write_ensemble`)."""
    try:
        table = pd.read_csv(path, comment="#")
    except (OSError, ValueError) as exc:
        raise TwinError(f"{path}: cannot read the ensemble ({exc}); regenerate it with "
                        "python -m quadmodel validate --recompute") from None
    if table.empty or not _fields(table.columns):
        raise TwinError(f"{path}: no plants; regenerate it with python -m quadmodel "
                        "validate --recompute")
    return table


def load_ensemble(path=ENSEMBLE_FILE, base: Parameters | None = None) -> list[Parameters]:
    """The ensemble's plants: `base` (default the calibrated plant) with each row's fields."""
    base = calibrate.load_calibrated() if base is None else base
    table = load_ensemble_table(path)
    names = _fields(table.columns)
    return [base.replace(**{k: float(row[k]) for k in names})
            for _, row in table.iterrows()]


#: The files `recompute` writes (`make calibrate`, `validate --recompute`).
RESULT_FILES = (GRID_FILE, FOLDS_FILE, ENSEMBLE_FILE, ENSEMBLE_CELLS_FILE)


def recompute(executor=None, progress: bool = True) -> None:
    """Fly the grid, the folds, the ablation and the ensemble, and write `RESULT_FILES`."""
    cells = grid_cells(executor=executor, progress=progress)
    results = folds(cells)
    everything = fold_plant(next(r for r in results if r.fold == "all"))
    write_results(cells, results, ablation(everything), GRID_FILE, FOLDS_FILE)
    candidates = ensemble_candidates()
    drawn = grid_cells(points=candidates, executor=executor, progress=progress)
    noise = loss_noise(everything)
    members = select_ensemble(drawn, noise)
    write_ensemble(members, noise, len(candidates), ENSEMBLE_FILE)
    write_ensemble_cells(members_cells(drawn, members), ENSEMBLE_CELLS_FILE)


def ensemble_plant(k: int, path=ENSEMBLE_FILE) -> Parameters:
    """Plant `k` of the ensemble (`load_ensemble`); `TwinError` names the rows there are."""
    plants = load_ensemble(path)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < len(plants):
        raise TwinError(f"plant must be a row of the flight twin's ensemble, 0 to "
                        f"{len(plants) - 1}, got {k!r}")
    return plants[int(k)]


def members_cells(drawn: pd.DataFrame, members: pd.DataFrame) -> pd.DataFrame:
    """The cells of the ensemble's `members` (`select_ensemble`) out of the candidates'
    `drawn` cells (`grid_cells`), ``plant`` renumbered to the member's row: what
    `ensemble_cells` flies again from the file, without flying."""
    rows = {int(p): i for i, p in enumerate(members["plant"])}
    kept = drawn[drawn["plant"].isin(list(rows))]
    cols = [*_KEYS, "simulated", "flight", "tolerance", "error", "within"]
    kept = kept.assign(plant=kept["plant"].map(rows)).sort_values("plant", kind="stable")
    return kept[cols + ["plant"]].reset_index(drop=True)


def ensemble_cells(plants: list[Parameters], executor=None) -> pd.DataFrame:
    """The 62 cells (`plant_cells`) of each of `plants` (the committed ensemble,
    `load_ensemble`), one row per (plant, cell), ``plant`` its row in the ensemble file; on
    `executor` when given (every flight is seeded: the same table either way)."""
    chunks = [plants[i:i + CHUNK] for i in range(0, len(plants), CHUNK)]
    if executor is None:
        frames = [frame for part in chunks for frame in plants_cells(part)]
    else:
        frames = [frame for f in [executor.submit(plants_cells, part) for part in chunks]
                  for frame in f.result()]
    return pd.concat([frame.assign(plant=i) for i, frame in enumerate(frames)],
                     ignore_index=True)


def write_ensemble_cells(cells: pd.DataFrame, path=ENSEMBLE_CELLS_FILE) -> None:
    """Write `ensemble_cells` as gzip-compressed CSV, atomically."""
    import gzip

    from quadmodel import files

    files.write_bytes(path, gzip.compress(cells.to_csv(index=False, float_format="%.6g")
                                          .encode(), mtime=0))


def load_ensemble_cells(path=ENSEMBLE_CELLS_FILE) -> pd.DataFrame:
    """The committed ensemble's cells (`write_ensemble_cells`): the band of predictions
    the flights cannot narrow, one row per (plant, cell)."""
    try:
        return pd.read_csv(path, keep_default_na=False, dtype={"direction": str})
    except (OSError, ValueError) as exc:
        raise TwinError(f"{path}: cannot read the ensemble's cells ({exc}); regenerate "
                        "them with python -m quadmodel validate --recompute") from None


def write_results(cells: pd.DataFrame, results: list[FoldResult],
                  ablated: pd.DataFrame | None = None, grid_file=GRID_FILE,
                  folds_file=FOLDS_FILE) -> None:
    """Write the grid's cells (CSV, gzip), the fold results and the `ablation` of the
    ``all`` fold's plant (JSON) atomically."""
    # NaN is not JSON: the ablation's "none" row has no removed value.
    import gzip
    from dataclasses import asdict

    from quadmodel import files

    files.write_bytes(grid_file, gzip.compress(cells.to_csv(index=False, float_format="%.6g")
                                               .encode(), mtime=0))
    doc = {"note": "COMPUTED OUTPUT - do not edit; python -m quadmodel validate --recompute "
                   "(quadmodel/studies/twin.py)",
           "grid": {k: list(v) for k, v in GRID.items()}, "replicates": list(REPLICATES),
           "folds": [asdict(r) for r in results],
           "ablation": [] if ablated is None else [
               {k: (None if isinstance(v, float) and np.isnan(v) else v)
                for k, v in row.items()} for row in ablated.to_dict("records")]}
    files.write_text(folds_file, files.dumps_json(doc) + "\n")


def _document(folds_file) -> dict:
    import json

    try:
        return json.loads(Path(folds_file).read_text())
    except (OSError, ValueError) as exc:
        raise TwinError(f"{folds_file}: cannot read the fold results ({exc}); regenerate "
                        "them with python -m quadmodel validate --recompute") from None


def load_grid(grid_file=GRID_FILE) -> pd.DataFrame:
    """The committed grid's cells (`write_results`), one row per (plant, cell) as
    `grid_cells` gives them (an empty direction stays "", not NaN)."""
    try:
        return pd.read_csv(grid_file, keep_default_na=False, dtype={"direction": str})
    except (OSError, ValueError) as exc:
        raise TwinError(f"{grid_file}: cannot read the grid ({exc}); regenerate it with "
                        "python -m quadmodel validate --recompute") from None


def load_ablation(folds_file=FOLDS_FILE) -> pd.DataFrame:
    """The committed `ablation` of the ``all`` fold's plant (`write_results`)."""
    rows = _document(folds_file).get("ablation")
    if not rows:
        raise TwinError(f"{folds_file}: no ablation; regenerate it with python -m quadmodel "
                        "validate --recompute")
    return pd.DataFrame(rows).astype({"value": float})


def load_results(folds_file=FOLDS_FILE) -> list[FoldResult]:
    """The committed fold results (`write_results`)."""
    doc = _document(folds_file)
    try:
        return [FoldResult(**{**r, "within_range": tuple(r["within_range"])})
                for r in doc["folds"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise TwinError(f"{folds_file}: cannot read the fold results ({exc}); regenerate "
                        "them with python -m quadmodel validate --recompute") from None


def load_twin(base: Parameters | None = None, fold: str = "all",
              folds_file=FOLDS_FILE) -> Parameters:
    """The flight twin: `base` (default `Parameters()`) with the calibrated additions
    (`calibrate.load_calibrated`) and the physics and refitted disturbances of `fold`'s
    committed plant. With ``fold="all"`` (fitted to all 62 cells) it is the committed
    default plant of every study beyond the report (landing, LQG); ``pid-lq`` and
    ``lq-pid`` give the plants that never saw the other controller's flights."""
    if fold not in FOLDS:
        raise TwinError(f"fold must be one of {list(FOLDS)}, got {fold!r}")
    results = {r.fold: r for r in load_results(folds_file)}
    if fold not in results:
        raise TwinError(f"{folds_file}: no result for fold {fold!r}; regenerate the folds "
                        "with python -m quadmodel validate --recompute")
    return fold_plant(results[fold], calibrate.load_calibrated(base=base))
