"""The committed landing Monte Carlo (``data/landing/campaigns.csv`` and ``turbulence.csv``,
`make landing-results`) is what the code flies: a slice re-flown matches it (on the machine
that wrote it bit for bit, elsewhere as `landing_results.compare_runs` allows: the same
events, measures within rounding, at most a few runs changed and only at a criterion's
edge), and its header names the command, seed and code version."""

from pathlib import Path

import pandas as pd
import pytest

from quadmodel.simulation import landing
from quadmodel.studies import landing_campaign as LC
from quadmodel.studies import landing_results as LR
from quadmodel.studies.twin import load_twin

RESULTS = Path(__file__).resolve().parent.parent / "data" / "landing" / "campaigns.csv"
#: A run's row does not depend on its batch (`tests/test_landing_batches.py`), so any
#: slice of the file re-flies alone: these lie inside `run_landings`'s chunks
#: of `LC.CHUNK` and hold runs whose final phase did depend on the batch before (0.3 m/s
#: run 722, ge_turbulence 1 run 289: their batches ended before their settle time did).
SLICES = {"0.3 m/s": range(700, 750), "take-off": range(100, 150), "turbulence": range(270, 300),
          "ch. 15 LQ": range(400, 430)}


def labels(table: pd.DataFrame) -> pd.DataFrame:
    """`table` with "no failure" as None: it is None in memory (object or string dtype) and
    an empty field in the file (NaN when read)."""
    t = table.copy()
    t["failure"] = t["failure"].astype(object).where(t["failure"].notna(), None)
    return t


@pytest.fixture(scope="module")
def campaigns():
    return LR.read_campaigns(RESULTS)


def test_header_names_command_seed_and_version(campaigns):
    meta, table = campaigns
    assert meta["seed"] == "0" and meta["runs"] == "1000"
    assert "make landing-results" in meta["command"] and meta["code version"]
    assert len(table) == len(LR.CAMPAIGNS) * 1000


@pytest.mark.parametrize("fields, name", [(LR.CAMPAIGNS[2], "0.3 m/s"),
                                          (LR.CAMPAIGNS[5], "take-off"),
                                          (LR.CAMPAIGNS[6], "ch. 15 LQ")],
                         ids=["0.3 m/s", "take-off", "ch. 15 LQ"])
def test_a_reflown_slice_matches_the_file(campaigns, fields, name):
    _, table = campaigns
    setup, runs = LC.LandingSetup(**fields), SLICES[name]
    mine = table[(table.task == setup.task) & (table.speed == setup.speed)
                 & (table.supervised == setup.supervised)
                 & (table.controller == setup.controller)].iloc[runs.start:runs.stop]
    flown = LC.fly_landings(setup, runs, 0).table
    mine = mine[list(flown.columns)].reset_index(drop=True)
    assert mine["run"].tolist() == list(runs)
    assert LR.compare_runs(mine, flown).problems() == []
    # The slice holds successes, so touchdown measures are compared, not only failure events.
    assert flown["success"].any()


def test_campaign_runs_is_the_file_slice_of_one_setup(campaigns):
    runs = LR.campaign_runs(RESULTS, LC.LandingSetup(speed=0.3, supervised=False))
    assert len(runs.table) == 1000 and runs.seed == 0
    assert runs.table["run"].tolist() == list(range(1000))
    with pytest.raises(LC.LandingCampaignError, match="make landing-results"):
        LR.campaign_runs(RESULTS, LC.LandingSetup(speed=0.25))
    with pytest.raises(LC.LandingCampaignError, match="no runs"):
        LR.campaign_runs(RESULTS, LC.LandingSetup(speed=0.3), 1.0)
    # The turbulence file holds each setup once per strength: one must be chosen.
    with pytest.raises(LC.LandingCampaignError, match="pass ge_turbulence"):
        LR.campaign_runs(RESULTS.parent / "turbulence.csv", LC.LandingSetup(speed=0.3))


def test_the_turbulence_file_reflies():
    path = RESULTS.parent / "turbulence.csv"
    meta, table = LR.read_campaigns(path)
    assert meta["seed"] == "0" and meta["runs"] == "300" and meta["code version"]
    assert len(table) == len(LR.TURBULENCE_CAMPAIGNS) * int(meta["runs"])
    setup, g, tail = LC.LandingSetup(speed=0.3), 1.0, SLICES["turbulence"]
    runs = LR.campaign_runs(path, setup, g)
    flown = LC.fly_landings(setup, tail, 0,
                            params=load_twin().replace(ge_turbulence=g)).table
    mine = runs.table.iloc[tail.start:tail.stop].reset_index(drop=True)
    assert mine["run"].tolist() == list(tail)
    assert LR.compare_runs(mine, flown).problems() == []


