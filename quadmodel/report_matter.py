"""The report's front and back matter: the title page (the original credited, the workbook's
licence, version and build date) for the PDF and the HTML index, and the bibliography of
``data/references.toml``.

The version is ``git describe --always --dirty`` and the build date the date of the HEAD
commit (``git log -1 --format=%cs``), so building the same commit twice gives the same
document; outside a git checkout they fall back to ``pyproject.toml``'s version and to
``SOURCE_DATE_EPOCH`` (the reproducible-builds convention), else today's date.
"""

from __future__ import annotations

import datetime as dt
import html
import os
import re
import subprocess
import tomllib
from dataclasses import dataclass
from pathlib import Path

from quadmodel.errors import QuadmodelError
from quadmodel.plotting import latex_escape

__all__ = ["ROOT", "REFERENCES", "ORIGINAL", "BibliographyError", "Reference", "git_describe",
           "version", "build_date", "licence", "titlepage_latex", "front_matter_html",
           "load_references", "cite_key", "bibliography_markdown", "cited_author_years"]

ROOT = Path(__file__).resolve().parent.parent
REFERENCES = ROOT / "data" / "references.toml"

#: The report the workbook re-derives, as its front matter prints it. The text extraction
#: names the group, not its six students, so the credit goes to the group.
ORIGINAL = {
    "title": "Autonomous Landing on a Moving Platform",
    "kind": "8th-semester project, Modelling and control",
    "group": "group 09gr830 (six 8th-semester students)",
    "institution": "Section for Automation and Control, Department of Electronic Systems, "
                   "Aalborg University",
    "date": "June 2009",
}


class BibliographyError(QuadmodelError, ValueError):
    """``data/references.toml`` is malformed; the message names the entry and the field."""


def _git(root: Path, *args: str) -> str:
    try:
        proc = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                              timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    return proc.stdout.strip() if proc.returncode == 0 else ""


def _pyproject_version(root: Path) -> str:
    try:
        return tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


def git_describe(folder: str | os.PathLike) -> str:
    """``git describe --always --dirty`` of the checkout holding `folder` (the nearest tag or
    the abbreviated commit, ``-dirty`` with uncommitted changes); "" outside a checkout."""
    return _git(Path(folder), "describe", "--always", "--dirty")


def version(root: str | os.PathLike = ROOT) -> str:
    """`git_describe` of `root`, else ``pyproject.toml``'s version."""
    return git_describe(root) or _pyproject_version(Path(root))


def build_date(root: str | os.PathLike = ROOT) -> str:
    """The HEAD commit's date (ISO, ``YYYY-MM-DD``), else ``SOURCE_DATE_EPOCH``'s, else
    today's."""
    found = _git(Path(root), "log", "-1", "--format=%cs")
    if re.fullmatch(r"\d{4}-\d{2}-\d{2}", found):
        return found
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "")
    if epoch.isdigit():
        return dt.datetime.fromtimestamp(int(epoch), dt.timezone.utc).date().isoformat()
    return dt.date.today().isoformat()


def licence(root: str | os.PathLike = ROOT) -> str:
    """The licence's name and holder from ``LICENSE`` ("MIT License, Copyright (c) ...")."""
    try:
        lines = [ln.strip() for ln in (Path(root) / "LICENSE").read_text().splitlines()]
    except OSError:
        return "MIT License (see pyproject.toml)"
    name = next((ln for ln in lines if ln), "")
    holder = next((ln for ln in lines if ln.lower().startswith("copyright")), "")
    return ", ".join(x for x in (name, holder) if x)


def titlepage_latex(root: str | os.PathLike = ROOT) -> str:
    """The PDF's title page (a ``titlepage`` environment)."""
    o = {k: latex_escape(v) for k, v in ORIGINAL.items()}
    return "\n".join([
        r"\begin{titlepage}\centering",
        r"\vspace*{30mm}",
        r"{\Huge\bfseries " + o["title"] + r"\par}\vspace{4mm}",
        r"{\Large An executable control-design workbook\par}\vspace{18mm}",
        r"{\large A re-derivation, in Python, of the report\par}\vspace{3mm}",
        r"{\large\itshape " + o["title"] + r"\par}\vspace{3mm}",
        r"{\large " + o["kind"] + r",\\ " + o["group"] + r",\\ " + o["institution"]
        + r",\\ " + o["date"] + r"\par}",
        r"\vfill",
        r"{\normalsize Version \texttt{" + latex_escape(version(root)) + r"}, built "
        + latex_escape(build_date(root)) + r" (date of the commit)\par}\vspace{2mm}",
        r"{\normalsize The workbook: " + latex_escape(licence(root)) + r".\\ The original report "
        r"is the work of its authors and is cited, not relicensed.\par}",
        r"\vspace*{10mm}",
        r"\end{titlepage}",
    ])


