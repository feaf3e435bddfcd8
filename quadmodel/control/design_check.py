"""Is a design fit to write or use? Finite gains and every closed-loop pole strictly inside
the unit circle, or a `DesignError` naming the parameters that most likely caused it.

`check_sampling` checks that the sample time resolves the attitude modes of eq. 4.4-4.6.
`check_lq` checks the ch. 11 design of a `Parameters`: the Riccati and pole-placement steps
succeed, the gains are finite, and the poles of the state feedback ``Phi - Gamma Ks``
(eq. 11.37), of the observer ``Phi - L H`` (Algorithm 2) and of the full ch. 13 loop (plant,
observer, integrator; `closedloop.Loop`) are inside the unit circle. `check_pid` does the same
for the linearised PID loop of ch. 10 (`pid.pid_closed_loop`). Parameter ranges
(`Parameters`) catch values that make no physical sense one at a time; these checks catch
the combinations that are each plausible but give no working controller (e.g. ``T = 0.1``
with the report's attitude poles, or a huge integral gain).

The blamed parameters are the ones the caller says were overridden, or else those that
differ from the defaults, among those the failing step depends on; the fix offered is to
bring them back towards their defaults.
"""

from __future__ import annotations

import numpy as np

from quadmodel import published
from quadmodel.control import closedloop, lq, pid
from quadmodel.control.lq import DesignError
from quadmodel.model import linear
from quadmodel.model.parameters import ParameterError, Parameters, changed, valid_range

__all__ = ["DesignError", "PLANT", "LQ_STATE_FEEDBACK", "LQ_OBSERVER", "LQ_LOOP", "PID_LOOP",
           "check_sampling", "check_lq", "check_pid", "check_rounding_box", "check"]

#: The parameters of the linear plant (eq. 7.21-7.35), on which every design depends.
PLANT = ("b0_phi", "a1_phi", "a0_phi", "b0_theta", "a1_theta", "a0_theta", "b0_psi",
         "a1_psi", "a0_psi", "g", "m", "If", "T")
#: What each checked step depends on.
LQ_STATE_FEEDBACK = PLANT + ("q1e_x", "q1e_y", "q1e_z", "q1e_psi", "q2_phi", "q2_theta",
                             "q2_z", "q2_psi")
LQ_OBSERVER = PLANT + ("p_scale",)
LQ_LOOP = LQ_STATE_FEEDBACK + ("p_scale", "ki_xy", "ki_z", "ki_psi")
PID_LOOP = PLANT + ("c3", "c2", "c1", "c0", "pid_kp_x", "pid_ki_x", "pid_kp_y", "pid_ki_y",
                    "pid_kp_z", "pid_ki_z", "pid_kp_phi", "pid_kp_theta", "pid_kp_vz",
                    "pid_kp_psi", "pid_ki_psi", "pid_K", "pid_cutoff_hz")


def _blame(p: Parameters, depends_on: tuple[str, ...], overridden) -> str:
    """``"most likely T=0.1 (default 0.01): bring it back towards its default"``, or what
    the step depends on when nothing relevant was changed."""
    default = Parameters()
    pool = (changed(p, depends_on) if overridden is None
            else [n for n in depends_on if n in set(overridden)])
    if not pool:
        return (f"no parameter it depends on was overridden; it depends on "
                f"{', '.join(depends_on)}")
    items = ", ".join(f"{n}={getattr(p, n):g} (default {getattr(default, n):g})"
                      for n in pool)
    return (f"most likely {items}: bring {'it' if len(pool) == 1 else 'them'} back towards "
            f"the default")


def _radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _stable(what: str, radius: float, p: Parameters, depends_on, overridden) -> None:
    if not np.isfinite(radius) or radius >= 1.0:
        # A gain of 0 leaves an integrator unclosed: a pole at exactly z = 1.
        kind = ("marginally stable (an integrator that no gain closes)"
                if abs(radius - 1.0) < 1e-9 else "unstable")
        raise DesignError(f"the {what} has a pole at |z| = {radius:.4g}, not strictly inside "
                          f"the unit circle: the design is {kind}; "
                          f"{_blame(p, depends_on, overridden)}")