@pytest.mark.slow
@pytest.mark.parametrize("name", ["campaigns.csv", "campaigns.csv.gz"])
def test_write_campaigns_round_trips_through_read_and_campaign_runs(tmp_path, name):
    path, fields = tmp_path / name, LR.CAMPAIGNS[2]
    LR.write_campaigns(path, 3, 5, version="abc1234", campaigns=(fields,))
    if name.endswith(".gz"):          # compressed without a time stamp: the same bytes again
        again = tmp_path / f"again-{name}"
        LR.write_campaigns(again, 3, 5, version="abc1234", campaigns=(fields,))
        assert again.read_bytes() == path.read_bytes()
    meta, table = LR.read_campaigns(path)
    assert meta == {"landing campaigns of notebook 16.6 (landing_results.CAMPAIGNS)": "",
                    "command": "make landing-results (landing_results.write_campaigns)",
                    "seed": "5", "runs": "3", "code version": "abc1234"}
    assert len(table) == 3
    setup = LC.LandingSetup(**fields)
    runs, flown = LR.campaign_runs(path, setup), LC.fly_landings(setup, 3, 5).table
    assert runs.seed == 5
    pd.testing.assert_frame_equal(labels(runs.table), labels(flown), check_exact=True)


# --- the comparison itself: what it lets through and what it catches ---------------------

def _table(n=20):
    """A runs table of `n` clean landings, well inside every criterion."""
    return pd.DataFrame({
        "run": range(n), "mass": 0.4, "success": True, "failure": None, "time": 8.0,
        "offset_x": 0.02, "offset_y": -0.01, "v_rel_x": 0.05, "v_rel_y": 0.0, "v_rel_z": 0.3,
        "roll": 0.01, "pitch": 0.0, "aborts": 0, "floor_contact": False, "phase": "motors off"})


def test_identical_runs_compare_exactly_and_inputs_stay():
    a = _table()
    before = a.copy()
    c = LR.compare_runs(a, a.copy())
    assert c.problems() == [] and c.changed == () and set(c.worst.values()) == {0.0}
    pd.testing.assert_frame_equal(a, before)


def test_rounding_passes_and_a_real_difference_is_caught():
    a, b = _table(), _table()
    b["offset_x"] += 1e-11                       # what another BLAS kernel gives
    assert LR.compare_runs(a, b).problems() == []
    b.loc[3, "v_rel_z"] += 1e-6                  # a change of the physics, not rounding
    assert any("v_rel_z differs" in p for p in LR.compare_runs(a, b).problems())


def test_a_file_read_back_compares_equal_to_memory(tmp_path):
    a = _table().assign(phase="")                # unsupervised: no phase, no failure
    a.to_csv(tmp_path / "t.csv", index=False)
    assert LR.compare_runs(pd.read_csv(tmp_path / "t.csv"), a).problems() == []


def test_changed_events_are_counted_and_flips_must_be_at_an_edge():
    a, b = _table(), _table()
    b.loc[[1, 2], "time"] += 0.01                # touchdown one sample later, twice
    c = LR.compare_runs(a, b)
    assert c.changed == (1, 2) and c.problems() == []
    b.loc[5, "aborts"] = 1
    assert any("3 runs have other events" in p for p in LR.compare_runs(a, b).problems())
    a, b = _table(), _table()
    a.loc[7, "offset_x"], b.loc[7, "offset_x"] = 0.149, 0.151   # at the pad's rim
    b.loc[7, ["success", "failure"]] = [False, "missed pad"]
    assert LR.compare_runs(a, b).off_edge == () and LR.compare_runs(a, b).problems() == []
    b.loc[9, ["success", "failure"]] = [False, "missed pad"]    # run 9 is nowhere near it
    c = LR.compare_runs(a, b)
    assert c.flipped == (7, 9) and c.off_edge == (9,)
    assert any("flip their verdict" in p for p in c.problems())


def test_the_rate_must_stay_inside_the_files_interval():
    a = _table(20)
    b = a.copy()
    b.loc[:, ["success", "failure"]] = [False, "timeout"]
    assert any("outside the file's Wilson" in p for p in LR.compare_runs(a, b).problems())


def test_different_runs_are_refused():
    with pytest.raises(LC.LandingCampaignError, match="different runs"):
        LR.compare_runs(_table(5), _table(6))


