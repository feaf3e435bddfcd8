"""The computed side of the printed claims of ch. 14-16 that the studies answer
(`quadmodel.studies`): the flight cells of Tables 14.1-14.4 and the ch. 14.3 lags on the
flight twin, ch. 15's landing attempt, the ch. 16 system's goals and the flight
twin's goal. `ENTRIES` maps their ids to functions of the parameters returning
`Computed`; `quadmodel.claims` joins them into `COMPUTE`."""

from __future__ import annotations

from typing import Callable

import pandas as pd

from quadmodel.memo import memo
from quadmodel.computed import Computed
from quadmodel.model.parameters import Parameters
from quadmodel.published import DATA

__all__ = ["HELD_OUT_FOLD", "flight_entry_id", "LANDING_GOALS", "LANDING_RESULTS",
           "TWIN_CROSS_GOAL", "ENTRIES"]


# --- ch. 14: the flight twin (quadmodel.studies.twin) against the flights ------------------
# Table 14.1 entries are flown on the twin, the committed default plant, fitted to every ch.
# 14 cell (evidence "calibrated"). Each held-out cell of Tables 14.2-14.4 and the ch. 14.3
# lags is flown on the plant of the cross-controller fold that never saw it (evidence
# "independent"): the PID's on the ``lq-pid`` plant (fitted to Table 14.1 and the LQ's
# cells), the LQ's on the ``pid-lq`` plant. Plants are `p` with the twin's additions.

#: controller -> the fold whose plant never saw its held-out cells
HELD_OUT_FOLD = {"PID": "lq-pid", "LQ": "pid-lq"}


def flight_entry_id(table: str, controller: str, axis: str, metric: str,
                    direction: str = "") -> str:
    """The scorecard id of one ch. 14 flight cell, e.g. ``flight-14.2-PID-x-positive-rise``."""
    parts = ["flight", table, controller, axis, direction, metric.replace("_abs", "")
             .replace("_time", "")]
    return "-".join(x for x in parts if x)


@memo(4, copy=True)
def _hover_cells(p: Parameters) -> pd.DataFrame:
    from quadmodel.studies import calibrate, twin

    return calibrate.calibrated_cells(twin.load_twin(base=p))


def _hover_entry(controller: str, axis: str, metric: str) -> Callable[[Parameters], Computed]:
    def compute(p: Parameters) -> Computed:
        cells = _hover_cells(p).set_index(["controller", "axis", "metric"])
        return Computed(float(cells.loc[(controller, axis, metric), "simulated"]))
    return compute


@memo(8, copy=True)
def _held_out_cells(p: Parameters, fold: str) -> pd.DataFrame:
    from quadmodel.studies import twin, validation

    return validation.held_out(twin.load_twin(base=p, fold=fold)).set_index(
        ["table", "controller", "axis", "direction", "metric"])


def _held_out_entry(key: tuple) -> Callable[[Parameters], Computed]:
    def compute(p: Parameters) -> Computed:
        from quadmodel.studies import inconsistency, twin

        fold = HELD_OUT_FOLD[key[1]]
        reason = inconsistency.unreachable(key, twin.load_twin(base=p, fold=fold))
        return Computed(float(_held_out_cells(p, fold).loc[key, "simulated"]),
                        inconsistent=reason)
    return compute


def _flight_entries() -> dict[str, Callable[[Parameters], Computed]]:
    from quadmodel.published import flight_values

    out = {}
    for row in flight_values():
        key = (row["table"], row["controller"], row["axis"], row["direction"], row["metric"])
        entry_id = flight_entry_id(key[0], key[1], key[2], key[4], key[3])
        out[entry_id] = (_hover_entry(key[1], key[2], key[4]) if key[0] == "14.1"
                         else _held_out_entry(key))
    return out


#: The committed landing Monte Carlo of notebook 16.6 (`make landing-results`, seed 0,
#: 1000 runs per campaign; tests/test_landing_results.py re-flies slices bit for bit).
LANDING_RESULTS = DATA / "landing" / "campaigns.csv"


def _landing_rate(setup, p: Parameters):
    """`landing.SuccessRate` of `setup`'s 1000 runs of seed 0 on the flight twin of `p`:
    read from `LANDING_RESULTS` at the default plant (the same runs), else flown. Raises
    `LandingCampaignError` for a plant whose mass spread cannot fly."""
    from quadmodel.studies import landing_campaign
    from quadmodel.studies.landing_results import campaign_runs
    from quadmodel.studies.twin import load_twin

    if p == Parameters():
        return campaign_runs(LANDING_RESULTS, setup).rate
    return landing_campaign.run_landings(setup, 1000, 0, params=load_twin(base=p)).rate


@memo(4)      # the file at the default plant, else 2000 simulated landings
def _ch15_landings(p: Parameters) -> Computed:
    """The success rate of ch. 15's attempt, LQ and PID: 1000 seeded descents each of the
    printed controller onto the moving platform without landing logic
    (`landing_campaign.LandingSetup(supervised=False)`) on the flight twin
    (`_landing_rate`); the input tolerance is each rate's distance to its Wilson 95 % lower
    bound (the Monte Carlo's own uncertainty)."""
    from quadmodel.studies import landing_campaign

    rates, spread = [], []
    for controller in ("LQ", "PID"):
        setup = landing_campaign.LandingSetup(speed=0.3, supervised=False,
                                              controller=controller)
        try:
            rate = _landing_rate(setup, p)
        except landing_campaign.LandingCampaignError:
            # Parameters whose +-10 % masses cannot hover fly no landing: nothing computed
            # (an empty result, which the scorecard shows as deviating, max error None).
            return Computed([])
        rates.append(rate.rate)
        spread.append(rate.rate - rate.low)
    return Computed(rates, spread)


