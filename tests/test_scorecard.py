import json
import subprocess
import sys

import numpy as np
import pytest

from quadmodel.studies import campaign
from quadmodel import claims, published, scorecard
from quadmodel.__main__ import main
from quadmodel.control import lq
from quadmodel.model.parameters import Parameters


@pytest.fixture(scope="module")
def rows():
    return scorecard.scorecard()


def test_every_entry_gives_its_expected_verdict(rows):
    wrong = [(r.id, r.verdict, r.expected) for r in rows if r.verdict != r.expected]
    assert not wrong


def test_every_deviation_and_gap_is_explained_in_data(rows):
    assert all(r.note.strip() for r in rows if r.verdict != "match")


def test_every_computed_entry_has_a_function_and_every_function_an_entry(rows):
    ids = {r.id for r in rows}
    assert set(scorecard.COMPUTE) <= ids
    assert {r.id for r in rows if r.verdict != "not computed"} == set(scorecard.COMPUTE)


def _rows(p, ids):
    """The rows `ids` of the scorecard of `p`, evaluated alone (the whole card is ~25 s)."""
    entries = {e["id"]: e for e in scorecard.load_published(published.PUBLISHED)}
    return {i: scorecard.evaluate(entries[i], p) for i in ids}


def test_a_wrong_model_turns_matches_into_deviations():
    heavy = {i: r.verdict for i, r in _rows(Parameters().replace(m=1.0),
                                             ["fig-8.8-phase-margin", "eq-11.30-poles"]).items()}
    assert scorecard.cached_scorecard() and all(  # the same entries match at the defaults
        r.verdict == "match" for r in scorecard.cached_scorecard() if r.id in heavy)
    assert heavy["fig-8.8-phase-margin"] == "deviates"
    assert heavy["eq-11.30-poles"] == "deviates"
    # 50 Hz: the PID's filter cut-off comes down with T (25 Hz is the Nyquist frequency).
    slow = _rows(Parameters().replace(T=0.02, pid_cutoff_hz=12.5),
                 ["eq-11.30-poles", "table-11.1-rise", "table-11.1-settling",
                  "ch-11.7-yaw-step", "table-11.1-settling-printed-integrator"])
    assert slow["eq-11.30-poles"].verdict == "deviates"
    # A simulated time is known to one sample time of the loop that flew it.
    for entry_id in ("table-11.1-rise", "table-11.1-settling", "ch-11.7-yaw-step",
                     "table-11.1-settling-printed-integrator"):
        assert slow[entry_id].input_tolerance == 0.02


def test_set_matching_pairs_optimally():
    paired, diff = scorecard.match_sets([1.0, 2.0, 3.0], [2.9, 1.1, 2.05])
    np.testing.assert_allclose(paired, [1.1, 2.05, 2.9])
    np.testing.assert_allclose(diff, [0.1, 0.05, 0.1])


def test_malformed_published_file_is_rejected(tmp_path):
    bad = tmp_path / "p.toml"
    bad.write_text('[[entry]]\nid = "x"\nsource = "eq. 1"\n')
    with pytest.raises(scorecard.ScorecardError, match="lacks"):
        scorecard.load_published(bad)


