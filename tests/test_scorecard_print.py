"""The scorecard as the report prints it: the compact table fits one A4 line at 8 pt by the
build's own table measure, and Appendix B's Markdown gives every value in full."""

import re
import types

import numpy as np
import pandas as pd
import pytest

from quadmodel import report_execution, scorecard
from quadmodel.report_chapters import markdown_headings
from quadmodel.scorecard import Row


@pytest.fixture(scope="module")
def build_latex():
    """The DataFrame text/latex formatter of the report's kernel start-up file, registered
    with a stand-in IPython (no kernel), and the measures it closes over."""
    found = {}
    formatter = types.SimpleNamespace(
        for_type_by_name=lambda module, name, fn: found.setdefault(name, fn))
    ip = types.SimpleNamespace(
        run_line_magic=lambda *a: None, events=types.SimpleNamespace(register=lambda *a: None),
        display_formatter=types.SimpleNamespace(formatters={"text/latex": formatter}))
    code = compile(report_execution.KERNEL_STARTUP.read_text(), "kernel_startup.py", "exec")
    with pd.option_context("display.max_columns", 20, "display.max_colwidth", 50,
                           "display.max_rows", 60, "display.min_rows", 10):
        exec(code, {"get_ipython": lambda: ip})  # its display options are set back on exit
    latex = found["DataFrame"]
    measures = dict(zip(latex.__code__.co_freevars, (c.cell_contents for c in latex.__closure__)))
    return latex, measures


@pytest.fixture(scope="module")
def rows():
    return scorecard.cached_scorecard()


def _narrowest_em(frame, m):
    """The narrowest the build can set `frame` (text columns wrapped to their floors), in em."""
    cells = m["_as_strings"](frame)
    kinds = [frame.iloc[:, j].dtype.kind for j in range(frame.shape[1])]
    index, _, _, floors = m["_column_ems"](cells, kinds)
    return sum(index) + sum(floors)


#: [em] How far inside the line the compact table must stay: another machine may round a
#: shown value's last digit differently or give a near-zero value the other sign, which
#: changes a cell by at most one glyph (DejaVu Serif's widest, the minus, is 0.84 em).
#: Eigenvalue lists are shown in `spectrum.canonical_order`, so their first element is the
#: same everywhere.
LAYOUT_MARGIN_EM = 1.0


def test_compact_scorecard_fits_one_a4_line_at_8pt(build_latex, rows):
    latex, m = build_latex
    frame = scorecard.to_compact_frame(rows)
    line_em = m["slack"] * m["text_width_pt"] / dict(m["sizes"])["footnotesize"]
    assert _narrowest_em(frame, m) <= line_em - LAYOUT_MARGIN_EM
    # the old layout (a numbered index beside the id, unabbreviated words) did not fit
    wide = frame.reset_index().assign(verdict=[r.verdict for r in rows])
    assert _narrowest_em(wide, m) > line_em
    with pd.option_context("display.max_rows", 250):
        tex = latex(frame)
    assert tex.count("\\begin{longtable}") == 1 and "columns 1" not in tex
    assert re.search(r"\\(small|footnotesize)\b", tex) and not re.search(r"\\(scriptsize|tiny)", tex)
    assert "\\toprule\nid & quantity & published & computed & verdict & kind \\\\" in tex
    body = tex.replace("\\_", "_")
    assert all(f"\n{r.id} & " in body for r in rows)  # every entry, id first, no number index
    for group in scorecard.by_chapter(rows).values():  # so does every per-section subset
        assert "columns 1" not in latex(scorecard.to_compact_frame(group))


def _row(**kw):
    base = dict(id="eq-4.4-4.6-tf", source="eq. 4.4-4.6", quantity="coefficients of H_phi, s^2",
                unit="1/s^2", evidence="synthetic", published=[12.34, 56.78, 901.2, 3.456],
                computed=[14.6749, 67.8611, 877.778, 10.6856], tolerance=[0.005] * 4,
                input_tolerance=0.0, widened=True, tolerance_basis="read off $5 [a] plot",
                verdict="deviates", expected="deviates", note="# not a heading", max_error=7.2)
    return Row(**(base | kw))


def test_appendix_markdown_gives_every_value_in_full():
    r = _row()
    text = scorecard.to_markdown([r, _row(id="second", widened=False, note="")])
    first = text.split("\n\n**second**")[0]
    assert first.startswith("**eq-4.4-4.6-tf**: coefficients of H\\_phi, s\\^2")
    assert "- published: \\[12.34, 56.78, 901.2, 3.456\\]" in first
    assert "- computed: \\[14.6749, 67.8611, 877.778, 10.6856\\]" in first
    assert "…" not in text and "..." not in text
    assert "verdict **deviates**" in first and "synthetic" in first and "unit 1/s\\^2" in first
    assert "*widened*: read off \\$5 \\[a\\] plot" in first  # no maths, no link
    assert "- note: \\# not a heading" in first
    assert list(markdown_headings(text)) == []  # no line of it reads as a heading
    assert "widened" not in text.split("**second**")[1] and "note:" not in text.split("**second**")[1]
    assert "note:" not in scorecard.to_markdown([r], notes=False)
    assert "; no unit; " in scorecard.to_markdown([_row(unit="-")])


def test_appendix_markdown_gives_a_shared_note_once():
    text = scorecard.to_markdown([_row(id="a1", note="same story"), _row(id="a2", note="same story"),
                                  _row(id="a3", note="another story")])
    assert text.count("same story") == 1 and "another story" in text
    assert "- note: as for a1" in text.split("**a2**")[1]
    assert "*widened*: as for a1" in text.split("**a2**")[1]  # the widening reason too


def test_appendix_markdown_of_the_real_rows_is_complete(rows):
    text = scorecard.to_markdown(rows)
    assert text.count("- published: ") == len(rows) == text.count("- computed: ")
    longest = max(rows, key=lambda r: np.size(r.published))
    assert np.size(longest.published) > 10
    values = ", ".join(f"{v:.6g}" for v in longest.published)
    assert f"- published: \\[{values}\\]" in text
    assert list(markdown_headings(text)) == []


def test_legend_names_only_the_abbreviations_shown():
    legend = scorecard.compact_legend([_row(verdict="match", evidence="independent")])
    assert "indep. = independent" in legend and "dev." not in legend and "synth." not in legend
    assert "Appendix B" in legend
