"""The reproduction scorecard: every number in ``data/published.toml`` next to the value the
package computes (`quadmodel.claims`), the tolerance, the evidence kind and a verdict.

This is the only module that joins computed and published values.

**The tolerance rule.** An entry's stated ``tolerance`` is half a unit in the last printed
digit; the computed side adds the rounding of the report's own printed inputs propagated
into the result, where the inputs are printed and rounded (`claims.Computed`). An entry whose
window is wider than that (a word such as "about", a value read off a plot, a confidence
interval, one sample time of a simulated metric) is flagged ``widened = true`` and says why
in ``tolerance_basis``; the outputs mark it.

**Verdicts.** ``deviates`` when any element's error exceeds its total tolerance (stated +
computed side); otherwise ``uninformative`` when any element's total tolerance exceeds
`UNINFORMATIVE_FRACTION` (10 %) of the printed magnitude, since a window that wide would let
almost any model "match"; otherwise ``match``. A printed 0 has no magnitude: there the
entry's ``scale`` (the size of what the claim is about, e.g. the 1-m step) is used, and a
zero without a ``scale`` is informative only at a total tolerance of 0 (an exact count).
``inconsistent`` instead of ``deviates`` when a computed demonstration shows that no plant
can reach the printed value with the printed gains (`claims.Computed.inconsistent`, from
`quadmodel.studies.inconsistency`; the row's ``inconsistency`` says why); a value that
reproduces is never called inconsistent. ``not computed`` when the package has no function
for the entry.

**Evidence kinds** (``evidence`` in the table): ``independent`` (computed from inputs that
were not fitted to the entry), ``calibrated`` (the number, or one that determines it, was
used to fit m, I_f or Q2: a match is a consistency check), ``synthetic`` (from the project's
own logs in ``data/synthetic``, flown with the report's numbers), ``arithmetic`` (a re-check
of the report's arithmetic on its own printed numbers), ``goal`` (the project's own simulated
result against its own goal, where the report prints nothing). The headline is the independent
matches (`headline`); `check` lists the entries whose verdict differs from ``expected``.
"""

from __future__ import annotations

from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass
import hashlib
import pickle
import re
from importlib import metadata
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from quadmodel.memo import memo
from quadmodel import files
from quadmodel.claims import COMPUTE, SYNTHETIC, Computed, match_sets, rounding_envelope
from quadmodel.control import design_check
from quadmodel.model.parameters import Parameters
from quadmodel.published import (EVIDENCE, PUBLISHED, VERDICTS, PublishedError,
                                 load as load_published)

__all__ = ["ScorecardError", "UNINFORMATIVE_FRACTION", "Computed", "Row", "match_sets",
           "rounding_envelope", "SYNTHETIC", "COMPUTE", "evaluate", "flight_comparison",
           "scorecard", "check", "summary", "headline", "to_json", "to_text", "check_text",
           "to_frame", "short_value", "short_quantity", "ABBREVIATIONS", "compact_legend",
           "to_compact_frame", "chapter_of", "by_chapter", "to_markdown",
           "computations", "cached_scorecard", "CACHE"]

#: Malformed entries raise the published-table error (one class for both modules).
ScorecardError = PublishedError

#: Where `computations` keeps its results (git-ignored build output).
CACHE = Path(__file__).resolve().parent.parent / "build" / "cache"

#: An entry whose total tolerance exceeds this fraction of the printed magnitude (of any
#: element) is ``uninformative``, not ``match``.
UNINFORMATIVE_FRACTION = 0.10


@dataclass(frozen=True)
class Row:
    id: str
    source: str
    quantity: str
    unit: str
    evidence: str
    published: float | list[float]
    computed: float | list[float] | None
    tolerance: float | list[float]
    input_tolerance: float | list[float]
    widened: bool
    tolerance_basis: str
    verdict: str
    expected: str
    note: str
    max_error: float | None
    inconsistency: str = ""