def front_matter_html(root: str | os.PathLike = ROOT) -> str:
    """The same credits as `titlepage_latex` for the HTML index (a ``<div>``)."""
    o = {k: html.escape(v) for k, v in ORIGINAL.items()}
    return (
        '<div class="front">\n'
        f"<p>An executable control-design workbook re-deriving <em>{o['title']}</em>, "
        f"{o['kind']}, {o['group']}, {o['institution']}, {o['date']}.</p>\n"
        f"<p>Version <code>{html.escape(version(root))}</code>, built "
        f"{html.escape(build_date(root))} (date of the commit). The workbook: "
        f"{html.escape(licence(root))}. The original report is the work of its authors and "
        "is cited, not relicensed.</p>\n</div>")


# --------------------------------------------------------------------------------------------
# Bibliography


@dataclass(frozen=True)
class Reference:
    key: str
    authors: tuple[str, ...]
    title: str
    year: int
    venue: str = ""
    volume: str = ""
    pages: str = ""
    doi: str = ""
    note: str = ""
    cite: str = ""


def load_references(path: str | os.PathLike = REFERENCES) -> list[Reference]:
    """The entries of ``references.toml``, in file order; each must have a key, a non-empty
    author list, a title and an integer year."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BibliographyError(f"{path}: cannot read the bibliography ({exc})") from None
    refs, seen = [], set()
    fields = set(Reference.__dataclass_fields__)
    for i, e in enumerate(data.get("reference", [])):
        name = f"{path.name} entry {i + 1} ({e.get('key', 'no key')})"
        unknown = set(e) - fields
        if unknown:
            raise BibliographyError(f"{name}: unknown field(s) {sorted(unknown)}; use {sorted(fields)}")
        if not isinstance(e.get("key"), str) or e["key"] in seen:
            raise BibliographyError(f"{name}: needs a unique string key")
        authors = e.get("authors")
        if not (isinstance(authors, list) and authors and all(isinstance(a, str) and a.strip()
                                                               for a in authors)):
            raise BibliographyError(f"{name}: authors must be a non-empty list of names")
        if not (isinstance(e.get("title"), str) and e["title"].strip()):
            raise BibliographyError(f"{name}: needs a title")
        if not isinstance(e.get("year"), int):
            raise BibliographyError(f"{name}: year must be an integer")
        seen.add(e["key"])
        refs.append(Reference(**{**e, "authors": tuple(authors)}))
    if not refs:
        raise BibliographyError(f"{path}: no [[reference]] entries")
    return refs


def _family(author: str) -> str:
    return author.split(",")[0].strip()


def cite_key(ref: Reference) -> str:
    """The author-year form: "Cheeseman & Bennett (1955)", "Wenzel et al. (2011)"."""
    if ref.cite:
        return ref.cite
    names = [_family(a) for a in ref.authors if a != "et al."]
    if len(names) == 1 and "et al." not in ref.authors:
        who = names[0]
    elif len(names) == 2 and "et al." not in ref.authors:
        who = f"{names[0]} & {names[1]}"
    else:
        who = f"{names[0]} et al."
    return f"{who} ({ref.year})"


def _given_first(author: str) -> str:
    family, _, given = author.partition(",")
    return f"{given.strip()} {family.strip()}".strip()


def _authors(ref: Reference) -> str:
    names = [_given_first(a) for a in ref.authors]
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + (" " if names[-1] == "et al." else " and ") + names[-1]


def bibliography_markdown(refs: list[Reference], heading: str = "") -> str:
    """The references as a markdown list (under `heading` if given), sorted by first author
    and year."""
    lines = [heading, ""] if heading else []
    for r in sorted(refs, key=lambda r: (_family(r.authors[0]).lower(), r.year)):
        parts = [f"{_authors(r)} ({r.year}). *{r.title}*."]
        venue = ", ".join(x for x in (r.venue, r.volume and f"vol. {r.volume}",
                                      r.pages and (f"pp. {r.pages}" if "-" in r.pages else r.pages)) if x)
        if venue:
            parts.append(venue + ".")
        if r.doi:
            parts.append(f"doi:[{r.doi}](https://doi.org/{r.doi}).")
        if r.note:
            parts.append(r.note)
        lines.append("- " + " ".join(parts))
    return "\n".join(lines) + "\n"


_CITATION = re.compile(r"([A-Z][\w-]+(?:,\s+[A-Z][\w-]+)*(?:\s+(?:&|and)\s+[A-Z][\w-]+|\s+et\s+al\.)?)"
                       r"\s+\(?((?:18|19|20)\d{2})\b")


def cited_author_years(text: str) -> set[tuple[str, int]]:
    """(first author's family name, year) of every "Name (2017", "Name et al. (2011",
    "A & B 1955" citation in `text`."""
    found = set()
    for m in _CITATION.finditer(text):
        who = m.group(1)
        if not (" et al." in who or "&" in who or " and " in who or "," in who):
            continue  # a lone capitalised word before a year ("June 2009") is no citation
        found.add((re.split(r"[,\s]", who)[0], int(m.group(2))))
    return found
