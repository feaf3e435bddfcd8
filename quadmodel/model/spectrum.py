"""Eigenvalues, poles and zeros in one canonical order, the same on every machine.

LAPACK returns eigenvalues in an order that depends on the CPU's kernels (OpenBLAS picks them
per CPU), so "the first pole" of a design differs between machines, and so does any table
or scorecard cell that shows a list of them. Every list of eigenvalues, poles or zeros the
package shows goes through `canonical_order`: largest magnitude first (for a discrete system
the slowest mode, for a continuous one the fastest), then by angle from +pi down to -pi (of a
conjugate pair the one with positive imaginary part first), then by real part.

The keys are rounded before they are compared (`KEY_DIGITS` significant digits of the
list's largest magnitude, the same digits of a radian), so two values that differ only in
their last bits sort as equals and keep LAPACK's order between them: they print the same to
any precision the project shows (at most 10 significant figures)."""

from __future__ import annotations

import control as ct
import numpy as np

__all__ = ["KEY_DIGITS", "canonical_order", "eigenvalues", "poles", "zeros"]

#: Significant digits of the sort keys: far coarser than rounding (1e-16 relative) and the
#: scatter of a Jordan block's computed eigenvalues (eps^(1/3), about 6e-6, lands inside the
#: same value printed to 4 figures), far finer than any two poles the project tells apart.
KEY_DIGITS = 9


def canonical_order(values) -> np.ndarray:
    """`values` (eigenvalues, poles or zeros; real or complex, any order) as a new 1-D array
    sorted as the module docstring says. The input is not modified."""
    v = np.asarray(values).ravel()
    if v.size == 0:
        return v.copy()
    magnitude = np.abs(v)
    scale = float(np.max(magnitude[np.isfinite(magnitude)], initial=0.0)) or 1.0
    grid = 10.0 ** -KEY_DIGITS
    # Parts below the grid are rounding noise (a pole at 0 computed as 1e-17, a real pole
    # with an imaginary part of 1e-20): as keys they are 0, so their sign cannot decide.
    real, imag = (np.where(np.abs(part) <= grid * scale, 0.0, part)
                  for part in (np.real(v), np.imag(v)))
    angle = np.round(np.arctan2(imag, real) / grid)
    angle[angle == round(-np.pi / grid)] = round(np.pi / grid)
    keys = (np.round(real / (grid * scale)), -angle,
            -np.round(magnitude / (grid * scale)))
    # np.lexsort sorts by the last key first and is stable.
    return v[np.lexsort(keys)]


def eigenvalues(M) -> np.ndarray:
    """Eigenvalues of the square matrix `M` (`numpy.linalg.eigvals`) in canonical order."""
    return canonical_order(np.linalg.eigvals(np.asarray(M)))


def poles(sys: ct.LTI) -> np.ndarray:
    """Poles of the LTI system `sys` (python-control's ``poles()``) in canonical order."""
    return canonical_order(sys.poles())


def zeros(sys: ct.LTI) -> np.ndarray:
    """Transmission zeros of `sys` (python-control's ``zeros()``) in canonical order."""
    return canonical_order(sys.zeros())