def _verdict(err: np.ndarray, total: np.ndarray, magnitude: np.ndarray) -> str:
    # A value that is not finite (no crossover, never settles: a stable design under --set
    # can give one) does not reproduce a printed number; nan would pass every comparison.
    if not np.all(np.isfinite(err)) or np.any(err > total + 1e-12):
        return "deviates"
    # A relative margin keeps a tolerance of exactly 10 % (0.5 on a printed 5) informative.
    if np.any(total > UNINFORMATIVE_FRACTION * magnitude * (1 + 1e-9)):
        return "uninformative"
    return "match"


def evaluate(entry: dict, p: Parameters, result: Computed | None = None) -> Row:
    """Compute one entry and give its verdict (see the module docstring); `result`: its
    computation (``COMPUTE[id](p)``) when already known."""
    fn = COMPUTE.get(entry["id"])
    base = dict(id=entry["id"], source=entry["source"], quantity=entry["quantity"],
                unit=entry["unit"], evidence=entry.get("evidence", ""),
                published=entry["published"], tolerance=entry["tolerance"],
                widened=bool(entry.get("widened", False)),
                tolerance_basis=entry.get("tolerance_basis", ""),
                expected=entry["expected"], note=entry.get("note", ""))
    if fn is None:
        return Row(**base, computed=None, input_tolerance=0.0, verdict="not computed",
                   max_error=None)
    result = fn(p) if result is None else result
    pub = np.atleast_1d(np.asarray(entry["published"], dtype=float))
    com = np.atleast_1d(np.asarray(result.value, dtype=complex))
    extra = np.broadcast_to(np.asarray(result.input_tolerance, dtype=float), com.shape)
    tol = np.asarray(entry["tolerance"], dtype=float)
    if tol.ndim and tol.shape != pub.shape:
        raise ScorecardError(f"{entry['id']}: {tol.size} tolerances for {pub.size} values")
    tol = np.broadcast_to(tol, pub.shape)
    magnitude = np.where(pub != 0, np.abs(pub), float(entry.get("scale", 0.0)))
    if pub.size != com.size:
        verdict, max_error = "deviates", None
    else:
        if entry["kind"] == "set":
            cost = np.abs(pub.astype(complex)[:, None] - com[None, :])
            rows, cols = linear_sum_assignment(cost)
            err, extra, tol, magnitude = cost[rows, cols], extra[cols], tol[rows], magnitude[rows]
        else:
            err = np.abs(pub - com)
        verdict = _verdict(err, tol + extra, magnitude)
        max_error = float(np.max(err))
    reason = result.inconsistent
    if verdict == "deviates" and reason:
        verdict = "inconsistent"
    return Row(**base, computed=result.value, input_tolerance=result.input_tolerance,
               verdict=verdict, max_error=max_error,
               inconsistency=reason if verdict == "inconsistent" else "")


def flight_comparison(p: Parameters | None = None, executor=None, **campaign):
    """Tables 14.1-14.4 and the ch. 14.3 phase lags: the simulated campaign of Appendix A.4
    (`campaign.run_campaign`, seed 14, platform path seed 0, both controllers) next to the
    flight values of ``data/flight_tables.csv``, one row per printed number. Flight against
    simulation is reported, not judged: the simulation has no disturbances, delays or
    translational damping the flights had (notebook 14). Takes about a minute."""
    import pandas as pd

    from quadmodel.studies import campaign as appendix_a4

    if p is not None and p != Parameters():
        design_check.check(p)
    options = dict(seed=14, path_seed=0) | campaign
    run = appendix_a4.run_campaign(params=p or Parameters(), executor=executor, **options)
    flight = appendix_a4.flight_values()
    flown = set(options.get("tests", range(1, 9)))
    makers = (((1, 2), appendix_a4.table_14_1), ((3, 4, 5), appendix_a4.step_table),
              ((6, 7), appendix_a4.sine_table), ((8,), appendix_a4.table_14_4))
    tables = [make(run) for tests, make in makers if flown & set(tests)]
    return pd.concat([appendix_a4.side_by_side(t, flight) for t in tables], ignore_index=True)


@memo(8)
def _cached(p: Parameters, path: Path, stamp: tuple[int, int], cache: Path | None
            ) -> tuple[Row, ...]:
    del stamp  # part of the key only: an edited table is read and judged again
    entries = load_published(path)
    computed = computations(p, [e["id"] for e in entries], cache)
    return tuple(evaluate(e, p, computed.get(e["id"])) for e in entries)


