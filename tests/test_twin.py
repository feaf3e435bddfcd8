"""The flight twin's folds (quadmodel.studies.twin) and `validate`.

The fold logic is tested on synthetic grids (plants whose cells are made, not flown), so
that what picks a plant and what counts as met or reachable is checked exactly; the
disturbance refit and the committed results are checked on the real simulator.
"""

import json

import numpy as np
import pandas as pd
import pytest

from quadmodel import published
from quadmodel.model.parameters import Parameters
from quadmodel.studies import calibrate, twin

KEYS = ["table", "controller", "axis", "direction", "metric"]


def _keys() -> pd.DataFrame:
    rows = pd.DataFrame(published.flight_values())
    rows["direction"] = rows["direction"].fillna("")
    return rows[KEYS + ["value"]].rename(columns={"value": "flight"})


def _plant(i: int, scale: dict, **fields) -> pd.DataFrame:
    """A synthetic grid plant: every cell off by ``scale[(table, controller)]`` tolerances
    (0 when not named)."""
    cells = _keys()
    cells["tolerance"] = 0.1 * cells["flight"].abs() + 0.01
    off = np.array([scale.get((t, c), 0.0) for t, c in zip(cells["table"],
                                                            cells["controller"])])
    cells["simulated"] = cells["flight"] + off * cells["tolerance"]
    cells["error"] = (cells["simulated"] - cells["flight"]).abs()
    cells["within"] = cells["error"] <= cells["tolerance"]
    return cells.assign(plant=i, drag_lin=float(i), **fields)


def test_the_folds_fit_and_judge_the_declared_cells():
    cells = _keys()
    assert len(cells) == 62
    counts = {f: tuple(int(m.sum()) for m in twin.fold_masks(cells, f)) for f in twin.FOLDS}
    # 12 Table 14.1 cells, 25 held-out per controller, 18 of Table 14.2 (PID), 14.3 (LQ).
    assert counts == {"pid-lq": (37, 25), "lq-pid": (37, 25), "tables": (30, 32),
                      "all": (62, 50)}
    for f in ("pid-lq", "lq-pid", "tables"):
        fitted, judged = twin.fold_masks(cells, f)
        assert not (fitted & judged).any(), f"fold {f} judges a cell it fits"
    fitted, judged = twin.fold_masks(cells, "pid-lq")
    assert set(cells.loc[judged, "controller"]) == {"LQ"}
    assert set(cells.loc[fitted & (cells["table"] != "14.1"), "controller"]) == {"PID"}


def test_an_unknown_fold_is_refused_naming_the_folds():
    with pytest.raises(twin.TwinError, match="pid-lq"):
        twin.fold_masks(_keys(), "pid")


def test_the_loss_saturates_at_the_cap_and_charges_a_cell_that_never_settles_the_cap():
    cells = pd.DataFrame({"error": [0.0, 1.0, 2.0, 100.0, np.inf, np.nan],
                          "tolerance": [1.0] * 6})
    assert twin.loss(cells) == pytest.approx(0 + 1 + 4 + 3 * twin.CAP ** 2)


