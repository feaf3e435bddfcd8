"""Checks of the signals the runtime controllers are stepped with (shapes, numbers,
finiteness), shared by the PID (ch. 10) and the LQ controller (ch. 11)."""

from __future__ import annotations

import numpy as np

__all__ = ["signal_array", "as_float", "step_inputs", "velocity_reference",
           "check_finite_inputs"]


def signal_array(value, name: str, n: int, error: type[ValueError]) -> np.ndarray:
    """A float copy of `value` with `n` entries on its last axis, all finite; `error` is
    the exception raised otherwise."""
    try:
        a = np.array(value, dtype=float)  # a copy: the caller's array is never touched
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric, got {value!r}") from None
    if a.ndim == 0 or a.shape[-1] != n:
        raise error(f"{name} must have {n} entries on its last axis, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        first = np.argwhere(bad)[0].tolist()
        raise error(f"{name} has non-finite value(s), the first at index {first}")
    return a


def as_float(value, name: str, error: type[ValueError]) -> np.ndarray:
    """`value` as a float array, without a copy when it already is one."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric, got {value!r}") from None


def step_inputs(y, r, batch: tuple[int, ...], error: type[ValueError]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A step's measurement ``y`` (batch x 6) and reference ``r`` (broadcast to batch x 4)
    for a controller engaged on `batch` vehicles, shapes checked.

    Not copied and not checked for finiteness: the step only reads them, and its result
    depends on every entry of both, so a non-finite input shows as a non-finite result;
    `check_finite_inputs` then names it before any state is updated. This keeps the checks
    at the public boundary at a few attribute look-ups per call.
    """
    y, r = as_float(y, "y", error), as_float(r, "r", error)
    if y.shape != batch + (6,):
        if y.ndim == 0 or y.shape[-1] != 6:
            raise error(f"y must have 6 entries on its last axis, got shape {y.shape}")
        raise error(f"y must have shape {batch + (6,)} (as at reset), got {y.shape}")
    if r.shape != batch + (4,):
        if r.ndim == 0 or r.shape[-1] != 4:
            raise error(f"r must have 4 entries on its last axis, got shape {r.shape}")
        try:
            r = np.broadcast_to(r, batch + (4,))
        except ValueError:
            raise error(f"r of shape {r.shape} does not fit the batch {batch}") from None
    return y, r


def velocity_reference(v_ref, batch: tuple[int, ...], error: type[ValueError]
                       ) -> np.ndarray:
    """A step's velocity feed-forward ``v_ref`` [m/s], earth frame ``[vx, vy, vz]`` (z
    down), broadcast to ``batch x 3`` as a C-contiguous float array; zeros for ``None``.
    Checked for shape and finiteness here: unlike ``y`` and ``r`` it does not reach every
    output (a zero column of the gain would hide a NaN)."""
    if v_ref is None:
        return np.zeros(batch + (3,))
    v = as_float(v_ref, "v_ref", error)
    if v.ndim == 0 or v.shape[-1] != 3:
        raise error(f"v_ref must have 3 entries [vx, vy, vz] on its last axis, got shape "
                    f"{v.shape}")
    try:
        v = np.broadcast_to(v, batch + (3,))
    except ValueError:
        raise error(f"v_ref of shape {v.shape} does not fit the batch {batch}") from None
    if not np.isfinite(v).all():
        first = np.argwhere(~np.isfinite(v))[0].tolist()
        raise error(f"v_ref has non-finite value(s), the first at index {first}")
    return np.ascontiguousarray(v)


def check_finite_inputs(y, r, error: type[ValueError]) -> None:
    """Raise `error` naming the first non-finite entry of `y` or `r`; called only when a
    step's result is non-finite. With both finite it returns: the controller's own state
    has diverged, and the step goes on as it always did (non-finite sticks, which the
    caller sees)."""
    signal_array(y, "y", 6, error)
    signal_array(r, "r", 4, error)
