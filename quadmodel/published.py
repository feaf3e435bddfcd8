"""The one reader of the values the report prints: ``data/published.toml``, each entry with
its source (equation, table, section), unit, tolerance and expected verdict.

Code that needs a printed number (the scorecard, the calibration of the unpublished mass,
the closed-loop analysis, the tests and the notebooks) reads it here by entry id, so a
printed number is typed once, in ``data/``. `printed` pairs a number with its tolerance,
`printed_margins` gives eq. 13.13-13.18 per axis, and `flight_value` / `flight_lags` read the
ch. 14 flight values of ``data/flight_tables.csv``. The model's *input* parameters
(transfer-function coefficients, weights) live in `quadmodel.model.parameters` with their
sources. ``tests/test_published.py`` fails when a printed number is typed anywhere else.
"""

from __future__ import annotations

import copy
import csv
import tomllib
from pathlib import Path
from typing import NamedTuple

from quadmodel.errors import QuadmodelError
from quadmodel.memo import memo

__all__ = ["DATA", "PUBLISHED", "FLIGHT_TABLES", "VERDICTS", "EVIDENCE", "MARGIN_ENTRIES",
           "PublishedError", "Printed", "load", "entry", "value", "half_unit", "printed",
           "printed_margins", "flight_values", "flight_value", "flight_lags", "FLIGHT_KEYS",
           "FLIGHT_TOLERANCE_FLOOR", "flight_tolerance"]

#: The repository's data folder (tables typed from the report, logs, published values).
DATA = Path(__file__).resolve().parent.parent / "data"
PUBLISHED = DATA / "published.toml"
#: The flight values of ch. 14 (Tables 14.1-14.4, the ch. 14.3 phase lags), one row each.
FLIGHT_TABLES = DATA / "flight_tables.csv"
#: Verdicts of `quadmodel.scorecard` (the rules are in its docstring and the table's header).
VERDICTS = ("match", "uninformative", "deviates", "inconsistent", "not computed")
#: What a verdict proves: computed from inputs not fitted to the entry; fitted to it (or to
#: a number that determines it); from the project's synthetic logs; the report's own
#: arithmetic re-checked; the project's own simulated result against its own goal (no
#: printed value exists, e.g. ch. 16's landing rates).
EVIDENCE = ("independent", "calibrated", "synthetic", "arithmetic", "goal")

_REQUIRED = ("id", "source", "quantity", "unit", "published", "kind", "tolerance", "expected",
             "evidence", "evidence_basis")
_FLIGHT_COLUMNS = ("table", "controller", "axis", "direction", "metric", "value", "unit",
                   "qualifier", "source")
#: eq. 13.13-13.18: the entries of the closed-loop 'gain margin' [dB] and 'phase margin'
#: [deg] of each referenced axis.
MARGIN_ENTRIES = {"x": ("eq-13.16-gm-x", "eq-13.13-pm-x"),
                  "y": ("eq-13.17-gm-y", "eq-13.14-pm-y"),
                  "z": ("eq-13.18-gm-z", "eq-13.15-pm-z")}


class PublishedError(QuadmodelError):
    """A malformed ``published.toml`` entry, or an entry id that does not exist."""


def _numbers(value) -> list:
    return value if isinstance(value, list) else [value]


def _check_entry(path: Path, e: dict) -> None:
    """The optional fields' types and the rules that tie fields together."""
    name = f"{path}: {e['id']}"
    if e["kind"] not in ("scalar", "vector", "set"):
        raise PublishedError(f"{name}: kind must be scalar, vector or set")
    if e["expected"] not in VERDICTS:
        raise PublishedError(f"{name}: expected must be one of {VERDICTS}")
    if e["evidence"] not in EVIDENCE:
        raise PublishedError(f"{name}: evidence must be one of {EVIDENCE}, got "
                             f"{e['evidence']!r}")
    if not (isinstance(e["evidence_basis"], str) and e["evidence_basis"].strip()):
        raise PublishedError(f"{name}: evidence_basis must say what the entry depends on")
    widened = e.get("widened", False)
    if not isinstance(widened, bool):
        raise PublishedError(f"{name}: widened must be true or false, got {widened!r}")
    basis = e.get("tolerance_basis", "")
    if widened and not (isinstance(basis, str) and basis.strip()):
        raise PublishedError(f"{name}: widened = true needs a tolerance_basis saying why")
    scale = e.get("scale")
    if scale is not None and not (isinstance(scale, (int, float))
                                  and not isinstance(scale, bool) and 0 < scale < float("inf")):
        raise PublishedError(f"{name}: scale must be a positive number, got {scale!r}")
    values, tols = _numbers(e["published"]), _numbers(e["tolerance"])
    if len(tols) == 1:
        tols = tols * len(values)
    if scale is None and any(v == 0 and t != 0 for v, t in zip(values, tols)):
        raise PublishedError(f"{name}: a printed 0 with a tolerance > 0 needs scale (the "
                             "magnitude the 10 % rule of an uninformative window uses)")


