"""Every printed number lives once, in ``data/`` (issue 9): the accessors of
`quadmodel.published`, and a detector that fails when a number the report prints is typed
as a literal in the package, the tests or the notebooks' code cells.

**The printed numbers** are every number of a ``published`` field of
``data/published.toml`` and every ``value`` of ``data/flight_tables.csv``, compared by
absolute value (a copy with its sign flipped, e.g. eq. 3.26 = -eq. A.4, is still a copy).

**The rule.** A numeric literal (``int`` or ``float``, a leading minus folded in) is flagged
when it is

1. *distinctive*: equal to a printed number that has at least 3 significant digits in its
   shortest form (0.9964, 6.69, 12.8, 105, 0.147), anywhere in the code. Numbers with
   fewer digits coincide by accident all over (15 states, 45 deg, 2.0 s, 0.5), so they are
   flagged only by the next three rules, where they appear as printed values do;
2. a *printed run*: a tuple, list or set literal, or a dict's values, whose numbers (at
   least two; other elements skipped) are, in order, consecutive numbers of one printed
   vector, not all *plain* (a whole number up to 10, or 0.5). The vectors are the
   published lists and the flight tables read along the axes (same table, controller,
   metric and direction) and across the controllers (same table, metric, axis and
   direction). Catches ``{"x": 45.0, "y": 45.0, "z": 20.0}``, ``[4.17, 1.70]`` and
   ``[30, 20, 13, np.nan]``; a longer literal that merely contains two of them (a style
   dict with 10 and 11 next to each other) is not a copy;
3. a *value-tolerance pair*: a two-element tuple or list ``(v, t)`` with ``v`` a printed
   number that is not plain and ``t`` the tolerance its entry states for it. Catches
   ``K_V3 = (1.70, 0.005)``;
4. *named as printed*: a float literal in the value bound to a name that contains
   "printed" or "published" (any case). Catches ``PRINTED_CUTOFF = 2.0``.

``quadmodel/model/parameters.py`` is not searched: it holds the model's *inputs* (eq.
4.4-4.6, eq. A.4, Q1e, ...) with their sources (design note "A printed number lives
once"). Everything else is, and what the rule flags that is not a copy of a printed value
is listed in the allow-lists below, each hit by file and number with the reason it is not a
copy; an allow-list entry that no longer matches fails too, so the lists cannot rot.
"""

from __future__ import annotations

import ast
import json
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import pytest

from quadmodel import published

ROOT = Path(__file__).resolve().parent.parent
#: The model's input parameters, each with its source: not results (see the docstring).
INPUTS = ROOT / "quadmodel" / "model" / "parameters.py"
NAMED = ("printed", "published")

#: Hits in quadmodel/ that are not copies of a printed value: none.
ALLOWED_PACKAGE: dict[tuple[str, str], str] = {}

#: Hits in tests/ that are not copies of a printed value, by (file, number as written
#: without its sign).
ALLOWED_TESTS: dict[tuple[str, str], str] = {
    ("tests/test_campaign.py", "0.147"):
        "test of the flight-table reader: the number is what the file must contain, typed "
        "independently of the reader that parses it",
    ("tests/test_scenarios.py", "0.101"):
        "the simulated pitch extreme of Fig. 11.10 (+0.101 rad), a regression value; it "
        "coincides with Table A.1's 0.1010 kg",
    ("tests/test_scorecard.py", "1.000"):
        "a made-up two-value set entry that exercises per-value tolerances after matching: "
        "its verdicts are set by the stand-in computations next to it, not by the report",
    ("tests/test_scorecard.py", "0.9964"): "the same made-up entry",
}

#: Hits in the notebooks' code cells that are not copies of a printed value.
ALLOWED_NOTEBOOKS: dict[tuple[str, str], str] = {}


# --- the printed numbers -----------------------------------------------------------------------

def _numbers(v) -> list[float]:
    if isinstance(v, list):
        return [x for item in v for x in _numbers(item)]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return [float(v)]
    return []