def check_sampling(p: Parameters | None = None, overridden=None) -> None:
    """The attitude rate loops of eq. 4.4-4.6 must oscillate below the Nyquist frequency
    ``pi / T`` of the sample time: the ZOH model of a mode at or above it aliases onto a
    slower one, and at multiples of ``pi / T`` the sampled pair loses controllability
    (pathological sampling), so no sampled-data design of it means anything. Whether a
    Riccati solver still returns a gain there depends on the last bits of the machine; this
    check does not. Raises `DesignError` naming the axis, both frequencies and the likely
    parameters."""
    p = Parameters() if p is None else p
    nyquist = np.pi / p.T
    for axis, equation in zip(linear.AXES, ("4.4", "4.5", "4.6")):
        _, a1, a0 = p.transfer_function(axis)
        omega_d = float(np.sqrt(max(a0 - a1 ** 2 / 4.0, 0.0)))
        if omega_d >= nyquist:
            names = (f"a1_{axis}", f"a0_{axis}", "T")
            raise DesignError(
                f"the {axis} rate loop of eq. {equation} oscillates at {omega_d:.4g} rad/s, "
                f"at or above the Nyquist frequency pi/T = {nyquist:.4g} rad/s of T = "
                f"{p.T:g} s: sampled, it aliases, so no sampled-data design of it is "
                f"meaningful; {_blame(p, names, overridden)}")


def check_lq(p: Parameters | None = None, overridden=None,
             integrators: tuple[str, ...] = ("intended",)) -> lq.Design:
    """The ch. 11 design of `p` (`lq.design`), checked as the module docstring says, for the
    loop with each of `integrators` (``closedloop.INTEGRATORS``); `overridden` names the
    parameters the user set (default: those that differ from the defaults). Raises
    `DesignError` naming the likely parameters and the fix."""
    p = Parameters() if p is None else p
    check_sampling(p, overridden)
    try:
        d = lq.design(p)
    except DesignError as exc:
        raise DesignError(f"{exc}; {_blame(p, LQ_LOOP, overridden)}") from None
    for name in ("Ks", "Kr", "Ki", "L"):
        if not np.all(np.isfinite(getattr(d, name))):
            raise DesignError(f"the LQ gain {name} has non-finite entries; "
                              f"{_blame(p, LQ_LOOP, overridden)}")
    disc = linear.discrete(p)
    _stable("LQ state feedback Phi - Gamma Ks (eq. 11.37)",
            _radius(disc.A - disc.B @ d.Ks), p, LQ_STATE_FEEDBACK, overridden)
    _stable("observer Phi - L H (Algorithm 2)", _radius(disc.A - d.L @ disc.C), p,
            LQ_OBSERVER, overridden)
    for integrator in integrators:
        A = closedloop.Loop(p, d, integrator).closed_loop().A
        _stable(f"closed loop of ch. 13 ({integrator} integrator, eq. 13.1-13.12)",
                _radius(A), p, LQ_LOOP, overridden)
    return d


def check_pid(p: Parameters | None = None, overridden=None) -> None:
    """The linearised PID loop of ch. 10 (`pid.pid_closed_loop`) of `p`: every pole inside
    the unit circle, or `DesignError` as `check_lq`."""
    p = Parameters() if p is None else p
    check_sampling(p, overridden)
    try:
        A = pid.pid_closed_loop(p).A
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"the PID loop of ch. 10 cannot be linearised at hover "
                          f"({str(exc).splitlines()[0]}); {_blame(p, PID_LOOP, overridden)}"
                          ) from None
    _stable("PID loop of ch. 10 (Fig. 10.1, linearised at hover)", _radius(A), p, PID_LOOP,
            overridden)


def check_rounding_box(p: Parameters | None = None) -> None:
    """The scorecard propagates the printed rounding of eq. 4.4-4.6 (half a unit of each
    coefficient, `lq.TF_ENTRY`) by evaluating ``p`` with each coefficient moved by it: those
    neighbours must be valid parameters too. Raises `ParameterError` naming the coefficient
    that sits closer than its rounding to the edge of its range."""
    p = Parameters() if p is None else p
    for k, name in enumerate(lq.TF_NAMES):
        h, v = published.half_unit(lq.TF_ENTRY, k), getattr(p, name)
        valid = valid_range(name)
        if not (valid.contains(v - h) and valid.contains(v + h)):
            raise ParameterError(
                f"parameter {name!r} = {v:g} is closer than its printed rounding (+-{h:g}, "
                f"eq. 4.4-4.6) to the edge of its range (it must be {valid}): the scorecard "
                f"propagates that rounding, so set {name} at least {h:g} inside the range")


def check(p: Parameters | None = None, overridden=None) -> lq.Design:
    """Both controllers of `p`: `check_lq` with both integrator variants of ch. 13 and
    `check_pid`. Returns the LQ design."""
    d = check_lq(p, overridden, closedloop.INTEGRATORS)
    check_pid(p, overridden)
    return d