def test_a_fold_picks_the_plant_its_fit_cells_prefer_and_judges_the_other_cells(monkeypatch):
    # Plant 0 meets the PID cells and misses the LQ ones, plant 1 the reverse; both meet
    # Table 14.1. Plant 2 meets every held-out cell but no Table 14.1 cell.
    pid = {("14.2", "PID"): 0.5, ("14.4", "PID"): 0.5, ("ch-14.3", "PID"): 0.5}
    lq = {("14.3", "LQ"): 0.5, ("14.4", "LQ"): 0.5, ("ch-14.3", "LQ"): 0.5}
    miss = lambda d: {k: 2.0 for k in d}                                     # noqa: E731
    grid = pd.concat([_plant(0, {**pid, **miss(lq)}), _plant(1, {**lq, **miss(pid)}),
                      _plant(2, {("14.1", "PID"): 5.0, ("14.1", "LQ"): 5.0})],
                     ignore_index=True)
    flown = []

    def held_out(p, seeds):
        flown.append((p.drag_lin, tuple(seeds)))
        return grid[grid["plant"] == int(p.drag_lin)]
    monkeypatch.setattr(twin.validation, "held_out", held_out)
    base = calibrate.printed_design_parameters(Parameters())
    r = twin.fold_result(grid, "pid-lq", base, replicates=((1, 2), (3, 4), (5, 6)))
    assert r.plant == {"drag_lin": 0.0}
    assert (r.fitted, r.judged, r.within) == (37, 25, 0)
    assert r.within_mean == 0 and r.within_range == (0, 0)
    assert flown == [(0.0, (1, 2)), (0.0, (3, 4)), (0.0, (5, 6))]
    # Reachable: plant 1 meets every LQ cell and Table 14.1; plant 2's hits do not count.
    assert r.reachable == 25
    r = twin.fold_result(grid, "lq-pid", base, replicates=((1, 2),))
    assert (r.plant, r.within, r.reachable) == ({"drag_lin": 1.0}, 0, 25)
    # Fitted to everything, the loss prefers neither of the two: plant 0 comes first.
    r = twin.fold_result(grid, "all", base, replicates=((1, 2),))
    assert (r.plant, r.judged, r.within) == ({"drag_lin": 0.0}, 50, 25)


def test_a_grid_of_no_parameter_is_refused():
    with pytest.raises(twin.TwinError, match="wind"):
        twin.grid_cells(Parameters(), {"wind": (0.0,)}, progress=False)


def test_damaged_fold_results_are_refused_with_the_command_that_regenerates_them(tmp_path):
    bad = tmp_path / "folds.json"
    bad.write_text('{"folds": [{"fold": "all"}]}')
    with pytest.raises(twin.TwinError, match="validate --recompute"):
        twin.load_results(bad)


def test_the_results_round_trip_through_the_files(tmp_path):
    r = twin.FoldResult("tables", {"drag_lin": 0.4}, 30, 32, 9, 8.5, (7, 10), 20, 12.5)
    grid = _plant(0, {})
    twin.write_results(grid, [r], grid_file=tmp_path / "g.csv.gz",
                       folds_file=tmp_path / "f.json")
    assert twin.load_results(tmp_path / "f.json") == [r]
    back = twin.load_grid(tmp_path / "g.csv.gz")
    assert len(back) == 62 and back["within"].sum() == grid["within"].sum()
    assert back["direction"].tolist() == grid["direction"].tolist()


@pytest.mark.slow
def test_the_refit_recovers_the_calibrated_intensities_on_the_calibrated_physics():
    # Same physics, taus and delay as the committed fit, same law: the refit lands near
    # the committed intensities (the committed fit also refines taus, so not exactly).
    p = calibrate.load_calibrated()
    q = twin.refit_disturbances(p.replace(dist_sigma_x=1.0, dist_sigma_y=1.0,
                                          dist_sigma_z=1.0))
    for a in calibrate.AXES:
        assert getattr(q, f"dist_sigma_{a}") == pytest.approx(
            getattr(p, f"dist_sigma_{a}"), rel=0.15), a