@dataclass(frozen=True)
class PrintedNumbers:
    """What the detector compares against: printed numbers (absolute values) with where
    each is printed, the runs of printed vectors, and (value, tolerance) pairs."""

    numbers: dict[float, tuple[str, ...]]
    vectors: dict[str, tuple[float, ...]]
    pairs: frozenset[tuple[float, float]]


def printed_numbers() -> PrintedNumbers:
    numbers: dict[float, set[str]] = {}
    vectors, pairs = {}, set()
    for e in published.load():
        values = _numbers(e["published"])
        tol = e["tolerance"]
        tol = tol if isinstance(tol, list) else [tol] * len(values)
        for v, t in zip(values, tol):
            numbers.setdefault(abs(v), set()).add(e["id"])
            pairs.add((abs(v), float(t)))
        if len(values) >= 2:
            vectors[e["id"]] = tuple(abs(v) for v in values)
    columns: dict[str, list[float]] = {}
    for row in published.flight_values():
        along = (f"flight {row['table']} {row['controller']} {row['metric']} "
                 f"{row['direction']}".rstrip())
        across = (f"flight {row['table']} {row['metric']} {row['axis']} "
                  f"{row['direction']}".rstrip())
        numbers.setdefault(abs(row["value"]), set()).add(along)
        for key in (along, across):
            columns.setdefault(key, []).append(abs(row["value"]))
    vectors.update({k: tuple(v) for k, v in columns.items() if len(v) >= 2})
    return PrintedNumbers({k: tuple(sorted(v)) for k, v in numbers.items()}, vectors,
                          frozenset(pairs))


PRINTED = printed_numbers()


def significant_digits(x: float) -> int:
    """Digits of the shortest representation of `x`: 0.9964 -> 4, 105.0 -> 3, 1.70 -> 2."""
    return len(Decimal(repr(abs(float(x)))).normalize().as_tuple().digits) if x else 0


def plain(x: float) -> bool:
    """A number that appears in code for its own sake: whole numbers up to 10, and 0.5."""
    return (abs(x) <= 10 and float(x).is_integer()) or abs(x) == 0.5


# --- the detector ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Hit:
    """One flagged literal: its line, its text as written (the allow-lists' key), the rule
    that flags it first (in the docstring's order) and why (where it is printed, or the
    name it is bound to)."""

    line: int
    column: int
    text: str
    value: float
    rule: str
    why: str


RULES = ("distinctive", "printed run", "value-tolerance pair", "named as printed")