def test_cli_scorecard_json_has_the_required_fields(run_cli):
    out = run_cli("scorecard", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    required = {"id", "source", "quantity", "published", "computed", "tolerance", "verdict",
                "note", "evidence", "widened", "tolerance_basis", "expected"}
    assert data and all(required <= set(d) for d in data)
    assert {d["verdict"] for d in data} <= set(published.VERDICTS)
    assert {d["evidence"] for d in data} == set(published.EVIDENCE)


def test_cli_export_writes_the_model_and_overrides_flow_downstream(tmp_path, run_cli):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run_cli("export", str(a)).returncode == 0
    assert run_cli("export", str(b), "--set", "m=0.62", "--set", "If=-0.30").returncode == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    for key in ("params", "A", "B", "C", "Phi", "Gamma", "H", "T", "states", "inputs",
                "outputs"):
        assert key in da
    assert {"m", "If", "g"} <= set(da["params"])
    assert db["params"]["m"] == 0.62 and db["params"]["If"] == -0.30
    i = da["states"].index("v3")
    assert db["B"][i][2] == pytest.approx(1 / 0.62)
    assert db["A"][i][i] == pytest.approx(-0.30 / 0.62)
    assert db["Gamma"] != da["Gamma"] and np.array(da["Phi"]).shape == (15, 15)
    for key, shape in (("Ks", (4, 15)), ("Kr", (4, 4)), ("Ki", (4, 6)), ("L", (15, 6)),
                       ("Q1e", (6, 6)), ("Q2", (4, 4))):
        assert np.array(da[key]).shape == shape
    assert len(da["observer_poles"]) == 15 and len(da["regulator_poles"]) == 15
    assert len(da["closed_loop_poles"]) == 34  # plant, observer, four integrators
    # The heavier vehicle gets a re-designed z row, the other rows stay.
    assert db["Ks"][2] != da["Ks"][2]
    assert db["Ks"][0] == pytest.approx(da["Ks"][0], rel=1e-9, abs=1e-9)
    dc = json.loads((tmp_path / "c.json").read_text()) if run_cli(
        "export", str(tmp_path / "c.json"), "--set", "q2_z=0.2").returncode == 0 else None
    assert dc and dc["Q2"][2][2] == 0.2 and dc["Ks"][2][2] < da["Ks"][2][2]


@pytest.mark.parametrize("arg, message", [("mass=1", "unknown parameter"),
                                          ("m=abc", "not a number"), ("m", "NAME=VALUE")])
def test_cli_rejects_bad_overrides(tmp_path, arg, message, run_cli):
    out = run_cli("export", str(tmp_path / "x.json"), "--set", arg)
    assert out.returncode == 2 and message in out.stderr
    assert not (tmp_path / "x.json").exists()


def test_per_value_tolerances_are_applied_after_matching():
    entry = {"id": "eq-11.30-poles", "source": "eq. 11.30", "quantity": "q", "unit": "-",
             "kind": "set", "expected": "match", "published": [1.000, 0.9964],
             "tolerance": [0.0005, 0.00005]}
    fn = scorecard.COMPUTE["eq-11.30-poles"]
    try:
        scorecard.COMPUTE["eq-11.30-poles"] = lambda p: scorecard.Computed([0.99642, 0.9996])
        assert scorecard.evaluate(entry, Parameters()).verdict == "match"
        # 0.9965 is within 0.0005 of 0.9964 but not within that value's own 0.00005.
        scorecard.COMPUTE["eq-11.30-poles"] = lambda p: scorecard.Computed([0.9965, 0.9996])
        assert scorecard.evaluate(entry, Parameters()).verdict == "deviates"
        entry["tolerance"] = [0.1, 0.1, 0.1]
        with pytest.raises(scorecard.ScorecardError, match="3 tolerances for 2 values"):
            scorecard.evaluate(entry, Parameters())
    finally:
        scorecard.COMPUTE["eq-11.30-poles"] = fn


def test_published_from_shares_one_printed_list(tmp_path):
    entries = {e["id"]: e for e in scorecard.load_published()}
    assert entries["eq-11.32-L"]["published"] == entries["eq-11.31-observer-poles"]["published"]
    bad = tmp_path / "p.toml"
    bad.write_text('[[entry]]\nid = "a"\nsource = "s"\nquantity = "q"\nunit = "-"\n'
                   'kind = "scalar"\ntolerance = 0\nexpected = "match"\n'
                   'published_from = "nowhere"\n')
    with pytest.raises(scorecard.ScorecardError, match="published_from"):
        scorecard.load_published(bad)


def test_printed_ks_puts_the_yaw_entries_where_they_belong():
    fixed, printed = lq.printed_Ks(), lq.printed_Ks(as_printed=True)
    i = {n: k for k, n in enumerate(("x", "y", "z", "phi", "theta", "psi", "v1", "v2", "v3",
                                     "w_phi", "w_theta", "w_psi", "wd_phi", "wd_theta",
                                     "wd_psi"))}
    w = published.value("eq-11.56-Ks-yaw", 1)                 # eq. 11.56's w_psi gain
    assert fixed[3, i["w_psi"]] == w and printed[3, i["w_theta"]] == w
    assert np.count_nonzero(fixed) == np.count_nonzero(printed) == 15


def test_flight_comparison_puts_each_printed_flight_value_next_to_the_simulation():
    table = scorecard.flight_comparison(tests=(3,))
    flight = campaign.flight_values()
    expected = flight[flight["table"].isin(["14.2", "14.3"]) & (flight["axis"] == "x")]
    assert len(table) == len(expected) and set(table["controller"]) == {"PID", "LQ"}
    assert np.allclose(table["difference"], table["simulated"] - table["flight"])
    rise = table[table["metric"] == "rise_time"]
    # both controllers rise within a few seconds after the 1-m step of Test 3
    assert rise["simulated"].between(0.3, 5.0).all()


# --- scorecard --check --------------------------------------------------------------------

def table_with(tmp_path, entry_id, field, new_value, name="p.toml"):
    """data/published.toml with one field of one entry replaced (a TOML literal)."""
    text = published.PUBLISHED.read_text(encoding="utf-8")
    start = text.index(f'id = "{entry_id}"')
    line = text.index(f"\n{field} = ", start) + 1
    end = text.index("\n", line)
    path = tmp_path / name
    path.write_text(text[:line] + f"{field} = {new_value}" + text[end:], encoding="utf-8")
    return path


def test_check_exits_0_with_one_summary_line(capsys, rows):
    assert main(["scorecard", "--check"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [f"scorecard --check: all {len(rows)} verdicts as expected; "
                   f"{scorecard.headline(rows)}"]


@pytest.mark.slow
def test_check_exits_1_and_prints_only_the_differing_entries(tmp_path, capsys, rows):
    path = table_with(tmp_path, "eq-11.24-rank", "expected", '"deviates"')
    assert main(["scorecard", "--check", "--published", str(path)]) == 1
    out = capsys.readouterr().out
    printed_ids = {r.id for r in rows if f" {r.id} " in out}
    assert printed_ids == {"eq-11.24-rank"}
    assert "expected   deviates" in out
    assert out.strip().splitlines()[-1].startswith(
        f"scorecard --check: 1 of {len(rows)} verdicts differ from expected")
    assert main(["scorecard", "--check", "--json", "--published", str(path)]) == 1
    assert [d["id"] for d in json.loads(capsys.readouterr().out)] == ["eq-11.24-rank"]


@pytest.mark.slow
def test_check_exit_code_of_the_real_command(tmp_path):
    path = table_with(tmp_path, "fig-8.8-phase-margin", "expected", '"deviates"')
    out = subprocess.run([sys.executable, "-m", "quadmodel", "scorecard", "--check",
                          "--published", str(path)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 1, out.stderr
    assert "fig-8.8-phase-margin" in out.stdout


@pytest.mark.parametrize("entry_id, field, value, message", [
    ("eq-11.24-rank", "evidence", '"measured"', "evidence must be one of"),
    ("eq-11.24-rank", "expected", '"fine"', "expected must be one of"),
    ("ch-12.1-lambda", "widened", '"yes"', "widened must be true or false"),
    ("ch-11.7.2-yaw-invariance", "scale", "-1.0", "scale must be a positive number"),
])
def test_check_exits_2_on_a_malformed_table_with_one_line(tmp_path, capsys, entry_id, field,
                                                          value, message):
    path = table_with(tmp_path, entry_id, field, value)
    assert main(["scorecard", "--check", "--published", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and entry_id in err[0]


def test_check_exits_2_on_a_missing_or_broken_table(tmp_path, capsys):
    assert main(["scorecard", "--check", "--published", str(tmp_path / "none.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[[entry]]\nid = \n")
    assert main(["scorecard", "--published", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


# --- evidence kinds, widened windows, the table's rules --------------------------------------

MINIMAL = ('[[entry]]\nid = "a"\nsource = "s"\nquantity = "q"\nunit = "-"\npublished = {pub}\n'
           'kind = "scalar"\ntolerance = {tol}\nexpected = "match"\n{extra}')


@pytest.mark.parametrize("pub, tol, extra, message", [
    (1.0, 0.1, 'evidence_basis = "b"\n', "lacks ['evidence']"),
    (1.0, 0.1, 'evidence = "independent"\n', "lacks ['evidence_basis']"),
    (1.0, 0.1, 'evidence = "guessed"\nevidence_basis = "b"\n', "evidence must be one of"),
    (1.0, 0.1, 'evidence = "independent"\nevidence_basis = " "\n', "evidence_basis must say"),
    (1.0, 0.1, 'evidence = "independent"\nevidence_basis = "b"\nwidened = true\n',
     "needs a tolerance_basis"),
    (0.0, 0.1, 'evidence = "independent"\nevidence_basis = "b"\n', "needs scale"),
])
def test_load_validates_evidence_widened_and_zero(tmp_path, pub, tol, extra, message):
    path = tmp_path / "p.toml"
    path.write_text(MINIMAL.format(pub=pub, tol=tol, extra=extra))
    with pytest.raises(published.PublishedError, match=message.replace("[", r"\[")
                       .replace("]", r"\]")):
        published.load(path)


def test_load_reads_an_edited_table_again(tmp_path):
    path = tmp_path / "p.toml"
    extra = 'evidence = "independent"\nevidence_basis = "b"\n'
    path.write_text(MINIMAL.format(pub=1.0, tol=0.1, extra=extra))
    assert published.load(path)[0]["published"] == 1.0
    path.write_text(MINIMAL.format(pub=2.0, tol=0.1, extra=extra))
    assert published.load(path)[0]["published"] == 2.0


def test_every_entry_has_an_evidence_kind_and_every_widened_entry_says_why(rows):
    assert all(r.evidence in published.EVIDENCE for r in rows)
    widened = [r for r in rows if r.widened]
    assert widened and all(r.tolerance_basis.strip() for r in widened)
    text = scorecard.to_text(rows)
    assert text.count("WIDENED") == len(widened)


def test_fitted_numbers_are_calibrated_evidence(rows):
    kind = {r.id: r.evidence for r in rows}
    fitted = ["fig-8.8-phase-margin", "eq-11.30-poles", "A.3-If-in-model", "eq-11.55-Kr",
              *lq.KS_ENTRIES]
    assert {kind[i] for i in fitted} == {"calibrated"}
    assert {kind[i] for i in ("eq-4.4-4.6-tf", "table-A.3-battery", "eq-5.1-battery",
                              "A.3-If-synthetic-fit")} == {"synthetic"}
    assert {kind[i] for i in ("table-A.1-delta-mass", "table-A.2-ratios")} == {"arithmetic"}


def judged(value, published_value, tolerance, input_tolerance=0.0, **fields):
    """The verdict of a constructed entry whose compute function returns `value`."""
    entry = {"id": "constructed", "source": "s", "quantity": "q", "unit": "-",
             "kind": "vector" if isinstance(published_value, list) else "scalar",
             "published": published_value, "tolerance": tolerance, "expected": "match",
             "evidence": "independent", "evidence_basis": "b", **fields}
    scorecard.COMPUTE["constructed"] = lambda p: scorecard.Computed(value, input_tolerance)
    try:
        return scorecard.evaluate(entry, Parameters()).verdict
    finally:
        del scorecard.COMPUTE["constructed"]


def test_a_window_wider_than_ten_percent_is_uninformative():
    assert scorecard.UNINFORMATIVE_FRACTION == 0.10
    assert judged(1.05, 1.0, 0.2) == "uninformative"        # inside a ±20 % window
    assert judged(1.3, 1.0, 0.2) == "deviates"              # outside it: still deviates
    assert judged(1.02, 1.0, 0.05) == "match"
    assert judged(1.02, 1.0, 0.05, 0.06) == "uninformative"  # the computed side counts too
    assert judged(5.4, 5.0, 0.5) == "match"                 # exactly 10 % is informative
    # any element decides: 40 ± 60 against 20 (a ±300 % window) beside a tight second value
    assert judged([40.0, 10.0], [20.0, 10.0], [0.005, 0.005], [60.0, 0.0]) == "uninformative"


def test_a_printed_zero_uses_the_entry_scale():
    assert judged(0.004, 0.0, 0.01, scale=1.0) == "match"
    assert judged(0.004, 0.0, 0.01, scale=0.05) == "uninformative"
    assert judged(0, 0.0, 0) == "match"                     # an exact count
    assert judged(0.0, 0.0, 0.0, 1e-3) == "uninformative"   # no magnitude to compare with


def test_counts_per_evidence_kind_and_the_headline(rows):
    table = scorecard.summary(rows)
    assert list(table.index) == [*published.EVIDENCE, "all"]
    kinds = table.loc[list(published.EVIDENCE)]
    assert (kinds.sum() == table.loc["all"]).all()
    assert table.loc["all", "entries"] == len(rows)
    for kind in published.EVIDENCE:
        for verdict in published.VERDICTS:
            assert table.loc[kind, verdict] == sum(r.evidence == kind and r.verdict == verdict
                                                   for r in rows)
    n = sum(r.evidence == "independent" and r.verdict == "match" for r in rows)
    m = sum(r.evidence == "independent" for r in rows)
    assert scorecard.headline(rows) == f"{n} of {m} independent entries match"
    assert scorecard.to_text(rows).splitlines()[-1] == scorecard.headline(rows)
    assert scorecard.to_frame(rows).attrs["headline"] == scorecard.headline(rows)
    # a calibrated match does not count in the headline
    fake = [r for r in rows if r.id == "fig-8.8-phase-margin"]
    assert fake[0].verdict == "match" and scorecard.headline(fake) == \
        "0 of 0 independent entries match"


# --- the claims added from the text ----------------------------------------------------------

def test_the_new_claims_compute_what_their_notes_say(rows):
    r = {row.id: row for row in rows}
    assert r["ch-8.2.1-unit-circle"].computed == [7, 8]
    assert r["fig-13.3-zeros-outside"].computed == 4
    assert r["fig-13.3-zeros-outside-with-psi"].computed == 5
    assert r["fig-13.3-zeros-outside-mimo"].computed == 5
    slow, fast = r["ch-11.3.2-observer-speed"].computed
    assert 3.6 < slow < fast < 3.8
    change = r["ch-11.7.2-yaw-invariance"].computed
    assert 0.001 < change[0] < 0.01 and 0.001 < change[1] < 0.01 and change[2] < 1e-9
    # eq. 5.1 to its own digits deviates, Table A.3's fewer digits match the same fit
    assert r["eq-5.1-battery"].verdict == "deviates"
    assert r["table-A.3-battery"].verdict == "match"
    np.testing.assert_allclose(r["eq-5.1-battery"].computed,
                               r["table-A.3-battery"].computed[:3])
    assert claims.COMPUTE is scorecard.COMPUTE


@pytest.mark.parametrize("content, says", [(b"\xc5\x00\xff" * 50, "not a text file"),
                                           (b"x = [\n", "not valid TOML")])
def test_a_published_table_that_is_not_toml_is_named(tmp_path, content, says):
    bad = tmp_path / "table.toml"
    bad.write_bytes(content)
    with pytest.raises(published.PublishedError, match=says) as err:
        published.load(bad)
    assert str(bad) in str(err.value) and "data/published.toml" in str(err.value)