def test_validate_prints_every_committed_fold_and_its_json_matches(run_cli):
    results = {r.fold: r for r in twin.load_results()}
    assert list(results) == list(twin.FOLDS)
    text = run_cli("validate")
    assert text.returncode == 0
    lines = text.stdout.splitlines()
    assert [line.split(":")[0] for line in lines[:len(twin.FOLDS)]] == list(twin.FOLDS)
    ablated = twin.load_ablation()
    assert list(ablated["removed"])[0] == "none"
    assert lines[len(twin.FOLDS)].startswith(f"ensemble: {len(twin.load_ensemble())} plants")
    assert lines[len(twin.FOLDS) + 1].startswith("ablation")
    assert len(lines) == len(twin.FOLDS) + 2 + len(ablated)
    doc = json.loads(run_cli("validate", "--json").stdout)
    assert [f["fold"] for f in doc["folds"]] == list(twin.FOLDS)
    for f in doc["folds"]:
        r = results[f["fold"]]
        assert (f["judged"], f["within"], f["reachable"]) == (r.judged, r.within,
                                                              r.reachable)
        assert f["within_range"] == list(r.within_range)
        assert r.within_range[0] <= r.within_mean <= r.within_range[1]
        assert r.within <= r.reachable <= r.judged
        assert f"{r.within} of {r.judged} judged" in text.stdout
    everything = results["all"]
    assert ablated.iloc[0][["PID within", "LQ within"]].sum() == everything.within
    assert doc["ablation"][0]["removed"] == "none" and doc["ablation"][0]["value"] is None
    members = twin.load_ensemble_table()
    assert doc["ensemble"]["plants"] == len(members)
    lo, mid, hi = doc["ensemble"]["spread"]["drag_lin"]
    assert lo == members["drag_lin"].min() <= mid <= hi == members["drag_lin"].max()
    one = json.loads(run_cli("validate", "--fold", "lq-pid", "--json").stdout)
    assert [f["fold"] for f in one["folds"]] == ["lq-pid"]
    assert "14.3 LQ" in one["folds"][0]["fit"] and "14.1" in one["folds"][0]["fit"]


def test_validate_recompute_writes_what_validate_then_reads(run_cli, monkeypatch, tmp_path):
    # The wiring of --recompute with the flying replaced by a synthetic grid.
    grid = pd.concat([_plant(0, {}), _plant(1, {("14.2", "PID"): 2.0})], ignore_index=True)
    monkeypatch.setattr(twin, "GRID_FILE", tmp_path / "grid.csv.gz")
    monkeypatch.setattr(twin, "FOLDS_FILE", tmp_path / "folds.json")
    monkeypatch.setattr(twin, "grid_cells", lambda **kw: grid)
    monkeypatch.setattr(twin.validation, "held_out",
                        lambda p, seeds: grid[grid["plant"] == int(p.drag_lin)])
    ablation = pd.DataFrame([{"removed": "none", "value": float("nan"), "14.1 within": 12,
                              "PID within": 25, "LQ within": 25}])
    monkeypatch.setattr(twin, "ablation", lambda p: ablation)
    monkeypatch.setattr(twin, "ENSEMBLE_FILE", tmp_path / "ensemble.csv")
    monkeypatch.setattr(twin, "loss_noise", lambda p: 1.0)
    monkeypatch.setattr(twin, "ENSEMBLE_CELLS_FILE", tmp_path / "ensemble_cells.csv.gz")
    done = run_cli("validate", "--recompute")
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout and (tmp_path / "grid.csv.gz").is_file()
    doc = json.loads(run_cli("validate", "--json").stdout)
    assert [f["within"] for f in doc["folds"]] == [25, 25, 32, 50]
    assert doc["folds"][0]["plant"] == {"drag_lin": 0.0}
    assert doc["ablation"][0]["PID within"] == 25
    # Plant 1 misses 18 cells by 2 tolerances (loss 72): beyond 2 x the noise of 1.
    assert doc["ensemble"]["plants"] == 1
    assert twin.load_ensemble_table(tmp_path / "ensemble.csv")["plant"].tolist() == [0]
    band = twin.load_ensemble_cells(tmp_path / "ensemble_cells.csv.gz")
    assert band["plant"].unique().tolist() == [0] and len(band) == len(_keys())


def test_validate_workers_without_recompute_is_refused(run_cli):
    done = run_cli("validate", "--workers", "2")
    assert done.returncode != 0 and "--recompute" in done.stderr