def scorecard(p: Parameters | None = None, published: Path | str | None = None,
              cache: Path | str | None = CACHE) -> list[Row]:
    """All rows of the scorecard for parameters `p` (default: the documented defaults),
    judged against the table `published` (default ``data/published.toml``); the
    computations are kept on disk in `cache` (`computations`; None: computed every time)."""
    published = PUBLISHED if published is None else published
    path = Path(published).resolve()
    try:
        stat = path.stat()
    except OSError as exc:
        raise ScorecardError(f"{published}: cannot read the published table "
                             f"({exc.strerror})") from None
    p = p or Parameters()
    if p != Parameters():
        # Overridden parameters may give no working controller: refuse with the parameter
        # named (design_check.DesignError) rather than compute on an unstable loop.
        design_check.check(p)
        design_check.check_rounding_box(p)
    cache = None if cache is None else Path(cache).resolve()
    return list(_cached(p, path, (stat.st_mtime_ns, stat.st_size), cache))


def check(rows: list[Row]) -> list[Row]:
    """The rows whose verdict differs from their ``expected`` (what ``--check`` gates on)."""
    return [r for r in rows if r.verdict != r.expected]


def summary(rows: list[Row]):
    """Verdict counts per evidence kind: a DataFrame, one row per kind (and "all"), one
    column per verdict and ``entries``."""
    import pandas as pd

    table = pd.DataFrame(0, index=[*EVIDENCE, "all"], columns=[*VERDICTS, "entries"])
    for r in rows:
        for kind in (r.evidence, "all"):
            table.loc[kind, r.verdict] += 1
            table.loc[kind, "entries"] += 1
    table.index.name = "evidence"
    return table


def headline(rows: list[Row]) -> str:
    """``"N of M independent entries match"``: the matches a reader can take as evidence."""
    independent = [r for r in rows if r.evidence == "independent"]
    n = sum(r.verdict == "match" for r in independent)
    return f"{n} of {len(independent)} independent entries match"


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, complex):
        return f"{v.real:.4g}{v.imag:+.3g}j"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _tolerance_text(r: Row) -> str:
    text = f"±{_fmt(r.tolerance)}"
    if np.any(np.asarray(r.input_tolerance, dtype=float) > 0):
        text += f" (+ computed side {_fmt(r.input_tolerance)})"
    return text


def to_json(rows: list[Row]) -> str:
    """The rows as strict JSON: complex values as ``{"re", "im"}``, NaN and infinities (a
    design that blew up under ``--set``) as ``null`` (`quadmodel.files.dumps_json`)."""
    return files.dumps_json([asdict(r) for r in rows])


def _block(r: Row, expected: bool = False) -> list[str]:
    lines = [f"{r.verdict.upper():<13} {r.id:<26} {r.source}  [{r.unit}]  {r.evidence}"]
    if expected:
        lines.append(f"    expected   {r.expected}")
    lines.append(f"    {r.quantity}")
    lines.append(f"    published  {_fmt(r.published)}")
    lines.append(f"    computed   {_fmt(r.computed)}")
    lines.append(f"    tolerance  {_tolerance_text(r)}" + ("  WIDENED" if r.widened else ""))
    if r.widened:
        lines.append(f"    widened    {r.tolerance_basis}")
    if r.inconsistency:
        lines.append(f"    why        {r.inconsistency}")
    if r.note:
        lines.append(f"    note       {r.note}")
    return lines


def _counts(table, kind: str) -> str:
    return ", ".join(f"{table.loc[kind, v]} {v}" for v in VERDICTS if table.loc[kind, v])


def to_text(rows: list[Row]) -> str:
    """Every row as a block, then the verdicts per evidence kind and the headline."""
    lines = [line for r in rows for line in _block(r)]
    table = summary(rows)
    lines += ["", "verdicts by evidence kind:"]
    for kind in EVIDENCE:
        lines.append(f"  {kind:<12} {table.loc[kind, 'entries']:>3} entries: "
                     f"{_counts(table, kind)}")
    widened = sum(r.widened for r in rows)
    lines.append(f"all: {_counts(table, 'all')} of {len(rows)} entries ({widened} widened)")
    lines.append(headline(rows))
    return "\n".join(lines)


