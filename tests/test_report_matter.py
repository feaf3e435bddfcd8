"""Front and back matter: version and date with their fallbacks, the bibliography and the
citations of the notebooks, the compact scorecard, the conclusions drawn from rows."""

import json
import subprocess
from pathlib import Path

import pytest

from quadmodel import conclusions, report_matter, scorecard
from quadmodel.model.parameters import Parameters
from quadmodel.scorecard import Row

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


def test_version_and_date_from_git(tmp_path):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "f").write_text("x")
    env = {"GIT_AUTHOR_DATE": "2021-03-04T05:06:07Z", "GIT_COMMITTER_DATE": "2021-03-04T05:06:07Z",
           "GIT_AUTHOR_NAME": "a", "GIT_AUTHOR_EMAIL": "a@b", "GIT_COMMITTER_NAME": "a",
           "GIT_COMMITTER_EMAIL": "a@b", "PATH": "/usr/bin:/bin"}
    subprocess.run(["git", "-C", str(tmp_path), "add", "f"], check=True, env=env)
    subprocess.run(["git", "-C", str(tmp_path), "commit", "-q", "-m", "m"], check=True, env=env)
    assert report_matter.build_date(tmp_path) == "2021-03-04"
    sha = subprocess.run(["git", "-C", str(tmp_path), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True).stdout.strip()
    assert report_matter.version(tmp_path).startswith(sha[:7])
    (tmp_path / "f").write_text("y")
    assert report_matter.version(tmp_path).endswith("-dirty")


def test_fallbacks_outside_git(tmp_path, monkeypatch):
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "q"\nversion = "9.8.7"\n')
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert report_matter.version(tmp_path) == "9.8.7"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "86400")
    assert report_matter.build_date(tmp_path) == "1970-01-02"
    (tmp_path / "pyproject.toml").unlink()
    assert report_matter.version(tmp_path) == "unknown"


def test_title_page_credits_the_original():
    tex = report_matter.titlepage_latex()
    page = report_matter.front_matter_html()
    for text in ("Autonomous Landing on a Moving Platform", "09gr830", "Aalborg University",
                 "2009", "MIT License", report_matter.build_date()):
        assert text in tex and text in page
    assert tex.startswith(r"\begin{titlepage}") and "quadmodel contributors" in tex


def test_title_page_escapes_latex_specials(monkeypatch):
    monkeypatch.setitem(report_matter.ORIGINAL, "group", "group_09 & 50 % #1")
    tex = report_matter.titlepage_latex()
    assert r"group\_09 \& 50 \% \#1" in tex and "group_09" not in tex


def test_every_reference_complete():
    refs = report_matter.load_references()
    keys = [r.key for r in refs]
    assert len(keys) == len(set(keys)) >= 10
    for r in refs:
        assert r.authors and r.title.strip() and 1900 < r.year < 2100
    text = report_matter.bibliography_markdown(refs)
    assert text.count("\n- ") + text.startswith("- ") == len(refs)
    assert "Fuller" in text and "Virtanen" in text and "Group 09gr830" in text


def test_every_citation_of_the_notebooks_is_in_the_bibliography():
    text = "\n".join("".join(c["source"]) for f in NOTEBOOKS.glob("*.ipynb")
                     for c in json.loads(f.read_text())["cells"] if c["cell_type"] == "markdown")
    cited = report_matter.cited_author_years(text)
    assert ("Cheeseman", 1955) in cited and ("Wenzel", 2011) in cited
    listed = {(report_matter._family(r.authors[0]), r.year)
              for r in report_matter.load_references()}
    assert cited - listed == set()


def test_citation_finder():
    found = report_matter.cited_author_years(
        "Borowczyk et al. (2017) and Cheeseman & Bennett 1955; in June 2009; "
        "Sanchez-Cuevas, Heredia & Ollero (2017, eq. 4)")
    assert found == {("Borowczyk", 2017), ("Cheeseman", 1955), ("Sanchez-Cuevas", 2017)}


def test_malformed_reference_named(tmp_path):
    bad = tmp_path / "r.toml"
    bad.write_text('[[reference]]\nkey = "x"\nauthors = []\ntitle = "t"\nyear = 2000\n')
    with pytest.raises(report_matter.BibliographyError, match="authors"):
        report_matter.load_references(bad)
    bad.write_text('[[reference]]\nkey = "x"\nauthors = ["a"]\ntitle = "t"\nyear = "2000"\n')
    with pytest.raises(report_matter.BibliographyError, match="year"):
        report_matter.load_references(bad)


