"""The model as a plain JSON document, for use outside Python (``python -m quadmodel export``)."""

from __future__ import annotations

import numpy as np

from quadmodel.errors import QuadmodelError
from quadmodel.control import closedloop, design_check
from quadmodel.model import linear, spectrum
from quadmodel.model.parameters import Parameters

__all__ = ["ExportError", "model_document"]


class ExportError(QuadmodelError):
    """A model that cannot be exported faithfully (non-finite entries)."""


def _matrix(M: np.ndarray, name: str) -> list[list[float]]:
    M = np.asarray(M, dtype=float)
    if not np.all(np.isfinite(M)):
        raise ExportError(f"{name} has non-finite entries; check the parameters (e.g. m > 0)")
    return M.tolist()


def _complex_list(values: np.ndarray) -> list:
    values = np.asarray(values)
    if np.all(np.abs(values.imag) < 1e-12):
        return values.real.tolist()
    return [{"re": float(v.real), "im": float(v.imag)} for v in values]


def model_document(p: Parameters | None = None) -> dict:
    """Parameters, continuous ``A, B, C`` (eq. 7.21-7.22), discrete ``Phi, Gamma, H``
    (eq. 7.31-7.35, ZOH at ``T``), the state, input and output names, and the ch. 11
    design: ``Ks, Kr, Ki, L``, the weights ``Q1e, Q2``, observer and regulator poles, and
    the poles of the ch. 13 closed loop (plant, observer, forward-Euler integrator).

    The design is checked first (`design_check.check_lq`): a `DesignError` names the
    parameter behind non-finite gains or a pole outside the unit circle."""
    p = p or Parameters()
    cont = linear.continuous(p)
    disc = linear.discrete(p)
    # Nothing unstable is written: finite gains, every pole inside the unit circle.
    d = design_check.check_lq(p)
    return {
        "params": p.as_dict(),
        "T": p.T,
        "states": list(linear.STATE_NAMES),
        "inputs": list(linear.INPUT_NAMES),
        "outputs": list(linear.OUTPUT_NAMES),
        "A": _matrix(cont.A, "A"), "B": _matrix(cont.B, "B"), "C": _matrix(cont.C, "C"),
        "Phi": _matrix(disc.A, "Phi"), "Gamma": _matrix(disc.B, "Gamma"),
        "H": _matrix(disc.C, "H"),
        "references": ["x", "y", "z", "psi"],
        "Q1e": _matrix(d.Q1e, "Q1e"), "Q2": _matrix(d.Q2, "Q2"),
        "Ks": _matrix(d.Ks, "Ks"), "Kr": _matrix(d.Kr, "Kr"), "Ki": _matrix(d.Ki, "Ki"),
        "L": _matrix(d.L, "L"),
        "observer_poles": _complex_list(d.observer_poles),
        "regulator_poles": _complex_list(d.regulator_poles),
        "closed_loop_poles": _complex_list(spectrum.poles(closedloop.Loop(p, d, "intended").closed_loop())),
    }
