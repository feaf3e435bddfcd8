"""The model as a plain JSON document, for use outside Python (``python -m quadmodel export``)."""

from __future__ import annotations

import numpy as np

from quadmodel import linear
from quadmodel.parameters import Parameters


class ExportError(ValueError):
    """A model that cannot be exported faithfully (non-finite entries)."""


def _matrix(M: np.ndarray, name: str) -> list[list[float]]:
    M = np.asarray(M, dtype=float)
    if not np.all(np.isfinite(M)):
        raise ExportError(f"{name} has non-finite entries; check the parameters (e.g. m > 0)")
    return M.tolist()


def model_document(p: Parameters | None = None) -> dict:
    """Parameters, continuous ``A, B, C`` (eq. 7.21-7.22), discrete ``Phi, Gamma, H``
    (eq. 7.31-7.35, ZOH at ``T``) and the state, input and output names."""
    p = p or Parameters()
    cont = linear.continuous(p)
    disc = linear.discrete(p)
    return {
        "params": p.as_dict(),
        "T": p.T,
        "states": list(linear.STATE_NAMES),
        "inputs": list(linear.INPUT_NAMES),
        "outputs": list(linear.OUTPUT_NAMES),
        "A": _matrix(cont.A, "A"), "B": _matrix(cont.B, "B"), "C": _matrix(cont.C, "C"),
        "Phi": _matrix(disc.A, "Phi"), "Gamma": _matrix(disc.B, "Gamma"),
        "H": _matrix(disc.C, "H"),
    }
