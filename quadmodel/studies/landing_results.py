"""The committed, seeded landing Monte Carlo of notebook 16.6: its campaigns, and the files
``data/landing/campaigns.csv``, ``turbulence.csv``, ``ensemble.csv.gz`` and ``variants.csv``
that `make landing-results` writes; `ensemble_rates` and `percentile_plant` read the
headline of the ensemble (its 10th-percentile plant).

A campaign is a `landing_campaign.LandingSetup`'s fields (and, in `TURBULENCE_CAMPAIGNS`,
the flight twin's ``ge_turbulence``), flown by `landing_campaign.run_landings`; a file
holds every run of every campaign, one row each, after ``#`` header lines naming the
command, the seed, the runs and the code version. `campaign_runs` gives a campaign's runs
back as `landing_campaign.fly_landings` flew them.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass

import numpy as np
import pandas as pd

from quadmodel.model.parameters import Parameters
from quadmodel.simulation import landing
from quadmodel.studies.calibrate import load_calibrated
from quadmodel.studies.landing_campaign import (CONTROLLERS, SPEEDS, LandingCampaignError,
                                                LandingRuns, LandingSetup, run_landings)
from quadmodel.studies.twin import load_ensemble, load_ensemble_table, load_twin

__all__ = ["CAMPAIGNS", "TURBULENCE_CAMPAIGNS", "ensemble_campaigns", "VARIANTS",
           "variant_plant", "SYSTEMS", "VARIANT_CAMPAIGNS", "ensemble_rates",
           "HEADLINE_PERCENTILE", "percentile_plant", "ensemble_summary", "campaign_tables",
           "write_campaigns",
           "read_campaigns", "campaign_runs", "ROUNDING_ATOL", "MAX_CHANGED_RUNS", "EDGE",
           "EVENTS", "MEASURES", "edge_distance", "SliceComparison", "compare_runs"]

#: The campaigns notebook 16.6 shows, as `LandingSetup` fields: the ch. 16 system at every
#: speed of `SPEEDS`, its take-off and ch. 15's descent (LQ, PID) at Test 8's 0.3 m/s.
CAMPAIGNS = (*({"speed": v} for v in SPEEDS), {"speed": 0.3, "task": "take-off"},
             *({"speed": 0.3, "supervised": False, "controller": c} for c in CONTROLLERS))
#: Notebook 16.6.5: ch. 15's descent (LQ) and the ch. 16 system at 0.3 m/s on the
#: flight twin with these near-ground turbulence strengths (`Parameters.ge_turbulence`).
TURBULENCE_CAMPAIGNS = tuple({"speed": 0.3, "supervised": s, "ge_turbulence": g}
                             for g in (0.0, 1.0, 3.0, 10.0) for s in (False, True))
_KEYS = ("task", "speed", "supervised", "controller", "feedforward", "thrust_compensation",
         "arena")
#: The fields of a campaign that choose its plant rather than its setup (file columns).
_PLANT_KEYS = ("ge_turbulence", "plant", "variant")
#: Notebook 16.6's plant variants: the flight twin with the named additions set back to the
#: report model's values (`Parameters()`), and the plant fitted to Table 14.1 alone (None).
VARIANTS = {"flight twin": (), "without drag": ("drag_lin",),
            "without thrust gain": ("thrust_gain",), "without motor lag": ("motor_tau",),
            "plant of Table 14.1 alone": None}
#: Notebook 16.6's landing systems: the ch. 16 system with its two additions of the
#: identified plant (`LandingSetup.feedforward`, `thrust_compensation`) each left out, and
#: both (the system as first designed, on the plant of Table 14.1 alone).
SYSTEMS = {"ch. 16 system": {},
           "without velocity feed-forward": {"feedforward": False},
           "without thrust compensation": {"thrust_compensation": False},
           "without either": {"feedforward": False, "thrust_compensation": False}}
#: The ch. 16 system at 0.3 m/s on each of `VARIANTS`, and each of `SYSTEMS` on the twin.
VARIANT_CAMPAIGNS = (*({"speed": 0.3, "variant": name} for name in VARIANTS),
                     *({"speed": 0.3, "variant": "flight twin", **fields}
                       for name, fields in SYSTEMS.items() if fields))


def variant_plant(name: str):
    """The plant of `VARIANTS` entry `name` (`Parameters`)."""
    if name not in VARIANTS:
        raise LandingCampaignError(f"variant must be one of {list(VARIANTS)}, got {name!r}")
    if VARIANTS[name] is None:
        return load_calibrated()
    report = Parameters()
    return load_twin().replace(**{k: getattr(report, k) for k in VARIANTS[name]})


def ensemble_campaigns(speed: float = 0.3) -> tuple[dict, ...]:
    """Notebook 16.6.6: the ch. 16 system at `speed` on every plant of the flight twin's
    ensemble (`twin.load_ensemble`; ``plant`` is its row), the plants the flights cannot
    tell apart."""
    return tuple({"speed": speed, "plant": i} for i in range(len(load_ensemble_table())))


def ensemble_rates(path) -> pd.DataFrame:
    """Per plant of an `ensemble_campaigns` file (one row per ensemble row ``plant``):
    ``runs``, ``successes``, ``rate`` and its Wilson 95 % interval ``low``, ``high``
    (`landing.success_rate`)."""
    _, frame = read_campaigns(path)
    if "plant" not in frame:
        raise LandingCampaignError(f"{path} holds no ensemble runs (no plant column): "
                                   "write it from landing_results.ensemble_campaigns()")
    return pd.DataFrame([_rate_row(plant, landing.success_rate(int(runs["success"].sum()),
                                                                len(runs)))
                         for plant, runs in frame.groupby("plant", sort=True)])


def _rate_row(plant, r: landing.SuccessRate) -> dict:
    return dict(plant=int(plant), runs=r.runs, successes=r.successes, rate=r.rate,
                low=r.low, high=r.high)


#: The percentile of the plants a landing claim stands on (issue 19: the 10th).
HEADLINE_PERCENTILE = 10


def percentile_plant(rates: pd.DataFrame, q: float = HEADLINE_PERCENTILE) -> pd.Series:
    """The row of `ensemble_rates` at the `q`-th percentile of the plants' success rates:
    an actual plant, the one ``numpy.percentile(..., method="lower")`` picks (of 53 plants
    the 6th worst for q = 10), ties broken by the lower plant index. ``q`` per cent of the
    plants land less often, the rest at least as often."""
    if not 0 <= q <= 100:
        raise LandingCampaignError(f"q must be a percentile in [0, 100], got {q}")
    value = np.percentile(rates["rate"].to_numpy(), q, method="lower")
    return rates[rates["rate"] == value].sort_values("plant").iloc[0]


def ensemble_summary(setup: LandingSetup, runs: int, seed: int = 0, *, plants=None,
                     executor=None, progress=None) -> tuple[pd.DataFrame, dict]:
    """`runs` seeded landings of `setup` on every plant of `plants` (default the flight
    twin's ensemble, `twin.load_ensemble`), the same seeds on each: the per-plant table of
    `ensemble_rates` and a summary dict with the pooled rate and its Wilson interval, the
    per-plant rates (``plants``) and the 10th-percentile plant (``p10``,
    `percentile_plant`). `progress(k, rate)` is called after each plant."""
    plants = load_ensemble() if plants is None else list(plants)
    rows = []
    for k, q in enumerate(plants):
        r = run_landings(setup, runs, seed, params=q, executor=executor).rate
        rows.append(_rate_row(k, r))
        if progress is not None:
            progress(k, r)
    rates = pd.DataFrame(rows)
    p10 = percentile_plant(rates)
    pooled = landing.success_rate(int(rates["successes"].sum()), int(rates["runs"].sum()))
    return rates, {"task": setup.task, "speed": setup.speed, "controller": setup.controller,
                   "supervised": setup.supervised, "runs_per_plant": int(runs),
                   "rate": pooled.rate, "wilson_low": pooled.low, "wilson_high": pooled.high,
                   "plants": [float(v) for v in rates["rate"]],
                   "p10": {"plant": int(p10["plant"]), "rate": float(p10["rate"]),
                           "wilson_low": float(p10["low"]), "wilson_high": float(p10["high"])}}


def campaign_tables(runs=1000, seed: int = 0, *, executor=None, campaigns=CAMPAIGNS
                    ) -> pd.DataFrame:
    """Every run of every `campaigns` entry (`run_landings`, `runs` seeded by `seed`; an
    entry's ``ge_turbulence`` flies the flight twin with it, its ``plant`` the ensemble's
    plant of that row (`twin.load_ensemble`), its ``variant`` that `variant_plant`; each is
    then a column): one row per run, its setup's task, speed, supervised and controller
    first."""
    ensemble = None
    out = []
    for fields in campaigns:
        fields = dict(fields)
        extra = {k: fields.pop(k) for k in _PLANT_KEYS if k in fields}
        params = None
        if "plant" in extra:
            ensemble = load_ensemble() if ensemble is None else ensemble
            params = ensemble[int(extra["plant"])]
        if "variant" in extra:
            params = variant_plant(extra["variant"])
        if "ge_turbulence" in extra:
            params = (load_twin() if params is None else params).replace(
                ge_turbulence=extra["ge_turbulence"])
        setup = LandingSetup(**fields)
        table = run_landings(setup, runs, seed, params=params, executor=executor).table
        out.append(table.assign(**{k: getattr(setup, k) for k in _KEYS}, **extra))
    frame = pd.concat(out, ignore_index=True)
    keys = [k for k in (*_KEYS, *_PLANT_KEYS) if k in frame]
    return frame[[*keys, *(c for c in frame.columns if c not in keys)]]


def write_campaigns(path, runs=1000, seed: int = 0, *, version: str, executor=None,
                    campaigns=CAMPAIGNS, name: str = "CAMPAIGNS") -> None:
    """`campaign_tables` of `campaigns` (called `name` in the header) as CSV at `path`, after
    ``#`` lines naming the command, the seed, the runs and the code `version` (a git commit)
    that made it. Floats are written round-trip exact: a re-run slice compares bit for bit.
    A `path` ending in ``.gz`` is gzip-compressed, without a time stamp (the same bytes on
    every run)."""
    frame = campaign_tables(runs, seed, executor=executor, campaigns=campaigns)
    head = (f"# landing campaigns of notebook 16.6 (landing_results.{name})\n"
            f"# command: make landing-results (landing_results.write_campaigns)\n"
            f"# seed: {int(seed)}\n# runs: {int(runs)}\n# code version: {version}\n")
    text = head + frame.to_csv(index=False, float_format="%.17g")
    if str(path).endswith(".gz"):
        with open(path, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw,
                                                    mtime=0) as f:
            f.write(text.encode())
    else:
        with open(path, "w") as f:
            f.write(text)


def read_campaigns(path) -> tuple[dict, pd.DataFrame]:
    """The ``#`` header fields (command, seed, runs, code version) and the runs table of a
    `write_campaigns` file (files written before this module existed name
    ``landing_campaign`` in their header; the fields are read the same)."""
    meta = {}
    with (gzip.open(path, "rt") if str(path).endswith(".gz") else open(path)) as f:
        for line in f:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].partition(":")
            meta[key.strip()] = value.strip()
    return meta, pd.read_csv(path, comment="#")


def campaign_runs(path, setup: LandingSetup, ge_turbulence: float | None = None,
                  plant: int | None = None, variant: str | None = None) -> LandingRuns:
    """The runs of `setup` (and `ge_turbulence`, in a file of `TURBULENCE_CAMPAIGNS`, or the
    ensemble's `plant`, in one of `ensemble_campaigns`, or the `variant`, in one of
    `VARIANT_CAMPAIGNS`) in a `write_campaigns` file, as `fly_landings` gave them. A file of
    several strengths, plants or variants needs one: without it a setup's runs would repeat
    once per strength, plant or variant."""
    meta, frame = read_campaigns(path)
    mine = np.ones(len(frame), dtype=bool)
    default = LandingSetup()
    for k in _KEYS:
        if k in frame:
            mine &= (frame[k] == getattr(setup, k)).to_numpy()
        elif getattr(setup, k) != getattr(default, k):
            mine[:] = False         # a file written before the field: its runs are at its default
    for k, wanted in zip(_PLANT_KEYS, (ge_turbulence, plant, variant)):
        if k in frame:
            if wanted is None:
                raise LandingCampaignError(f"{path} holds runs at {k} "
                                           f"{sorted(frame[k].unique().tolist())}: pass {k} "
                                           "to choose one")
            mine &= (frame[k] == wanted).to_numpy()
        elif wanted is not None:
            mine[:] = False
    if not mine.any():
        raise LandingCampaignError(f"{path} holds no runs of {setup}; its campaigns are "
                                   "landing_results.CAMPAIGNS (make landing-results)")
    table = frame[mine].drop(columns=[k for k in (*_KEYS, *_PLANT_KEYS) if k in frame])
    table = table.reset_index(drop=True)
    return LandingRuns(setup, int(meta["seed"]), table)


# ---- Re-flown runs against a committed file, on any machine ------------------------------
# A file re-flies bit for bit on the machine that wrote it (`make landing-results`), in any
# batch split and with any number of workers. Another CPU or BLAS kernel rounds the LQ
# design and the products of each step differently in the last bits; the closed loop
# carries that along, and now and then it moves a discrete event (a supervisor threshold,
# the touchdown sample) by one sample, after which the run's numbers differ for real.

#: [m, m/s, rad, kg] How far a run's measured columns may differ when its events agree.
#: Measured between OpenBLAS's Haswell, SkylakeX and Sandybridge kernels: at most 4e-11
#: (offsets, m); 1e-8 is 250 times that and 1e-7 of the smallest criterion (0.15 m).
ROUNDING_ATOL = 1e-8
#: How many runs of a compared slice may have different events (another touchdown sample,
#: phase, abort count, floor contact, failure or verdict).
MAX_CHANGED_RUNS = 2
#: A run whose verdict flips must sit this close to a criterion's limit (relative distance
#: ``|value / limit - 1|``) in the file or in the re-flight: only a run at an edge may flip.
EDGE = 0.05
#: The columns that are events, and the columns that are measures.
EVENTS = ("success", "failure", "time", "aborts", "floor_contact", "phase")
MEASURES = ("mass", "offset_x", "offset_y", "v_rel_x", "v_rel_y", "v_rel_z", "roll", "pitch")


def edge_distance(table: pd.DataFrame) -> np.ndarray:
    """Per run of a runs table, the relative distance ``|value / limit - 1|`` of the touchdown
    criterion nearest its limit (`landing.judge_touchdown`: pad radius, vertical and
    horizontal speed, tilt, timeout); infinite for a run with nothing to judge (no contact)."""
    t = table
    values = np.column_stack([
        np.hypot(t["offset_x"], t["offset_y"]) / landing.PAD_RADIUS,
        np.abs(t["v_rel_z"]) / landing.MAX_VERTICAL_SPEED,
        np.hypot(t["v_rel_x"], t["v_rel_y"]) / landing.MAX_HORIZONTAL_SPEED,
        np.maximum(np.abs(t["roll"]), np.abs(t["pitch"])) / landing.MAX_TILT,
        t["time"] / landing.TIMEOUT]).astype(float)
    distance = np.abs(values - 1.0)
    return np.where(np.isnan(distance), np.inf, distance).min(axis=1)


@dataclass(frozen=True)
class SliceComparison:
    """A re-flown slice against the same runs of a committed file (`compare_runs`).

    `changed`: runs whose events (`EVENTS`) differ; `flipped`: those whose verdict differs;
    `off_edge`: flipped runs that are not within `EDGE` of a criterion's limit in either;
    `worst`: per measure (`MEASURES`), the largest difference over the runs whose events
    agree; `rate`: the file's success rate with its Wilson interval; `flown_rate` the
    re-flight's."""

    runs: tuple[int, ...]
    changed: tuple[int, ...]
    flipped: tuple[int, ...]
    off_edge: tuple[int, ...]
    worst: dict
    rate: landing.SuccessRate
    flown_rate: float

    def problems(self) -> list[str]:
        """What breaks the cross-machine guarantee (README: "Reproducibility"); empty if
        nothing does."""
        out = [f"{name} differs by {d:.3g} (> {ROUNDING_ATOL:g}) in a run whose events agree"
               for name, d in self.worst.items() if not d <= ROUNDING_ATOL]
        if len(self.changed) > MAX_CHANGED_RUNS:
            out.append(f"{len(self.changed)} runs have other events (at most "
                       f"{MAX_CHANGED_RUNS}): {list(self.changed)}")
        if self.off_edge:
            out.append(f"runs {list(self.off_edge)} flip their verdict without being within "
                       f"{EDGE:.0%} of a criterion's limit")
        if not self.rate.low <= self.flown_rate <= self.rate.high:
            out.append(f"success rate {self.flown_rate:.3f} outside the file's Wilson 95 % "
                       f"interval [{self.rate.low:.3f}, {self.rate.high:.3f}]")
        return out


def _event(column: pd.Series) -> pd.Series:
    """An event column with "none" as NA: in memory it is None or "" (no failure, no phase
    of an unsupervised run), read back from a file an empty field (NaN)."""
    return column.astype(object).where(column.notna() & (column.astype(object) != ""), None)


def compare_runs(committed: pd.DataFrame, flown: pd.DataFrame, T: float = 0.01
                 ) -> SliceComparison:
    """Compare the runs table `flown` (`fly_landings(...).table`) with the same runs of a
    committed file (`committed`, its rows in the same order): events exactly (the touchdown
    time to the sample, `T` [s]), measures to `ROUNDING_ATOL`. The inputs are not modified."""
    if list(committed["run"]) != list(flown["run"]):
        raise LandingCampaignError("the tables hold different runs: compare the same slice "
                                   "(the file's runs in the order fly_landings flew them)")
    a, b = committed.reset_index(drop=True), flown.reset_index(drop=True)
    same = np.ones(len(a), dtype=bool)
    for name in EVENTS:
        x, y = a[name], b[name]
        if name == "time":
            same &= np.isclose(x, y, rtol=0.0, atol=T / 2, equal_nan=True)
        else:
            x, y = _event(x), _event(y)
            same &= ((x == y) | (x.isna() & y.isna())).to_numpy()
    flip = (a["success"] != b["success"]).to_numpy()
    near = np.minimum(edge_distance(a), edge_distance(b)) <= EDGE
    runs = a["run"].to_numpy()
    worst = {}
    for name in MEASURES:
        d = np.abs(a[name].to_numpy(float) - b[name].to_numpy(float))[same]
        both_nan = np.isnan(a[name].to_numpy(float)) & np.isnan(b[name].to_numpy(float))
        worst[name] = float(np.max(np.where(both_nan[same], 0.0, d), initial=0.0))
    successes = int(a["success"].sum())
    return SliceComparison(tuple(map(int, runs)), tuple(map(int, runs[~same])),
                           tuple(map(int, runs[flip])), tuple(map(int, runs[flip & ~near])),
                           worst, landing.success_rate(successes, len(a)),
                           float(b["success"].mean()))