def test_the_scorecard_reads_ch_15_from_the_file_at_the_default_plant(campaigns):
    # The file's ch. 15 campaigns are the scorecard's runs (re-flown in slices above).
    from quadmodel import claims
    from quadmodel.model.parameters import Parameters

    computed = claims.COMPUTE["ch-15-landings"](Parameters())
    _, table = campaigns
    for c, rate in zip(("LQ", "PID"), computed.value):
        runs = table[(table.task == "land") & (table.speed == 0.3) & ~table.supervised
                     & (table.controller == c)]
        assert len(runs) == 1000 and rate == runs["success"].mean()


def test_the_ensemble_file_holds_every_plant_and_a_slice_reflies():
    from quadmodel.studies import twin

    path = RESULTS.parent / "ensemble.csv.gz"
    meta, table = LR.read_campaigns(path)
    n = len(twin.load_ensemble_table())
    assert meta["runs"] == "1000" and meta["code version"]
    assert sorted(table["plant"].unique()) == list(range(n)) and len(table) == 1000 * n
    setup, plant, runs = LC.LandingSetup(speed=0.3), 7, range(980, 1000)
    mine = LR.campaign_runs(path, setup, plant=plant).table.iloc[runs.start:runs.stop]
    flown = LC.fly_landings(setup, runs, 0, params=twin.load_ensemble()[plant]).table
    mine = mine[list(flown.columns)].reset_index(drop=True)
    assert mine["run"].tolist() == list(runs)
    assert LR.compare_runs(mine, flown).problems() == []
    with pytest.raises(LC.LandingCampaignError, match="pass plant"):
        LR.campaign_runs(path, setup)


def test_the_variants_file_holds_every_variant_and_a_slice_reflies():
    path = RESULTS.parent / "variants.csv"
    meta, table = LR.read_campaigns(path)
    assert meta["runs"] == "200" and meta["code version"]
    assert list(dict.fromkeys(table["variant"])) == list(LR.VARIANTS)
    setup, runs = LC.LandingSetup(speed=0.3), range(190, 200)
    mine = LR.campaign_runs(path, setup, variant="without drag").table.iloc[190:200]
    flown = LC.fly_landings(setup, runs, 0, params=LR.variant_plant("without drag")).table
    assert LR.compare_runs(mine[list(flown.columns)].reset_index(drop=True),
                           flown).problems() == []
    assert LR.variant_plant("without drag").drag_lin == 0 < LR.variant_plant("flight twin").drag_lin
    with pytest.raises(LC.LandingCampaignError, match="variant must be one of"):
        LR.variant_plant("no such plant")


def test_the_tenth_percentile_plant_is_an_actual_plant_from_below(tmp_path):
    """53 plants: the 6th worst (numpy's "lower" percentile), ties to the lower index."""
    rows = []
    for plant in range(53):
        fails = {7: 5, 3: 4, 40: 3, 11: 2, 12: 2, 30: 1, 31: 1}.get(plant, 0)
        rows += [dict(task="land", plant=plant, success=i >= fails) for i in range(20)]
    path = tmp_path / "ensemble.csv"
    path.write_text("# seed: 0\n" + pd.DataFrame(rows).to_csv(index=False))
    rates = LR.ensemble_rates(path)
    assert list(rates["plant"]) == list(range(53)) and set(rates["runs"]) == {20}
    # Worst first: 7, 3, 40, 11, 12, then 30 and 31 tie (19/20): the 6th worst is 30.
    pick = LR.percentile_plant(rates)
    assert pick["plant"] == 30 and pick["rate"] == 0.95
    assert pick["low"] == pytest.approx(landing.success_rate(19, 20).low)
    assert LR.percentile_plant(rates, 0)["plant"] == 7
    with pytest.raises(LC.LandingCampaignError, match="percentile in"):
        LR.percentile_plant(rates, 110)


def test_a_file_without_plants_is_not_read_as_an_ensemble():
    with pytest.raises(LC.LandingCampaignError, match="no ensemble runs"):
        LR.ensemble_rates(RESULTS)


def test_the_scorecards_headline_is_the_committed_ensembles_tenth_percentile_plant():
    from quadmodel import study_claims
    from quadmodel.model.parameters import Parameters

    pick = LR.percentile_plant(LR.ensemble_rates(RESULTS.parent / "ensemble.csv.gz"))
    got = study_claims.ENTRIES["ch-16-landings-p10"](Parameters())
    assert got.value == pytest.approx([max(0.0, 0.99 - pick["rate"]),
                                        max(0.0, 0.98 - pick["low"])])