#: The keys of a ``published_flight`` table: one row of ``flight_tables.csv``.
FLIGHT_KEYS = ("table", "controller", "axis", "direction", "metric")
#: The least tolerance of a held-out flight cell, as a fraction of its printed value: the
#: report's flight numbers are read off plots ("found through inspection", ch. 14).
FLIGHT_TOLERANCE_FLOOR = 0.20


def _resolve_flight(path: Path, e: dict) -> None:
    """``published_flight = {table, controller, axis, direction, metric}``: the entry's
    published value is that row of ``flight_tables.csv`` (typed once, there); ``tolerance =
    "flight"`` is `flight_tolerance` of the row."""
    name = f"{path}: {e.get('id')}"
    keys = e["published_flight"]
    if not isinstance(keys, dict) or set(keys) - set(FLIGHT_KEYS) or not {
            "table", "controller", "axis", "metric"} <= set(keys):
        raise PublishedError(f"{name}: published_flight must be a table of {FLIGHT_KEYS} "
                             "(direction may be left out)")
    key = tuple(str(keys.get(k, "")) for k in FLIGHT_KEYS)
    e["published"] = flight_value(key[0], key[1], key[2], key[4], key[3])
    if e.get("tolerance") == "flight":
        e["tolerance"] = flight_tolerance(*key)


@memo(8)
def _load(path: Path, stamp: tuple[int, int] | None = None) -> tuple[dict, ...]:
    del stamp  # part of the cache key only: an edited file is read again
    try:
        with open(path, "rb") as fh:
            entries = tomllib.load(fh).get("entry", [])
    except OSError as exc:
        raise PublishedError(f"{path}: cannot read the published table ({exc.strerror}); "
                             "give --published a readable TOML file of [[entry]] tables"
                             ) from None
    except UnicodeDecodeError:
        raise PublishedError(f"{path}: not a text file, so not a published table; give "
                             "--published a TOML file of [[entry]] tables like "
                             "data/published.toml") from None
    except tomllib.TOMLDecodeError as exc:
        raise PublishedError(f"{path}: not valid TOML ({exc}); fix the file or start from "
                             "a copy of data/published.toml") from None
    by_id = {e.get("id"): e for e in entries}
    for e in entries:
        if "published_from" in e:
            source = by_id.get(e["published_from"])
            if source is None or "published" not in source:
                raise PublishedError(f"{path}: {e.get('id')}: published_from names no entry "
                                     f"with a published value: {e['published_from']!r}")
            e["published"] = source["published"]
    for e in entries:
        if "published_flight" in e:
            _resolve_flight(path, e)
    seen = set()
    for k, e in enumerate(entries):
        missing = [f for f in _REQUIRED if f not in e]
        if missing:
            raise PublishedError(f"{path}: entry {k} ({e.get('id', '?')}) lacks {missing}")
        if e["id"] in seen:
            raise PublishedError(f"{path}: duplicate id {e['id']!r}")
        _check_entry(path, e)
        seen.add(e["id"])
    return tuple(entries)


def _stamp(path: Path) -> tuple[int, int] | None:
    try:
        stat = path.stat()
    except OSError:
        return None  # _load names the problem
    return stat.st_mtime_ns, stat.st_size


def load(path: Path | str = PUBLISHED) -> list[dict]:
    """Entries of ``published.toml`` (a fresh copy each call), checked for required fields,
    unique ids, known kinds, verdicts and evidence kinds, and the ``widened`` / ``scale``
    rules; ``published_from`` is resolved to the named entry's numbers. Read again when the
    file changes."""
    path = Path(path).resolve()
    return copy.deepcopy(list(_load(path, _stamp(path))))


def entry(entry_id: str) -> dict:
    """The entry `entry_id` of ``data/published.toml`` (a copy)."""
    path = PUBLISHED.resolve()
    for e in _load(path, _stamp(path)):
        if e["id"] == entry_id:
            return copy.deepcopy(e)
    raise PublishedError(f"no entry {entry_id!r} in {PUBLISHED}")


def value(entry_id: str, index: int | None = None):
    """The printed number(s) of entry `entry_id`; ``index`` picks one element of a vector."""
    v = entry(entry_id)["published"]
    return v if index is None else v[index]


def half_unit(entry_id: str, index: int | None = None) -> float:
    """The entry's stated tolerance (half a unit in the last printed digit unless it is
    flagged ``widened`` and its ``tolerance_basis`` says otherwise); ``index`` picks one
    element of a vector."""
    tol = entry(entry_id)["tolerance"]
    if isinstance(tol, list):
        return float(tol[0 if index is None else index])
    return float(tol)