def test_the_readme_states_the_committed_fold_results():
    import re
    from pathlib import Path

    readme = " ".join((Path(__file__).resolve().parent.parent / "README.md").read_text()
                      .split())
    r = {x.fold: x for x in twin.load_results()}
    for fold, what in (("pid-lq", "the 25 LQ cells"), ("lq-pid", "the 25 PID cells"),
                       ("tables", "the other 32")):
        f = r[fold]
        said = (f"{f.within} of {what} ({'replicates ' if fold == 'pid-lq' else ''}"
                f"{f.within_range[0]}-{f.within_range[1]}; {f.reachable} reachable)")
        assert said in readme, said
    assert f"{r['all'].within} of {r['all'].judged} in-sample" in readme
    shares = [round(100 * r[f].within_mean / r[f].reachable) for f in ("lq-pid", "pid-lq")]
    assert re.search(rf"LQ flights \({shares[0]} %\) but not from the PID flights "
                     rf"\({shares[1]} %\)", readme)


def test_the_ensemble_candidates_cover_the_box_with_whole_sample_delays():
    a = twin.ensemble_candidates(64, seed=3)
    assert a == twin.ensemble_candidates(64, seed=3) != twin.ensemble_candidates(64, seed=4)
    table = pd.DataFrame(a)
    for k, (lo, hi) in twin.ENSEMBLE_BOX.items():
        assert table[k].between(lo, hi).all(), k
        # A space-filling draw: every quarter of each range holds a candidate.
        assert pd.cut(table[k], np.linspace(lo, hi, 5), include_lowest=True).nunique() == 4
    assert (table["delay_samples"] == table["delay_samples"].round()).all()


def test_the_ensemble_keeps_the_admissible_plants_within_k_noise_of_the_best():
    # Plant 0 is exact; 1 misses 2 cells by 1 tolerance (loss 2); 2 misses 2 cells by 2
    # (loss 8); 3 is exact on the held-out cells but misses Table 14.1.
    grid = pd.concat([_plant(0, {}), _plant(1, {("14.2", "PID"): 0.0}),
                      _plant(2, {}), _plant(3, {("14.1", "PID"): 5.0, ("14.1", "LQ"): 5.0})],
                     ignore_index=True)
    for plant, off in ((1, 1.0), (2, 2.0)):
        rows = grid.index[(grid["plant"] == plant) & (grid["table"] == "14.3")][:2]
        grid.loc[rows, "error"] = off * grid.loc[rows, "tolerance"]
        grid.loc[rows, "within"] = off <= 1.0
    kept = twin.select_ensemble(grid, noise=1.5, k=2.0)             # threshold 3
    assert kept["plant"].tolist() == [0, 1]
    assert kept["delta"].tolist() == pytest.approx([0.0, 2.0])
    assert kept["LQ_within"].tolist() == [25, 25]
    assert twin.select_ensemble(grid, noise=5.0)["plant"].tolist() == [0, 1, 2]
    with pytest.raises(twin.TwinError, match="noise"):
        twin.select_ensemble(grid, noise=0.0)


def test_the_committed_ensemble_is_a_set_of_admissible_plants_in_the_box():
    members = twin.load_ensemble_table()
    plants = twin.load_ensemble()
    assert len(plants) == len(members) >= 2
    for k, (lo, hi) in twin.ENSEMBLE_BOX.items():
        assert members[k].between(lo, hi).all(), k
        assert [getattr(q, k) for q in plants] == pytest.approx(members[k].tolist(), rel=1e-5)
    assert (members["t141_within"] >= 11).all()
    assert members["delta"].is_monotonic_increasing and members["delta"].iloc[0] == 0


def test_a_damaged_ensemble_is_refused_with_the_command_that_regenerates_it(tmp_path):
    bad = tmp_path / "ensemble.csv"
    bad.write_text("# header\nloss,delta\n1,0\n")
    with pytest.raises(twin.TwinError, match="validate --recompute"):
        twin.load_ensemble(bad)


