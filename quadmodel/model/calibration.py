"""Recovering what the report never prints — the mass ``m`` and the inflow term ``I_f / m`` —
from the numbers it does print that depend on them.

The vertical channel of the linear model is ``z_dot = v3``, ``v3_dot = (I_f/m) v3 + F_z/m``
(eq. 7.4, 7.10). Three printed results constrain it:

* the v3 pole of eq. 11.30, ``exp(T I_f/m) = 0.9964``;
* the 12.8 deg phase margin of ``F_z -> z`` (Fig. 8.8);
* the z row of eq. 11.56, ``K_s[z] = 4.17``, ``K_s[v3] = 1.70``: an LQ design of the same
  channel with ``Q1 = 1`` on the z error (eq. 11.54) and an unknown input weight ``q``.

Each is matched within its printed rounding; nothing here changes a model to hit a number.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import brentq, least_squares, newton

from quadmodel.memo import memo
from quadmodel import published
from quadmodel.errors import QuadmodelError
from quadmodel.model import forces, linear
from quadmodel.model.parameters import Parameters

__all__ = ["InferenceError", "MARGIN_MASSES", "V3_POLE", "PHASE_MARGIN", "K_Z", "K_V3", "Q1E_Z", "vertical_channel", "v3_pole",
           "vertical_phase_margin", "vertical_lq_gains", "MassEstimate", "mass_from_margin",
           "mass_from_z_row", "mass_from_hover_slope", "infer_mass", "feasible_masses"]

class InferenceError(QuadmodelError):
    """A printed number that no value in the searched range reproduces."""


#: Printed values used here, each ``(value, tolerance)`` with its half-unit rounding, read
#: from ``data/published.toml`` (the entries the scorecard compares), so that a residual of 1
#: is the edge of what the printed digits allow.
V3_POLE = published.printed("eq-11.30-poles", 14)    # eq. 11.30, last pole exp(T I_f/m)
PHASE_MARGIN = published.printed("fig-8.8-phase-margin")   # Fig. 8.8 text, deg
K_Z = published.printed("eq-11.56-Ks-z", 0)          # eq. 11.56, row 3, z column
K_V3 = published.printed("eq-11.56-Ks-z", 1)         # eq. 11.56, row 3, v3 column
#: The z error weight of eq. 11.54: a design input (`Parameters.q1e_z`), not a result.
Q1E_Z = Parameters().q1e_z


def vertical_channel(m: float, inflow_per_mass: float, T: float | None = None) -> ct.StateSpace:
    """``F_z -> z`` as a state-space model with states ``(z, v3)``; discrete if `T` given."""
    sys = ct.ss([[0.0, 1.0], [0.0, inflow_per_mass]], [[0.0], [1.0 / m]], [[1.0, 0.0]], 0.0)
    return ct.c2d(sys, T) if T else sys


def v3_pole(m: float, inflow_per_mass: float, T: float) -> float:
    """Discrete pole of the v3 state, ``exp(T I_f / m)`` (eq. 11.30, last entry)."""
    del m
    return float(np.exp(T * inflow_per_mass))


def vertical_phase_margin(m: float, inflow_per_mass: float, T: float | None = None,
                          sys: ct.StateSpace | None = None) -> float:
    """Phase margin [deg] of ``F_z -> z`` under unity feedback (Fig. 8.8); ZOH if `T`.
    `sys` may pass the channel already built with the same arguments."""
    sys = sys if sys is not None else vertical_channel(m, inflow_per_mass, T)
    # The loop has one gain crossover near 1.5 rad/s; a coarse scan brackets it and
    # root finding refines it, so 2000 points lose no accuracy.
    return linear.margins(sys, points=2000).phase_margin


def vertical_lq_gains(m: float, inflow_per_mass: float, q: float, T: float,
                      sys: ct.StateSpace | None = None) -> np.ndarray:
    """``[K_z, K_v3]`` of ``dlqr`` on the discrete vertical channel, ``Q1 = diag(1, 0)``
    (the z error weight of eq. 11.54) and input weight `q` on ``F_z``.

    The reference states of eq. 11.40 are uncontrollable and do not change ``K_s``, so the
    regulator on ``(z, v3)`` alone gives the z row of eq. 11.56. `sys` may pass the
    discrete channel already built with the same arguments.
    """
    sys = sys if sys is not None else vertical_channel(m, inflow_per_mass, T)
    K, _, _ = ct.dlqr(sys.A, sys.B, np.diag([Q1E_Z, 0.0]), np.array([[q]]))
    return K.ravel()


@dataclass(frozen=True)
class MassEstimate:
    """Joint fit of ``m`` [kg], ``I_f/m`` [1/s] and the z input weight ``q`` [1/N^2], with
    the normalised residual of each printed number (|r| <= 1: within its rounding) and
    the mass each piece of evidence implies on its own (``I_f/m`` from the v3 pole)."""

    m: float
    inflow_per_mass: float
    q: float
    residuals: dict[str, float]
    m_from: dict[str, float]

    @property
    def If(self) -> float:
        """``I_f`` [N s/m] implied by the fit, ``m * (I_f/m)``."""
        return self.m * self.inflow_per_mass


def _residuals(theta: np.ndarray, T: float, margin_discrete: bool) -> np.ndarray:
    m, a, log_q = theta
    sys = vertical_channel(m, a, T)
    K = vertical_lq_gains(m, a, float(np.exp(log_q)), T, sys)
    pm = (vertical_phase_margin(m, a, T, sys) if margin_discrete
          else vertical_phase_margin(m, a, None))
    return np.array([(v3_pole(m, a, T) - V3_POLE[0]) / V3_POLE[1],
                     (pm - PHASE_MARGIN[0]) / PHASE_MARGIN[1],
                     (K[0] - K_Z[0]) / K_Z[1],
                     (K[1] - K_V3[0]) / K_V3[1]])


#: The masses [kg] `mass_from_margin` searches: the range of `Parameters.m` widened.
MARGIN_MASSES = (0.05, 5.0)


def mass_from_margin(inflow_per_mass: float, T: float | None = None) -> float:
    """The ``m`` whose ``F_z -> z`` phase margin is 12.8 deg (continuous, or ZOH at `T`).
    Raises `InferenceError` when no mass in `MARGIN_MASSES` gives it."""
    def excess(m: float) -> float:
        return vertical_phase_margin(m, inflow_per_mass, T) - PHASE_MARGIN[0]

    lo, hi = MARGIN_MASSES
    if not excess(lo) * excess(hi) < 0:
        where = "continuous" if not T else f"ZOH at T = {T:g} s"
        raise InferenceError(
            f"no mass in {lo:g}-{hi:g} kg gives Fig. 8.8's {PHASE_MARGIN[0]:g} deg phase "
            f"margin of F_z -> z ({where}) with I_f/m = {inflow_per_mass:.4g} 1/s: the "
            f"margin runs from {excess(lo) + PHASE_MARGIN[0]:.3g} to "
            f"{excess(hi) + PHASE_MARGIN[0]:.3g} deg there; T or I_f/m is far from the "
            f"report's (0.01 s, -0.36 1/s)")
    return brentq(excess, lo, hi, xtol=1e-10)


def mass_from_z_row(inflow_per_mass: float, T: float) -> tuple[float, float]:
    """``(m, q)`` that reproduce both printed z-row gains of eq. 11.56 exactly."""
    def gains_error(theta: np.ndarray) -> np.ndarray:
        K = vertical_lq_gains(theta[0], inflow_per_mass, float(np.exp(theta[1])), T)
        return K - np.array([K_Z[0], K_V3[0]])

    sol = least_squares(gains_error, x0=[0.5, np.log(0.05)], xtol=1e-14, ftol=1e-14)
    return float(sol.x[0]), float(np.exp(sol.x[1]))


def mass_from_hover_slope(p: Parameters | None = None) -> np.ndarray:
    """Mass [kg] implied by each row of Table A.2: its force change over step size is the
    thrust slope at the hover stick, and the thrust there is ``m g`` (Appendix A.3)."""
    p = p or Parameters()
    table = forces.load_table_a2()
    out = []
    for slope in (table["force_N"] / table["step"]).to_numpy():
        # |thrust_slope| peaks near S = 10; the hover root lies above that peak.
        def excess(S: float) -> float:
            return -forces.thrust_slope(S, p) - slope

        if not excess(10.0) * excess(100.0) < 0:
            raise InferenceError(
                f"the thrust polynomial (c0-c3, eq. A.4) has no stick in [10, 100] whose "
                f"slope is Table A.2's {slope:.4g} N per unit (it gives "
                f"{-forces.thrust_slope(10.0, p):.4g} to {-forces.thrust_slope(100.0, p):.4g}"
                f"): c1-c3 are far from eq. A.4's")
        stick = brentq(excess, 10.0, 100.0)
        out.append(forces.thrust(stick, p) / p.g)
    return np.array(out)


@memo(4)
def infer_mass(T: float, margin_discrete: bool = False) -> MassEstimate:
    """Least-squares ``(m, I_f/m, q)`` over the four printed numbers, each scaled by its
    rounding, for sample time `T` [s] (the caller's ``Parameters.T``; the report's numbers
    are at the default). `margin_discrete` chooses whether Fig. 8.8's margin is of the ZOH
    model. A mass in ``m_from`` is nan where no mass reproduces that number alone."""
    sol = least_squares(_residuals, x0=[0.45, -0.36, np.log(0.05)],
                        args=(T, margin_discrete), x_scale=[0.1, 0.01, 0.1],
                        xtol=1e-12, ftol=1e-12)
    m, a, log_q = sol.x
    r = _residuals(sol.x, T, margin_discrete)
    a_pole = float(np.log(V3_POLE[0]) / T)

    def margin_mass(T_margin: float | None) -> float:
        # At a T far from the report's no mass may give the margin: that evidence is then
        # nan (no mass reproduces it), not the end of the fit.
        try:
            return mass_from_margin(a_pole, T_margin)
        except InferenceError:
            return float("nan")

    m_from = {
        "Fig. 8.8 margin (continuous)": margin_mass(None),
        "Fig. 8.8 margin (ZOH)": margin_mass(T),
        "eq. 11.56 z row": mass_from_z_row(a_pole, T)[0],
        "Table A.2 thrust slopes (mean)": float(np.mean(mass_from_hover_slope())),
    }
    names = ("eq. 11.30 v3 pole", "Fig. 8.8 phase margin", "eq. 11.56 K_s[z,z]",
             "eq. 11.56 K_s[z,v3]")
    return MassEstimate(float(m), float(a), float(np.exp(log_q)),
                        dict(zip(names, map(float, r))), m_from)


def feasible_masses(T: float, margin_discrete: bool = True,
                    masses: np.ndarray | None = None, n_inflow: int = 5) -> np.ndarray:
    """Masses [kg] for which some ``I_f/m`` inside the v3-pole rounding and some ``q`` put
    the margin and both z-row gains within their printed rounding: the uncertainty of `m`
    that the report's numbers leave."""
    masses = np.linspace(0.38, 0.43, 51) if masses is None else np.asarray(masses, float)
    lo, hi = (np.log(V3_POLE[0] + s * V3_POLE[1]) / T for s in (-1.0, 1.0))
    ok = []
    for m in masses:
        for a in np.linspace(lo, hi, n_inflow):
            sys = vertical_channel(m, a, T)
            # K_z = 1/sqrt(q) in continuous time; the secant search starts there.
            q = newton(lambda q: vertical_lq_gains(m, a, q, T, sys)[0] - K_Z[0],
                       x0=1.0 / K_Z[0] ** 2, x1=1.02 / K_Z[0] ** 2, tol=1e-12)
            k_v3 = vertical_lq_gains(m, a, q, T, sys)[1]
            pm = (vertical_phase_margin(m, a, T, sys) if margin_discrete
                  else vertical_phase_margin(m, a, None))
            if (abs(k_v3 - K_V3[0]) <= K_V3[1]
                    and abs(pm - PHASE_MARGIN[0]) <= PHASE_MARGIN[1]):
                ok.append(m)
                break
    return np.array(ok)