#: The ch. 16 system's goals (issue 12, section 5; no printed value exists): success at
#: 0.3 m/s and the lower bound of its Wilson 95 % interval, at 0.5 m/s, of the take-off.
LANDING_GOALS = {"0.3": (0.99, 0.98), "0.5": (0.95,), "take-off": (1.0,),
                 "p10": (0.99, 0.98)}
#: The committed landings over the flight twin's ensemble (notebook 16.6.6, 1000 per plant).
ENSEMBLE_RESULTS = DATA / "landing" / "ensemble.csv.gz"


@memo(4)      # the file at the default plant, else 3000 simulated landings
def _ch16_rates(p: Parameters) -> dict | None:
    """`landing.SuccessRate` of each `LANDING_GOALS` key (`_landing_rate`); None for a
    plant whose mass spread cannot fly (a broken results file raises, it is not "not
    computed")."""
    from quadmodel.studies import landing_campaign as lc

    keys = {"0.3": lc.LandingSetup(speed=0.3), "0.5": lc.LandingSetup(speed=0.5),
            "take-off": lc.LandingSetup(speed=0.3, task="take-off")}
    try:
        return {key: _landing_rate(s, p) for key, s in keys.items()}
    except lc.LandingCampaignError:
        return None


def _ensemble_headline(p: Parameters) -> Computed:
    """How far the ensemble's 10th-percentile plant (`landing_results.percentile_plant` of
    `ENSEMBLE_RESULTS`) falls short of the goal at 0.3 m/s (`LANDING_GOALS` "p10"):
    ``max(0, goal - rate)`` and of its Wilson lower bound; the input tolerance is the rate's
    distance to that bound. The ensemble is of the report's parameters: for others none is
    computed (its 53,000 landings take about half an hour)."""
    from quadmodel.studies.landing_results import ensemble_rates, percentile_plant

    if p != Parameters():
        return Computed([])
    r = percentile_plant(ensemble_rates(ENSEMBLE_RESULTS))
    short = [max(0.0, g - m) for g, m in zip(LANDING_GOALS["p10"], (r["rate"], r["low"]))]
    return Computed(short, [float(r["rate"] - r["low"]), 0.0])


def _ch16_goal(key: str) -> Callable[[Parameters], Computed]:
    """How far the ch. 16 system falls short of its goal (`LANDING_GOALS`): ``max(0, goal
    - rate)`` (and for 0.3 m/s of the Wilson lower bound), so meeting or beating the goal
    is 0; the input tolerance is the rate's distance to its Wilson lower bound (the Monte
    Carlo's own uncertainty), none on the bound itself."""
    def compute(p: Parameters) -> Computed:
        rates = _ch16_rates(p)
        if rates is None:                   # masses the parameters cannot fly: none computed
            return Computed([])
        r = rates[key]
        measured = (r.rate, r.low)[:len(LANDING_GOALS[key])]
        short = [max(0.0, g - m) for g, m in zip(LANDING_GOALS[key], measured)]
        spread = [r.rate - r.low, 0.0][:len(short)]
        return Computed(short, spread) if len(short) > 1 else Computed(short[0], spread[0])
    return compute


#: The flight twin's goal across controllers (issue 18; no printed value exists): the share
#: of the reachable held-out cells met, replicate mean, fitted on one controller's flights
#: and judged on the other's.
TWIN_CROSS_GOAL = 2.0 / 3.0


def _twin_cross_controller(p: Parameters) -> Computed:
    """How far the flight twin's cross-controller folds (``pid-lq``, ``lq-pid`` of
    `quadmodel.studies.twin`) fall short of `TWIN_CROSS_GOAL`: ``max(0, goal - within_mean
    / reachable)`` each, from the committed folds (`validate --recompute`); the input
    tolerance is half the replicate range over the reachable cells. The folds are of the
    report's parameters: for others none is computed (they take about 15 minutes)."""
    from quadmodel.studies import twin

    if p != Parameters():
        return Computed([])
    folds = {r.fold: r for r in twin.load_results()}
    picked = [folds["pid-lq"], folds["lq-pid"]]
    short = [max(0.0, TWIN_CROSS_GOAL - r.within_mean / r.reachable) for r in picked]
    spread = [0.5 * (r.within_range[1] - r.within_range[0]) / r.reachable for r in picked]
    return Computed(short, spread)


ENTRIES: dict[str, Callable[[Parameters], Computed]] = {
    **_flight_entries(),
    "ch-15-landings": _ch15_landings,
    "ch-16-landings-0.3": _ch16_goal("0.3"),
    "ch-16-landings-0.5": _ch16_goal("0.5"),
    "ch-16-take-off": _ch16_goal("take-off"),
    "ch-16-landings-p10": _ensemble_headline,
    "twin-cross-controller": _twin_cross_controller,
}