class Printed(NamedTuple):
    """One printed number and its stated tolerance, in the entry's unit."""

    value: float
    tolerance: float


def printed(entry_id: str, index: int | None = None) -> Printed:
    """`value` and `half_unit` of one printed number as a pair; `index` picks one element
    of a vector entry (required there)."""
    v = value(entry_id)
    if isinstance(v, list):
        if index is None:
            raise PublishedError(f"{entry_id} holds {len(v)} numbers: pass the index of one")
        if not -len(v) <= index < len(v):
            raise PublishedError(f"{entry_id} holds {len(v)} numbers: no index {index}")
        v = v[index]
    elif index is not None:
        raise PublishedError(f"{entry_id} holds one number: call printed() without an index")
    return Printed(float(v), half_unit(entry_id, index))


def printed_margins(axis: str) -> tuple[Printed, Printed]:
    """``(gain margin [dB], phase margin [deg])`` printed for the closed loop ``r -> axis``
    (eq. 13.13-13.18), each with its tolerance."""
    if axis not in MARGIN_ENTRIES:
        raise PublishedError(f"eq. 13.13-13.18 print margins for {sorted(MARGIN_ENTRIES)}, "
                             f"not {axis!r}")
    gm, pm = MARGIN_ENTRIES[axis]
    return printed(gm), printed(pm)


@memo(4)
def _flight_rows(path: Path) -> tuple[dict, ...]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    if not rows:
        raise PublishedError(f"{path}: no flight values")
    missing = [c for c in _FLIGHT_COLUMNS if c not in rows[0]]
    if missing:
        raise PublishedError(f"{path}: missing column(s) {missing}")
    for k, row in enumerate(rows):
        try:
            row["value"] = float(row["value"])
        except ValueError:
            raise PublishedError(f"{path}: row {k + 1}: value {row['value']!r} is not a "
                                 "number") from None
    return tuple(rows)


def flight_values(path: Path | str = FLIGHT_TABLES) -> list[dict]:
    """Rows of ``flight_tables.csv`` (a fresh copy each call): table, controller, axis,
    direction, metric, value (float), unit, qualifier, source."""
    return copy.deepcopy(list(_flight_rows(Path(path).resolve())))


def flight_value(table: str, controller: str, axis: str, metric: str,
                 direction: str = "") -> float:
    """The one flight value printed for these keys (e.g. ``("14.2", "PID", "x",
    "rise_time", "positive")``), in the unit of its row."""
    key = (table, controller, axis, direction, metric)
    for row in _flight_rows(FLIGHT_TABLES.resolve()):
        if (row["table"], row["controller"], row["axis"], row["direction"],
                row["metric"]) == key:
            return row["value"]
    raise PublishedError(f"no flight value for table={table!r}, controller={controller!r}, "
                         f"axis={axis!r}, direction={direction!r}, metric={metric!r} in "
                         f"{FLIGHT_TABLES}")


def flight_lags(controller: str) -> dict[str, float]:
    """ch. 14.3: phase lag [deg] of the flights behind the pi/4 rad/s sinusoids (Fig. 14.8,
    Appendix A.4), per axis, for ``"PID"`` or ``"LQ"``; the report says "approximately"."""
    lags = {row["axis"]: row["value"] for row in _flight_rows(FLIGHT_TABLES.resolve())
            if row["table"] == "ch-14.3" and row["metric"] == "lag_deg"
            and row["controller"] == controller}
    if not lags:
        raise PublishedError(f"no ch. 14.3 phase lags for controller {controller!r} "
                             "(PID or LQ)")
    return lags


def _siblings(key: tuple) -> list[tuple]:
    table, controller, axis, direction, metric = key
    if direction:
        other = {"positive": "negative", "negative": "positive"}[direction]
        return [(table, controller, axis, other, metric)]
    if axis in ("x", "y") and table in ("14.4", "ch-14.3"):
        return [(table, controller, {"x": "y", "y": "x"}[axis], direction, metric)]
    return []


def flight_tolerance(table: str, controller: str, axis: str, direction: str, metric: str
                     ) -> float:
    """The held-out tolerance of one flight cell, in its unit: the flight's own variability
    where the report shows it, half the spread between the cell and its printed sibling (the
    other step direction of the same axis, Tables 14.2-14.3; the other horizontal axis of the
    same controller, Table 14.4 and the ch. 14.3 lags), and at least
    `FLIGHT_TOLERANCE_FLOOR` of the printed value."""
    key = (table, controller, axis, direction, metric)
    value = flight_value(table, controller, axis, metric, direction)
    spread = [abs(value - flight_value(k[0], k[1], k[2], k[4], k[3])) / 2
              for k in _siblings(key)]
    return max([FLIGHT_TOLERANCE_FLOOR * abs(value), *spread])