def test_the_scorecard_judges_the_folds_that_validate_prints(run_cli):
    from quadmodel import claims

    doc = json.loads(run_cli("validate", "--json").stdout)
    folds = {f["fold"]: f for f in doc["folds"]}
    computed = claims.COMPUTE["twin-cross-controller"](Parameters())
    for value, spread, fold in zip(computed.value, computed.input_tolerance,
                                   ("pid-lq", "lq-pid")):
        f = folds[fold]
        assert value == pytest.approx(max(0.0, 2 / 3 - f["within_mean"] / f["reachable"]))
        assert spread == pytest.approx((f["within_range"][1] - f["within_range"][0])
                                       / 2 / f["reachable"])
    # The folds are of the report's parameters: for others the scorecard computes none.
    assert claims.COMPUTE["twin-cross-controller"](Parameters().replace(m=0.5)).value == []


def test_the_committed_ensemble_cells_are_the_members_cells():
    members = twin.load_ensemble_table()
    band = twin.load_ensemble_cells()
    assert sorted(band["plant"].unique()) == list(range(len(members)))
    assert (band.groupby("plant").size() == len(_keys())).all()
    # The cells the selection counted: each member's held-out counts are its cells'.
    held = band[band["table"] != "14.1"].groupby(["plant", "controller"])["within"].sum()
    for c in ("PID", "LQ"):
        assert (held.xs(c, level="controller").to_numpy()
                == members[f"{c}_within"].to_numpy()).all(), c


@pytest.mark.slow
def test_one_ensemble_member_reflies_its_committed_cells():
    cells = twin.ensemble_cells(twin.load_ensemble()[:1])
    band = twin.load_ensemble_cells()
    mine = band[band["plant"] == 0].reset_index(drop=True)
    np.testing.assert_allclose(cells["simulated"], mine["simulated"], rtol=1e-5, atol=1e-9)
    assert cells["within"].tolist() == mine["within"].tolist()


def test_the_twin_is_the_all_fold_plant_on_the_calibrated_additions():
    folds = {r.fold: r for r in twin.load_results()}
    q = twin.load_twin()
    for k, v in folds["all"].plant.items():
        assert getattr(q, k) == v
    assert q.dist_tau_y == calibrate.load_calibrated().dist_tau_y != Parameters().dist_tau_y
    heavier = twin.load_twin(base=Parameters().replace(m=0.5), fold="pid-lq")
    assert heavier.m == 0.5 and heavier.thrust_gain == folds["pid-lq"].plant["thrust_gain"]
    with pytest.raises(twin.TwinError, match="fold must be one of"):
        twin.load_twin(fold="some")


@pytest.mark.slow
def test_the_scorecard_flies_each_held_out_cell_on_the_fold_that_never_saw_it():
    # The scorecard's held-out flight entries are the committed grid's cells of the
    # cross-controller fold's plant: the same numbers validate counts.
    from quadmodel import scorecard
    from quadmodel.study_claims import HELD_OUT_FOLD, flight_entry_id

    computed = {r.id: r.computed for r in scorecard.cached_scorecard()}

    grid = twin.load_grid()
    folds = {r.fold: r for r in twin.load_results()}
    for controller, fold in HELD_OUT_FOLD.items():
        chosen = grid
        for k, v in folds[fold].plant.items():
            chosen = chosen[np.isclose(chosen[k], v, rtol=1e-5)]
        _, judged = twin.fold_masks(chosen, fold)
        rows = chosen[judged.to_numpy() & (chosen["controller"] == controller).to_numpy()]
        assert len(rows) == 25
        for _, row in rows.iterrows():
            entry = flight_entry_id(row["table"], controller, row["axis"], row["metric"],
                                    row["direction"])
            assert computed[entry] == pytest.approx(row["simulated"], rel=1e-5), entry
        assert int(rows["within"].sum()) == folds[fold].within