def check_text(rows: list[Row]) -> str:
    """What ``scorecard --check`` prints: the rows whose verdict differs from ``expected``
    and a one-line count, or one summary line when there are none."""
    wrong = check(rows)
    if not wrong:
        return (f"scorecard --check: all {len(rows)} verdicts as expected; "
                f"{headline(rows)}")
    lines = [line for r in wrong for line in _block(r, expected=True)]
    lines.append(f"scorecard --check: {len(wrong)} of {len(rows)} verdicts differ from "
                 f"expected: {', '.join(r.id for r in wrong)}")
    return "\n".join(lines)


def to_frame(rows: list[Row]):
    """The scorecard as a pandas DataFrame (for the notebooks), with `headline` in
    ``attrs["headline"]``; `summary` gives the counts per evidence kind."""
    import pandas as pd

    frame = pd.DataFrame([{"id": r.id, "source": r.source, "quantity": r.quantity,
                           "evidence": r.evidence, "published": _fmt(r.published),
                           "computed": _fmt(r.computed), "tolerance": r.tolerance,
                           "widened": r.widened, "verdict": r.verdict} for r in rows])
    frame.attrs["headline"] = headline(rows)
    return frame


# --------------------------------------------------------------------------------------------
# Compact and per-chapter tables (the report prints the compact one, the appendix the rest)


def short_value(v, digits: int = 4) -> str:
    """A value in at most about a dozen characters: a number to `digits` significant
    figures, a complex one as ``re±imj`` to 3, a list of one or two as both, a longer list as
    its first element and its length (``0.098 …(18)``); ``-`` for none."""
    if v is None:
        return "-"
    if isinstance(v, (list, tuple, np.ndarray)):
        items = list(v)
        if not items:
            return "[]"
        if len(items) <= 2:
            return ", ".join(short_value(x, 3) for x in items)
        return f"{short_value(items[0], 3)} …({len(items)})"
    if isinstance(v, (complex, np.complexfloating)):
        return f"{v.real:.3g}{v.imag:+.2g}j"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}g}"
    return str(v)


_DANGLING = {"of", "the", "a", "an", "in", "on", "at", "to", "from", "and", "or", "with", "by",
             "for", "as"}


def short_quantity(text: str, width: int = 36) -> str:
    """The quantity's name without its parenthesised or after-colon detail, cut at a word
    boundary to at most `width` characters (an ellipsis marks a cut)."""
    head = re.split(r"\s*[(:;]", text, maxsplit=1)[0].strip() or text.strip()
    if len(head) <= width:
        return head
    words = head[:width - 1].rsplit(" ", 1)[0].rstrip(",;-— ").split(" ")
    while len(words) > 1 and words[-1].lower() in _DANGLING:
        words.pop()  # "rank of the controllability matrix of…" reads as a cut-off
    return " ".join(words) + "…"


#: The compact table's short verdicts and evidence kinds (`compact_legend` explains them).
ABBREVIATIONS = {"match": "match", "uninformative": "uninf.", "deviates": "dev.",
                 "inconsistent": "incons.", "not computed": "n.c.", "independent": "indep.", "calibrated": "calib.",
                 "synthetic": "synth.", "arithmetic": "arith.", "goal": "goal"}


def compact_legend(rows: list[Row]) -> str:
    """The sentence that explains `to_compact_frame`'s abbreviations, naming only the verdicts
    and kinds that occur in `rows`, and where the full values are (Appendix B)."""
    def explained(words):
        return ", ".join(f"{ABBREVIATIONS[w]} = {w}" for w in words
                         if ABBREVIATIONS[w] != w)
    verdicts = explained(v for v in VERDICTS if any(r.verdict == v for r in rows))
    kinds = explained(k for k in EVIDENCE if any(r.evidence == k for r in rows))
    parts = [f"verdicts: {verdicts}" if verdicts else "", f"kinds: {kinds}" if kinds else ""]
    text = "; ".join(p for p in parts if p)
    return ((f"Abbreviations, {text}. " if text else "")
            + "Values rounded to four figures, a list as its first element …(length); every "
            "value in full, with its tolerance and source, in Appendix B.")