def _literal(node: ast.AST) -> float | None:
    """The number of a numeric constant, or of ``-constant`` / ``+constant``."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        inner = _literal(node.operand)
        return None if inner is None else (-inner if isinstance(node.op, ast.USub) else inner)
    if (isinstance(node, ast.Constant) and isinstance(node.value, (int, float))
            and not isinstance(node.value, bool)):
        return float(node.value)
    return None


def _float_literal(node: ast.AST) -> bool:
    while isinstance(node, ast.UnaryOp):
        node = node.operand
    return isinstance(node, ast.Constant) and isinstance(node.value, float)


def _elements(node: ast.AST) -> list[ast.AST] | None:
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return node.elts
    if isinstance(node, ast.Dict):
        return node.values
    return None


def _runs(vectors: dict[str, tuple[float, ...]]) -> dict[tuple[float, ...], str]:
    """Every stretch of at least two consecutive numbers of each vector -> its name."""
    runs = {}
    for name, vec in vectors.items():
        for i in range(len(vec) - 1):
            for j in range(i + 2, len(vec) + 1):
                runs.setdefault(vec[i:j], name)
    return runs


_RUNS = _runs(PRINTED.vectors)


def find_printed_literals(source: str, printed: PrintedNumbers = PRINTED) -> list[Hit]:
    """Every literal of `source` (Python) that the module docstring's rule flags."""
    tree = ast.parse(source)
    runs = _RUNS if printed is PRINTED else _runs(printed.vectors)
    hits: dict[tuple[int, int], Hit] = {}

    def flag(node: ast.AST, rule: str, value: float, why: str) -> None:
        text = ast.get_source_segment(source, node) or repr(value)
        hit = Hit(node.lineno, node.col_offset, text, value, rule, why)
        key = (node.lineno, node.col_offset)
        if key not in hits or RULES.index(rule) < RULES.index(hits[key].rule):
            hits[key] = hit

    folded = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.UnaryOp) and _literal(node) is not None:
            folded.add(id(node.operand))
    for node in ast.walk(tree):
        value = _literal(node)
        if value is not None and id(node) not in folded:
            where = printed.numbers.get(abs(value))
            if where and significant_digits(value) >= 3:
                flag(node, "distinctive", value, "printed in " + ", ".join(where))
        elements = _elements(node)
        if elements:
            values = [_literal(e) for e in elements]
            numeric = [(e, v) for e, v in zip(elements, values) if v is not None]
            name = runs.get(tuple(abs(v) for _, v in numeric))
            if name and not all(plain(v) for _, v in numeric):
                flag(numeric[0][0], "printed run", numeric[0][1], "printed in " + name)
            if (len(values) == 2 and None not in values and not plain(values[0])
                    and (abs(values[0]), values[1]) in printed.pairs):
                flag(elements[0], "value-tolerance pair", values[0],
                     "printed in " + ", ".join(printed.numbers[abs(values[0])]))
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
            if any(word in n.lower() for n in names for word in NAMED):
                for sub in ast.walk(node.value):
                    v = _literal(sub)
                    if v is not None and id(sub) not in folded and _float_literal(sub):
                        flag(sub, "named as printed", v, "bound to " + ", ".join(names))
    return sorted(hits.values(), key=lambda h: (h.line, h.column))


def _code_cells(path: Path) -> list[tuple[int, str]]:
    """``(cell index, Python source)`` of each code cell; IPython magics, if any, become
    the calls IPython runs."""
    from IPython.core.inputtransformer2 import TransformerManager

    nb = json.loads(path.read_text(encoding="utf-8"))
    return [(k, TransformerManager().transform_cell("".join(cell["source"])))
            for k, cell in enumerate(nb["cells"]) if cell["cell_type"] == "code"]


def hits_in(paths, allowed: dict[tuple[str, str], str]) -> tuple[list[str], set]:
    """``(messages for flagged literals not allowed, allow-list keys that matched)``."""
    problems, used = [], set()
    for path in paths:
        rel = path.relative_to(ROOT).as_posix()
        sources = (_code_cells(path) if path.suffix == ".ipynb"
                   else [(None, path.read_text(encoding="utf-8"))])
        for cell, source in sources:
            for hit in find_printed_literals(source):
                key = (rel, hit.text.lstrip("+-"))
                if key in allowed:
                    used.add(key)
                    continue
                place = f"{rel}" + (f" cell {cell}" if cell is not None else "")
                problems.append(f"{place}:{hit.line}: {hit.text} ({hit.rule}; {hit.why})")
    return problems, used


PACKAGE = sorted(p for p in (ROOT / "quadmodel").rglob("*.py") if p != INPUTS)
TESTS = sorted((ROOT / "tests").glob("*.py"))
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.slow
@pytest.mark.parametrize("paths, allowed", [(PACKAGE, ALLOWED_PACKAGE),
                                            (TESTS, ALLOWED_TESTS),
                                            (NOTEBOOKS, ALLOWED_NOTEBOOKS)],
                         ids=["quadmodel", "tests", "notebooks"])
def test_no_printed_value_is_typed_outside_data(paths, allowed):
    problems, used = hits_in(paths, allowed)
    assert not problems, ("printed values typed as literals; read them through "
                          "quadmodel.published:\n" + "\n".join(problems))
    assert not set(allowed) - used, f"stale allow-list entries: {set(allowed) - used}"


