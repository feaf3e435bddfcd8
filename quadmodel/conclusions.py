"""The closing chapter (in place of the report's ch. 15), written from the scorecard: counts
by verdict and evidence kind, what reproduces, what does not and why, what is only
calibrated or synthetic, and what the workbook adds. Every number is counted from the rows."""

from __future__ import annotations

from quadmodel.published import EVIDENCE, VERDICTS
from quadmodel.scorecard import Row, by_chapter, chapter_of, headline, short_value, summary

__all__ = ["ADDED_CHAPTERS", "counts_markdown", "reproduces_markdown", "deviates_markdown",
           "inconsistent_markdown",
           "not_evidence_markdown", "adds_markdown"]

#: Chapters whose entries are the workbook's own results (ch. 15's landing attempt flown,
#: ch. 16's future work executed), not re-derivations of the report's numbers.
ADDED_CHAPTERS = ("15", "16")


def _n(n: int, word: str) -> str:
    if n == 1:
        return f"{n} {word}"
    return f"{n} {word[:-1]}ies" if word.endswith("y") else f"{n} {word}s"


def counts_markdown(rows: list[Row]) -> str:
    """The counts by verdict and by evidence kind, in a paragraph."""
    t = summary(rows)
    verdicts = ", ".join(f"{t.loc['all', v]} *{v}*" for v in VERDICTS if t.loc["all", v])
    kinds = "; ".join(
        f"{t.loc[k, 'entries']} {k} ({', '.join(f'{t.loc[k, v]} {v}' for v in VERDICTS if t.loc[k, v])})"
        for k in EVIDENCE if t.loc[k, "entries"])
    widened = sum(r.widened for r in rows)
    return (f"The scorecard holds {_n(len(rows), 'printed number')} (an entry may be a vector "
            f"or a set of numbers): {verdicts}. By evidence kind: {kinds}. "
            f"{widened} of them are judged in a widened window (a word such as 'about', a "
            f"value read off a plot), which the appendix marks. The headline: "
            f"**{headline(rows)}**.")


def _by_chapter(rows: list[Row]) -> str:
    # "ch. 4: Table 4.2, eq. 4.4; ch. A: ...": each source once, chapters in `by_chapter`'s order
    return "; ".join(f"ch. {c or 'other'}: {', '.join(dict.fromkeys(r.source for r in group))}"
                     for c, group in by_chapter(rows).items())


def reproduces_markdown(rows: list[Row]) -> str:
    """The independent matches: computed from inputs not fitted to them."""
    hits = [r for r in rows if r.evidence == "independent" and r.verdict == "match"
            and chapter_of(r.source) not in ADDED_CHAPTERS]
    if not hits:
        return "No independent entry matches its printed value."
    items = "\n".join(f"- {r.source}: {r.quantity} — printed {short_value(r.published)}, "
                      f"computed {short_value(r.computed)}" for r in hits)
    return (f"{_n(len(hits), 'independent entry')} match within the printed rounding "
            f"({_by_chapter(hits)}). These are the report's results that the model, built "
            f"from the report's own equations and parameters, reproduces without having been "
            f"fitted to them:\n\n{items}\n")


def deviates_markdown(rows: list[Row]) -> str:
    """The deviating entries with the note that explains each, grouped by chapter."""
    bad = [r for r in rows if r.verdict == "deviates" and chapter_of(r.source)
           not in ADDED_CHAPTERS]
    if not bad:
        return "No entry deviates."
    notes: dict[str, list[Row]] = {}
    for r in bad:
        notes.setdefault(r.note or "(no explanation recorded)", []).append(r)
    items = []
    for note, group in notes.items():
        where = ", ".join(dict.fromkeys(r.source for r in group))
        what = (group[0].quantity if len(group) == 1
                else f"{len(group)} entries")
        items.append(f"- **{where}** ({what}): {note}")
    kinds = ", ".join(f"{sum(r.evidence == k for r in bad)} {k}" for k in EVIDENCE
                      if any(r.evidence == k for r in bad))
    return (f"{_n(len(bad), 'entry')} deviate ({kinds}). The table's notes say why; entries "
            f"sharing an explanation are listed together:\n\n" + "\n".join(items) + "\n")


def inconsistent_markdown(rows: list[Row]) -> str:
    """The entries a computed demonstration shows no plant can reach (verdict
    ``inconsistent``), each with its source and demonstration."""
    bad = [r for r in rows if r.verdict == "inconsistent"]
    if not bad:
        return "No printed value is shown to be out of every plant's reach."
    items = "\n".join(f"- **{r.source}**, {r.quantity}: printed {short_value(r.published)}; "
                      f"{r.inconsistency}" for r in bad)
    return (f"{_n(len(bad), 'entry')} cannot be reached by any plant flown with the printed "
            f"gains: each contradicts other printed numbers, shown by a computation "
            f"(quadmodel.studies.inconsistency), not declared:\n\n{items}\n")


def not_evidence_markdown(rows: list[Row]) -> str:
    """What agrees only because it was fitted (calibrated), comes from the project's own
    logs (synthetic) or re-checks the report's arithmetic: agreement that is not evidence."""
    parts = []
    for kind, why in (("calibrated", "the number, or one that determines it, was used to fit "
                       "the unpublished mass, I_f or the input weight Q2, so agreement is a "
                       "consistency check"),
                      ("synthetic", "computed from logs the project flew with the report's "
                       "own numbers: they test the estimation pipeline, not the report"),
                      ("arithmetic", "the report's arithmetic re-checked on its own printed "
                       "numbers: they test the print, not the model"),
                      ("goal", "the project's own simulated results against its own goals "
                       "(ch. 16's landings): the report prints no value to compare")):
        group = [r for r in rows if r.evidence == kind]
        if not group:
            continue
        agree = sum(r.verdict == "match" for r in group)
        parts.append(f"- **{kind}** ({_n(len(group), 'entry')}, {agree} matching): {why}.")
    return "\n".join(parts) + "\n"


def adds_markdown(rows: list[Row]) -> str:
    """The entries of the chapters the workbook adds (`ADDED_CHAPTERS`), with their notes."""
    added = [r for r in rows if chapter_of(r.source) in ADDED_CHAPTERS]
    if not added:
        return "The scorecard has no entry for the workbook's own chapters yet."
    items = "\n".join(f"- **{r.source}**, {r.quantity}: printed {short_value(r.published)}, "
                      f"computed {short_value(r.computed)} ({r.verdict}). {r.note}"
                      for r in added)
    return (f"{_n(len(added), 'entry')} of the scorecard judge{'s' if len(added) == 1 else ''} "
            f"the workbook's own flights of what the report left undone:\n\n{items}\n")