def to_compact_frame(rows: list[Row], width: int = 30):
    """One short row per entry, narrow enough for one A4 line at 8 pt (the report build's
    table measure, ``templates/kernel_startup.py``): indexed by the entries' ids, with ``quantity``
    (`short_quantity` to `width` characters), ``published`` and ``computed``
    (`short_value`), ``verdict`` and ``kind`` (the evidence kind), both abbreviated
    (`ABBREVIATIONS`); `headline` in ``attrs["headline"]``, `compact_legend` in
    ``attrs["legend"]``. The full values are `to_markdown`'s (the appendix)."""
    import pandas as pd

    frame = pd.DataFrame([{"quantity": short_quantity(r.quantity, width),
                           "published": short_value(r.published),
                           "computed": short_value(r.computed),
                           "verdict": ABBREVIATIONS.get(r.verdict, r.verdict),
                           "kind": ABBREVIATIONS.get(r.evidence, r.evidence)} for r in rows],
                         index=[r.id for r in rows],
                         columns=pd.Index(["quantity", "published", "computed", "verdict",
                                           "kind"], name="id"))
    # "id" as the columns' name, not the index's: one header row, "id" above the ids
    frame.attrs["headline"] = headline(rows)
    frame.attrs["legend"] = compact_legend(rows)
    return frame


_CHAPTER = re.compile(r"(?:Table|eq\.|ch\.|Fig\.|Appendix)\s*([0-9]+|[A-Z])(?=[.\s,/)]|$)")


def chapter_of(source: str) -> str:
    """The report chapter an entry's ``source`` names first: "Table 14.2" -> "14",
    "eq. A.4 / eq. 3.26" -> "A", "Appendix A.3, Table A.2" -> "A"; "" when none is named."""
    m = _CHAPTER.search(source)
    return m.group(1) if m else ""


def _chapter_key(label: str) -> tuple:
    return (0, int(label), "") if label.isdigit() else (1, 0, label)


def by_chapter(rows: list[Row]) -> dict[str, list[Row]]:
    """The rows grouped by `chapter_of` their source, chapters in the report's order
    (3 < 14 < A); entries naming no chapter under ""."""
    groups: dict[str, list[Row]] = {}
    for r in rows:
        groups.setdefault(chapter_of(r.source), []).append(r)
    return {k: groups[k] for k in sorted(groups, key=_chapter_key)}


_MARKDOWN_SPECIALS = re.compile(r"([\\`*_{}\[\]<>#+|~^$])")


def _md(text) -> str:
    # Escaped so that Markdown and MathJax read the text as text: "H_phi -> H_theta" is no
    # emphasis, "s^k" no superscript, "$" no maths, a leading "#" no heading.
    return _MARKDOWN_SPECIALS.sub(r"\\\1", str(text))


def to_markdown(rows: list[Row], notes: bool = True) -> str:
    """Every value of the rows as Markdown (for the appendix), one block per entry: the id in
    bold and the quantity, then source, unit, evidence kind and verdict, and as a list the
    published and computed values in full (every element of a vector), the tolerance (stated
    and computed side), why it was widened, and (with `notes`) the entry's note. Nothing is
    wider than the line: the values wrap between elements. A widening reason or note the
    previous entry already gave in full is referred to by that entry's id, not repeated
    (the ch. 14 flight cells share theirs)."""
    blocks = []
    said: dict[str, str] = {}  # text -> id of the entry that printed it

    def once(text: str, r: Row) -> str:
        if text in said:
            return f"as for {_md(said[text])}"
        said[text] = r.id
        return _md(text)

    for r in rows:
        items = [f"published: {_md(_fmt(r.published))}", f"computed: {_md(_fmt(r.computed))}",
                 f"tolerance: {_md(_tolerance_text(r))}"
                 + (f"; *widened*: {once(r.tolerance_basis, r)}" if r.widened else "")]
        if r.inconsistency:
            items.append(f"inconsistent: {_md(r.inconsistency)}")
        if notes and r.note:
            items.append(f"note: {once(r.note, r)}")
        unit = f"unit {_md(r.unit)}" if r.unit.strip() not in ("", "-") else "no unit"
        head = (f"**{_md(r.id)}**: {_md(r.quantity)}  \n"
                f"{_md(r.source)}; {unit}; {r.evidence}; verdict **{r.verdict}**")
        blocks.append(head + "\n\n" + "\n".join(f"- {item}" for item in items))
    return "\n\n".join(blocks)