def test_the_search_covers_the_package_but_not_its_inputs():
    names = {p.relative_to(ROOT).as_posix() for p in PACKAGE}
    assert {"quadmodel/control/closedloop.py", "quadmodel/model/calibration.py",
            "quadmodel/scorecard.py", "quadmodel/published.py"} <= names
    assert "quadmodel/model/parameters.py" not in names
    assert len(TESTS) > 10 and len(NOTEBOOKS) > 10
    # The inputs are the only place eq. 4.4's coefficients may be typed: the detector sees
    # them there.
    assert find_printed_literals(INPUTS.read_text())


# --- the detector on small sources -------------------------------------------------------------

def _rules(source: str) -> list[tuple[str, str]]:
    return [(h.text, h.rule) for h in find_printed_literals(source)]


def test_detector_catches_the_margins_closedloop_used_to_type():
    hits = _rules('PRINTED_MARGINS = {"x": (6.69, 105.0), "y": (6.82, 106.0), '
                  '"z": (31.2, 109.0)}\n')
    assert hits == [(t, "distinctive") for t in ("6.69", "105.0", "6.82", "106.0", "31.2",
                                                 "109.0")]
    # Under another name, inside a function, as a list: still each of them.
    hits = _rules("def margins():\n    return {'x': [6.69, 105.0], 'z': [31.2, 109.0]}\n")
    assert [t for t, _ in hits] == ["6.69", "105.0", "31.2", "109.0"]


def test_detector_catches_short_printed_numbers_where_they_appear_as_printed():
    assert _rules('FLIGHT_PHASE_LAG_LQ = {"x": 45.0, "y": 45.0, "z": 20.0}\n') == [
        ("45.0", "printed run")]
    assert _rules("K = [4.17, 1.70]\n") == [("4.17", "distinctive")]
    assert _rules("K = [41.7, 1.70]\n") == []                # not a printed vector
    assert _rules("K = np.array([1.7, 0.45])\n") == []        # two rows' last entries
    assert _rules("K_V3 = (1.70, 0.005)\n") == [("1.70", "value-tolerance pair")]
    assert _rules("PRINTED_CUTOFF = 2.0\n") == [("2.0", "named as printed")]
    assert _rules("lag = {'x': 60, 'y': 60, 'z': 90}\n") == [("60", "printed run")]
    # Table 14.2, PID, positive steps x, y, z; Table 14.4 mean |r_x|, PID and LQ.
    assert _rules("rise = [1.5, 1.7, 3.2, np.nan]\n") == [("1.5", "printed run")]
    assert _rules("mean = {'rx': [0.10, 0.09]}\n") == [("0.10", "printed run")]


def test_detector_sees_signs_units_and_nesting():
    assert _rules("p.replace(If=-0.3559)\n") == [("-0.3559", "distinctive")]
    assert _rules("a = np.log(0.9964) / 0.01\n") == [("0.9964", "distinctive")]
    # eq. 3.26 = -eq. A.4 (four scalar entries): the 4-digit a0 gives it away.
    assert _rules("c = [-0.0000018, 0.000055, 0.064, -6.075]\n") == [("-6.075", "distinctive")]
    assert _rules("def f():\n    return {'k': [1, (2, 0.6096)]}\n") == [("0.6096", "distinctive")]


def test_detector_leaves_coincidences_and_published_reads_alone():
    assert _rules("x = np.zeros(15)\nt = np.linspace(0, 25, 100)\nw = (1.0, 1.0)\n"
                  "g = [2.0, 2.0, 2.0]\nf = (45, 0.5)\nstyle = {'a': 110, 'b': 10, 'c': 11}\n"
                  "v = published.value('eq-13.16-gm-x')\n"
                  "printed = published.printed('eq-11.30-poles', 14)\n"
                  "s = '6.69 dB'  # 105 deg\n") == []