def _row(i, **kw):
    base = dict(id=f"e{i}", source="Table 14.2", quantity="a long quantity name (detail)",
                unit="s", evidence="independent", published=1.0, computed=1.0, tolerance=0.05,
                input_tolerance=0.0, widened=False, tolerance_basis="", verdict="match",
                expected="match", note="", max_error=0.0)
    return Row(**(base | kw))


def test_compact_frame_is_short():
    rows = [_row(0, published=[0.1234, 0.5, 0.75], computed=[0.1234, 0.5, 0.75]),
            _row(1, quantity="x " * 60, computed=complex(0.5, -0.25), verdict="deviates",
                 evidence="calibrated")]
    f = scorecard.to_compact_frame(rows)
    assert f.columns.name == "id" and list(f.index) == ["e0", "e1"]  # ids index, one header row
    assert list(f.columns) == ["quantity", "published", "computed", "verdict", "kind"]
    assert f.loc["e0", "published"] == "0.123 …(3)" and f.loc["e0", "quantity"] == "a long quantity name"
    assert len(f.loc["e1", "quantity"]) <= 30 and f.loc["e1", "quantity"].endswith("…")
    assert f.loc["e1", "computed"] == "0.5-0.25j" and f.loc["e1", "kind"] == "calib."
    assert f.loc["e1", "verdict"] == "dev." and f.loc["e0", "verdict"] == "match"
    assert f.attrs["headline"] == "1 of 1 independent entries match"
    assert "dev. = deviates" in f.attrs["legend"] and "calib. = calibrated" in f.attrs["legend"]
    assert scorecard.short_quantity("rank of the matrix of (Phi, Gamma) x", 20) == "rank of the matrix…"


def test_chapters_in_report_order():
    assert [scorecard.chapter_of(s) for s in ("Table 14.2", "eq. A.4 / eq. 3.26", "ch. 15",
                                              "Appendix A.3, Table A.2", "eq. 7.23")] == \
        ["14", "A", "15", "A", "7"]
    rows = [_row(0, source="eq. A.4"), _row(1, source="Table 14.1"), _row(2, source="eq. 8.1")]
    assert list(scorecard.by_chapter(rows)) == ["8", "14", "A"]


def test_disk_cache_round_trip(tmp_path, monkeypatch):
    """Computed once per code, data and parameters, read back for any table of the ids."""
    calls = []

    def compute(p):
        calls.append(p.m)
        return scorecard.Computed(2.0 * p.m)

    monkeypatch.setattr(scorecard, "COMPUTE", {"a": compute, "b": compute})
    first = scorecard.computations(Parameters(), ["a", "b", "no computation"], tmp_path)
    second = scorecard.computations(Parameters(), ["b", "a"], tmp_path)
    assert first == second == {"a": scorecard.Computed(2 * Parameters().m),
                               "b": scorecard.Computed(2 * Parameters().m)}
    assert len(calls) == 2 and len(list(tmp_path.glob("computed-*.pkl"))) == 1
    other = scorecard.computations(Parameters().replace(m=0.45), ["a"], tmp_path)
    assert other == {"a": scorecard.Computed(0.9)} and calls[-1] == 0.45
    assert len(list(tmp_path.glob("computed-*.pkl"))) == 2
    (tmp_path / "not a folder").write_text("")
    assert scorecard.computations(Parameters(), ["a"], tmp_path / "not a folder") == {
        "a": scorecard.Computed(2 * Parameters().m)}        # unwritable: computed, no error


def test_side_by_side_processes_compute_once(tmp_path, monkeypatch):
    """Kernels or test workers started together on a cold cache: one computes, the others
    wait for its file and read it (the lock is per open file, so threads show it too)."""
    import threading
    import time

    calls = []

    def compute(p):
        calls.append(1)
        time.sleep(0.3)
        return scorecard.Computed(1.0)

    monkeypatch.setattr(scorecard, "COMPUTE", {"a": compute})
    results = []
    threads = [threading.Thread(target=lambda: results.append(
        scorecard.computations(Parameters(), ["a"], tmp_path))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and results == [{"a": scorecard.Computed(1.0)}] * 3


def test_conclusions_count_the_rows():
    rows = [_row(0), _row(1, verdict="deviates", note="the reason"),
            _row(2, evidence="calibrated"), _row(3, source="ch. 15", verdict="deviates",
                                                 note="landed")]
    assert "**1 of 3 independent entries match**" in conclusions.counts_markdown(rows)
    assert "1 independent entry match" in conclusions.reproduces_markdown(rows)
    dev = conclusions.deviates_markdown(rows)
    assert "the reason" in dev and "landed" not in dev and dev.startswith("1 entry deviate")
    assert "landed" in conclusions.adds_markdown(rows)
    assert "**calibrated** (1 entry, 1 matching)" in conclusions.not_evidence_markdown(rows)