# --------------------------------------------------------------------------------------------
# Computations cached on disk: several notebooks, the command line and the tests show the
# scorecard, each in its own process, and judging a table against them takes milliseconds



def _fingerprint(p: Parameters) -> str:
    # Everything a computation depends on: the package's code, its data (the calibrated
    # plant, the flight tables, the default published table that some claims read as
    # inputs), the parameters and the numerical stack. Not the table being judged.
    h = hashlib.sha256(repr(p).encode())
    package = Path(__file__).resolve().parent
    data = Path(PUBLISHED).resolve().parent
    for f in [*sorted(package.rglob("*.py")), *sorted(x for x in data.rglob("*") if x.is_file())]:
        h.update(str(f.name).encode())
        h.update(f.read_bytes())
    for dist in ("numpy", "scipy", "control", "pandas"):
        try:
            h.update(f"{dist}={metadata.version(dist)}".encode())
        except metadata.PackageNotFoundError:
            h.update(dist.encode())
    return h.hexdigest()[:24]


def _stored(target: Path | None) -> dict[str, Computed]:
    if target is None:
        return {}
    try:
        stored = pickle.loads(target.read_bytes())
    except (OSError, pickle.PickleError, EOFError, AttributeError, TypeError):
        return {}  # not cached yet, or written by an older Computed: computed again
    ok = isinstance(stored, dict) and all(isinstance(v, Computed) for v in stored.values())
    return stored if ok else {}


@contextmanager
def _exclusive(target: Path | None):
    """Hold an exclusive lock beside `target` (POSIX ``flock``), so that processes started
    side by side on a cold cache (the report's kernels, the test workers) compute once and
    the others read; without ``fcntl`` or a writable folder, no lock."""
    try:
        import fcntl
        target.parent.mkdir(parents=True, exist_ok=True)
        handle = open(target.with_suffix(".lock"), "a")
    except (ImportError, OSError, AttributeError):
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            with suppress(OSError):
                fcntl.flock(handle, fcntl.LOCK_UN)


def computations(p: Parameters, ids, cache: Path | str | None = CACHE) -> dict[str, Computed]:
    """``COMPUTE[i](p)`` for each of `ids` that has a computation, kept on disk in `cache`
    under a fingerprint of the package's code, its data and `p`: the first call computes
    (about 25 s of CPU for the whole table: the 2000 simulated landings of ch. 15 and the
    ch. 14 campaign), later ones, in any process, read them (well under a second), whatever
    published table they judge; a process that finds another computing waits for it. Any
    edit to code or data changes the fingerprint; an unreadable or unwritable cache is
    recomputed, not an error."""
    target = None
    if cache is not None:
        try:
            target = Path(cache) / f"computed-{_fingerprint(p)}.pkl"
        except OSError:
            target = None
    wanted = [i for i in dict.fromkeys(ids) if i in COMPUTE]
    known = _stored(target)
    if all(i in known for i in wanted):
        return known
    with _exclusive(target):
        known = _stored(target)             # another process may have written it meanwhile
        missing = [i for i in wanted if i not in known]
        known = {**known, **{i: COMPUTE[i](p) for i in missing}}
        if missing and target is not None:
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                files.write_bytes(target, pickle.dumps(known))
            except (OSError, files.OutputError):
                pass  # a read-only checkout computes every time
    return known


def cached_scorecard(p: Parameters | None = None, published: Path | str | None = None,
                     cache: Path | str | None = None) -> list[Row]:
    """`scorecard` with its computations kept in `cache` (default `CACHE`)."""
    return scorecard(p, published, CACHE if cache is None else cache)