def test_significant_digits_and_plain_numbers():
    assert [significant_digits(x) for x in (0.1234, 205.0, 1.80, 0.0, 235000, 6.075e-5)] == [
        4, 3, 2, 0, 3, 4]
    assert plain(10) and plain(-2.0) and plain(0.5) and not plain(45) and not plain(0.25)


# --- the accessors -----------------------------------------------------------------------------

def test_printed_pairs_a_number_with_its_tolerance():
    one = published.printed("fig-8.8-phase-margin")
    assert one == (published.value("fig-8.8-phase-margin"),
                   published.half_unit("fig-8.8-phase-margin"))
    assert isinstance(one.value, float) and one.tolerance == one[1]
    # Per-element tolerances of a vector entry.
    poles = [published.printed("eq-11.30-poles", k) for k in range(15)]
    assert [p.tolerance for p in poles] == published.entry("eq-11.30-poles")["tolerance"]
    assert published.printed("eq-11.30-poles", -1) == poles[14]
    with pytest.raises(published.PublishedError, match="pass the index"):
        published.printed("eq-11.30-poles")
    with pytest.raises(published.PublishedError, match="no index 15"):
        published.printed("eq-11.30-poles", 15)
    with pytest.raises(published.PublishedError, match="without an index"):
        published.printed("fig-8.8-phase-margin", 0)
    with pytest.raises(published.PublishedError, match="no entry"):
        published.printed("eq-99.9")


def test_printed_margins_are_the_eq_13_13_to_13_18_entries():
    for axis, (gm_id, pm_id) in published.MARGIN_ENTRIES.items():
        gm, pm = published.printed_margins(axis)
        assert gm == published.printed(gm_id) and pm == published.printed(pm_id)
        assert published.entry(gm_id)["unit"] == "dB"
        assert published.entry(pm_id)["unit"] == "deg"
        assert published.entry(gm_id)["source"].startswith("eq. 13.1")
    with pytest.raises(published.PublishedError, match="not 'psi'"):
        published.printed_margins("psi")


def test_flight_values_are_the_rows_of_the_flight_tables():
    rows = published.flight_values()
    assert len(rows) == len({(r["table"], r["controller"], r["axis"], r["direction"],
                              r["metric"]) for r in rows})
    assert all(isinstance(r["value"], float) for r in rows)
    rows[0]["value"] = None                               # a copy: the cache is untouched
    assert published.flight_values()[0]["value"] is not None
    one = next(r for r in published.flight_values() if r["direction"])
    assert published.flight_value(one["table"], one["controller"], one["axis"],
                                  one["metric"], one["direction"]) == one["value"]
    with pytest.raises(published.PublishedError, match="no flight value"):
        published.flight_value("14.2", "PID", "psi", "rise_time", "positive")


def test_flight_lags_are_the_ch_14_3_rows():
    for controller in ("PID", "LQ"):
        lags = published.flight_lags(controller)
        assert set(lags) == {"x", "y", "z"}
        assert lags == {r["axis"]: r["value"] for r in published.flight_values()
                        if r["table"] == "ch-14.3" and r["controller"] == controller}
    # The LQ lags are also the scorecard entry that compares them with the model.
    assert list(published.flight_lags("LQ").values()) == published.value("ch-14.3-lq-phase-lag")
    with pytest.raises(published.PublishedError, match="PID or LQ"):
        published.flight_lags("MPC")


def test_a_malformed_flight_table_is_named(tmp_path):
    bad = tmp_path / "f.csv"
    bad.write_text("# comment\ntable,controller,axis,value\n14.1,PID,x,0.1\n")
    with pytest.raises(published.PublishedError, match="missing column"):
        published.flight_values(bad)
    bad.write_text("table,controller,axis,direction,metric,value,unit,qualifier,source\n"
                   "14.1,PID,x,,mean_abs,abc,m,,s\n")
    with pytest.raises(published.PublishedError, match="row 1: value 'abc'"):
        published.flight_values(bad)
