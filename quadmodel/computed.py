"""`Computed`: what a claim's computation returns (`quadmodel.claims`,
`quadmodel.study_claims`) and the scorecard judges."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Computed"]


@dataclass(frozen=True)
class Computed:
    """A computed value and the tolerance that rounding of printed inputs adds to it;
    `inconsistent`: why no plant can reach the printed value (a computed demonstration,
    `quadmodel.studies.inconsistency`), "" when none holds."""

    value: float | list[float]
    input_tolerance: float | list[float] = 0.0
    inconsistent: str = ""
