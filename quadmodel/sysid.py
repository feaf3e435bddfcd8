"""Chapter 4 and Appendix A.1: flight-log validation, Vicon dropout repair, body rates from
Euler angles, and the output-error fit of eq. 4.1-4.3.

A log is a tidy table sampled at the Vicon rate (100 Hz, ch. 1.3): time ``t`` [s],
positions ``x, y, z`` [m], Euler angles ``phi, theta, psi`` [rad] and the sticks
``S_phi, S_theta, S_col, S_psi`` in the report's +-100 units (Table 1.1). Nothing passed in
is modified; every rejection names the column, the row and the fix.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np
import pandas as pd
from scipy import signal, stats
from scipy.optimize import least_squares

LOG_COLUMNS = ("t", "x", "y", "z", "phi", "theta", "psi", "S_phi", "S_theta", "S_col", "S_psi")
ANGLES = ("phi", "theta", "psi")
STICKS = ("S_phi", "S_theta", "S_col", "S_psi")
RATE_HZ = 100.0


class LogError(ValueError):
    """A flight log that cannot be used as it is; the message says what to fix."""


# --- 1. load and validate ------------------------------------------------------------------

def validate_log(log: pd.DataFrame, rate: float = RATE_HZ, rate_tolerance: float = 0.05,
                 min_samples: int = 200) -> pd.DataFrame:
    """A validated copy of `log` (index reset, float columns).

    Rejects: missing columns; non-numeric, NaN or infinite values; duplicated or
    decreasing time; sampling intervals off ``1/rate`` by more than `rate_tolerance`
    (relative); angles outside +-pi (or that look like degrees); sticks outside +-100; fewer
    than `min_samples` samples.
    """
    if not isinstance(log, pd.DataFrame):
        raise LogError(f"a log must be a pandas DataFrame, got {type(log).__name__}")
    missing = [c for c in LOG_COLUMNS if c not in log.columns]
    if missing:
        near = {c: [k for k in log.columns if str(k).lower() == c.lower()] for c in missing}
        hint = "; ".join(f"{c!r} (found {v[0]!r}: rename it)" for c, v in near.items() if v)
        raise LogError(f"log is missing column(s) {missing}; expected {list(LOG_COLUMNS)}"
                       + (f"; {hint}" if hint else ""))
    out = log.loc[:, list(LOG_COLUMNS)].reset_index(drop=True).copy()
    for c in LOG_COLUMNS:
        values = pd.to_numeric(out[c], errors="coerce")
        bad = values.isna() & out[c].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise LogError(f"column {c!r}, row {row}: {out[c].iloc[row]!r} is not a number")
        arr = values.to_numpy(dtype=float)
        nonfinite = ~np.isfinite(arr)
        if nonfinite.any():
            row = int(np.flatnonzero(nonfinite)[0])
            raise LogError(f"column {c!r}, row {row}: {arr[row]} is not finite; drop or "
                           "interpolate that sample")
        out[c] = arr
    if len(out) < min_samples:
        raise LogError(f"log has {len(out)} samples; at least {min_samples} "
                       f"({min_samples / rate:.1f} s at {rate:g} Hz) are needed")
    dt = np.diff(out["t"].to_numpy())
    if np.any(dt == 0):
        row = int(np.flatnonzero(dt == 0)[0]) + 1
        raise LogError(f"column 't', row {row}: duplicated time {out['t'].iloc[row]}; "
                       "drop the repeated sample")
    if np.any(dt < 0):
        row = int(np.flatnonzero(dt < 0)[0]) + 1
        raise LogError(f"column 't', row {row}: time decreases; sort the log by time")
    off = np.abs(dt * rate - 1.0) > rate_tolerance
    if np.any(off):
        row = int(np.flatnonzero(off)[0]) + 1
        raise LogError(f"column 't', row {row}: sampling interval {dt[row - 1]:.4g} s, "
                       f"expected {1 / rate:g} s (+-{rate_tolerance:.0%}); resample to "
                       f"{rate:g} Hz")
    for c in ANGLES:
        a = np.abs(out[c].to_numpy())
        if a.max() > 2 * np.pi + 1e-9:
            raise LogError(f"column {c!r}: values up to {a.max():.1f} look like degrees; "
                           "convert with numpy.radians")
        if a.max() > np.pi + 1e-6:
            row = int(np.argmax(a > np.pi + 1e-6))
            raise LogError(f"column {c!r}, row {row}: {out[c].iloc[row]:.3f} rad is outside "
                           "+-pi; wrap the angle")
    for c in STICKS:
        a = np.abs(out[c].to_numpy())
        if a.max() > 100.0 + 1e-9:
            row = int(np.argmax(a > 100.0 + 1e-9))
            raise LogError(f"column {c!r}, row {row}: {out[c].iloc[row]:g} is outside the "
                           "stick range +-100 (Table 1.1); rescale the channel")
    return out


def load_log(path: str | Path, **kwargs) -> pd.DataFrame:
    """Read a CSV or Parquet log and validate it (`validate_log`)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"no log at {path}")
    if path.suffix.lower() == ".csv":
        table = pd.read_csv(path, comment="#")
    elif path.suffix.lower() in (".parquet", ".pq"):
        table = pd.read_parquet(path)
    else:
        raise LogError(f"{path.name}: unknown log format {path.suffix!r}; use .csv or .parquet")
    return validate_log(table, **kwargs)


# --- 2. Vicon dropouts ---------------------------------------------------------------------

def find_dropouts(log: pd.DataFrame) -> np.ndarray:
    """Samples where Vicon lost the body and set the orientation to zero (Fig. 8.4): all
    three Euler angles exactly 0 while the vehicle was not level at both neighbours."""
    angles = log.loc[:, list(ANGLES)].to_numpy(dtype=float)
    zero = np.all(angles == 0.0, axis=1)
    level = np.all(np.abs(angles) < 1e-6, axis=1)
    mask = zero.copy()
    # A genuine level attitude lasts; a dropout sits between non-level samples.
    for k in np.flatnonzero(zero):
        lo = k - 1
        while lo >= 0 and zero[lo]:
            lo -= 1
        hi = k + 1
        while hi < len(zero) and zero[hi]:
            hi += 1
        if (lo < 0 or level[lo]) and (hi >= len(zero) or level[hi]):
            mask[k] = False
    return mask


def repair_dropouts(log: pd.DataFrame, mask: np.ndarray | None = None) -> pd.DataFrame:
    """A copy of `log` with the orientation of dropout samples linearly interpolated from
    the neighbouring good samples (yaw interpolated unwrapped)."""
    mask = find_dropouts(log) if mask is None else np.asarray(mask, dtype=bool)
    out = log.copy()
    if not mask.any():
        return out
    t = out["t"].to_numpy()
    good = ~mask
    if good.sum() < 2:
        raise LogError("every sample is a dropout; nothing to interpolate from")
    for c in ANGLES:
        values = out[c].to_numpy(dtype=float)
        base = np.unwrap(values[good]) if c == "psi" else values[good]
        filled = np.interp(t, t[good], base)
        if c == "psi":
            filled = (filled + np.pi) % (2 * np.pi) - np.pi
        values = values.copy()
        values[mask] = filled[mask]
        out[c] = values
    return out


# --- 3. body rates -------------------------------------------------------------------------

def body_rates(log: pd.DataFrame, cutoff_hz: float = 25.0, zero_phase: bool = True
               ) -> pd.DataFrame:
    """Body rates ``w_phi, w_theta, w_psi`` [rad/s] from the logged Euler angles
    (Appendix A.1): yaw unwrapped, angles differentiated (central differences), filtered
    with the second-order 25-Hz Butterworth of ch. 10.2 and mapped with ``bH_e`` (eq. 3.7).

    ``zero_phase`` runs the filter forwards and backwards (``filtfilt``): identification
    works offline, and a causal filter's lag would be identified as plant dynamics.
    """
    t = log["t"].to_numpy(dtype=float)
    phi = log["phi"].to_numpy(dtype=float)
    theta = log["theta"].to_numpy(dtype=float)
    psi = np.unwrap(log["psi"].to_numpy(dtype=float))
    fs = 1.0 / np.median(np.diff(t))
    b, a = signal.butter(2, cutoff_hz, fs=fs)
    filt = (lambda v: signal.filtfilt(b, a, v)) if zero_phase else (lambda v: signal.lfilter(b, a, v))
    rates = [filt(np.gradient(v, t)) for v in (phi, theta, psi)]
    phi_d, theta_d, psi_d = rates
    # eq. 3.7: b_omega = bH_e(Theta) Theta_dot.
    w_phi = phi_d - np.sin(theta) * psi_d
    w_theta = np.cos(phi) * theta_d + np.sin(phi) * np.cos(theta) * psi_d
    w_psi = -np.sin(phi) * theta_d + np.cos(phi) * np.cos(theta) * psi_d
    return pd.DataFrame({"t": t, "w_phi": w_phi, "w_theta": w_theta, "w_psi": w_psi})


# --- 4. output-error fit of eq. 4.1 --------------------------------------------------------

def simulate_tf(b0: float, den: tuple[float, ...], u: np.ndarray, T: float, delay: int = 0
                ) -> np.ndarray:
    """Response of ``b0 / (s^n + ...)`` (ZOH-sampled with ``control.c2d``) to the stick
    sequence `u` held over each sample, from rest, delayed by `delay` samples."""
    sysd = ct.c2d(ct.tf([b0], [1.0, *den]), T, method="zoh")
    num, dend = np.asarray(sysd.num[0][0], float), np.asarray(sysd.den[0][0], float)
    # python-control drops the leading zero of the strictly proper numerator; without it
    # lfilter would let u[k] act on y[k], one sample early.
    num = np.concatenate([np.zeros(len(dend) - len(num)), num])
    u = np.asarray(u, dtype=float)
    if delay:
        u = np.concatenate([np.zeros(delay), u[:-delay]])
    return signal.lfilter(num, dend, u)


def fit_percent(y: np.ndarray, y_model: np.ndarray) -> float:
    """NRMSE fit [%] as MATLAB's ``compare``: ``100 (1 - |y - y_m| / |y - mean(y)|)``."""
    y, y_model = np.asarray(y, float), np.asarray(y_model, float)
    return float(100.0 * (1.0 - np.linalg.norm(y - y_model) / np.linalg.norm(y - y.mean())))


@dataclass(frozen=True)
class Fit:
    """Output-error estimate of ``b0 / (s^2 + a1 s + a0)`` (eq. 4.1: phi0, theta1, theta0)
    or ``b0 / (s + a0)`` (order 1), with standard errors and 95 % intervals."""

    order: int
    params: dict[str, float]
    stderr: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    poles: tuple[complex, ...]
    fit_percent: float
    delay: int
    residuals: np.ndarray
    y_model: np.ndarray
    u: np.ndarray

    @property
    def dc_gain(self) -> float:
        return self.params["b0"] / self.params["a0"]

    @property
    def natural_frequency(self) -> float:
        return float(np.sqrt(self.params["a0"])) if self.order == 2 else float("nan")

    @property
    def damping(self) -> float:
        if self.order != 2:
            return float("nan")
        return float(self.params["a1"] / (2.0 * np.sqrt(self.params["a0"])))


def _arx_start(u: np.ndarray, y: np.ndarray, T: float, order: int) -> np.ndarray:
    """Continuous ``[b0, a...]`` from a least-squares ARX fit, poles mapped by ``s = ln z / T``;
    a well-damped 20 rad/s guess where the ARX poles are not real and stable."""
    n = order
    rows = np.column_stack([-y[n - k - 1:len(y) - k - 1] for k in range(n)]
                           + [u[n - k - 1:len(u) - k - 1] for k in range(n)])
    theta, *_ = np.linalg.lstsq(rows, y[n:], rcond=None)
    a_d, b_d = theta[:n], theta[n:]
    z = np.roots(np.concatenate([[1.0], a_d]))
    if np.all(np.abs(z.imag) < 1e-9) and np.all((z.real > 0) & (z.real < 1)):
        s = np.log(z.real) / T
        den = np.poly(s)[1:].real
        dc = b_d.sum() / (1.0 + a_d.sum())
        b0 = dc * den[-1]
    else:
        den = np.array([40.0, 400.0]) if n == 2 else np.array([20.0])
        b0 = 0.0
    return np.concatenate([[b0], den])


def fit_oe(u, y, T: float = 1.0 / RATE_HZ, order: int = 2, delay: int = 0) -> Fit:
    """Output-error (PEM with OE noise model) fit of eq. 4.1-4.3: minimise
    ``sum_k (y[k] - H(theta) * u[k])^2`` over ``k > order`` with Levenberg-Marquardt
    (``scipy.optimize.least_squares``), denominators in log space so they stay positive.

    The covariance is ``s^2 (J'J)^-1`` at the optimum (``s^2`` the residual variance with
    ``N - n_params`` degrees of freedom), carried to the natural parameters by the delta
    method; intervals use Student's t.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise LogError(f"input and output must be 1-D and of equal length, got {u.shape} "
                       f"and {y.shape}")
    if order not in (1, 2):
        raise LogError(f"order must be 1 or 2 (eq. 4.1 is second order), got {order}")
    if len(u) < 20 * (order + 1):
        raise LogError(f"{len(u)} samples are too few to fit {order + 1} parameters")
    if np.std(u) == 0:
        raise LogError("the input is constant: nothing to identify")
    start = _arx_start(u, y, T, order)
    names = ["b0", "a1", "a0"] if order == 2 else ["b0", "a0"]

    def unpack(theta: np.ndarray) -> tuple[float, np.ndarray]:
        return theta[0], np.exp(theta[1:])

    def residual(theta: np.ndarray) -> np.ndarray:
        b0, den = unpack(theta)
        return (y - simulate_tf(b0, tuple(den), u, T, delay))[order:]

    x0 = np.concatenate([[start[0]], np.log(np.maximum(start[1:], 1e-3))])
    if x0[0] == 0.0:
        x0[0] = np.dot(u, y) / np.dot(u, u) * start[-1]
    sol = least_squares(residual, x0, method="lm", xtol=1e-12, ftol=1e-12)
    b0, den = unpack(sol.x)
    r = residual(sol.x)
    dof = max(len(r) - len(sol.x), 1)
    s2 = float(r @ r) / dof
    J = sol.jac
    cov_theta = s2 * np.linalg.pinv(J.T @ J)
    # Natural parameters: b0 directly, a_i = exp(theta_i).
    grad = np.diag(np.concatenate([[1.0], den]))
    cov = grad @ cov_theta @ grad.T
    se = np.sqrt(np.diag(cov))
    values = np.concatenate([[b0], den])
    tq = stats.t.ppf(0.975, dof)
    params = dict(zip(names, map(float, values)))
    stderr = dict(zip(names, map(float, se)))
    ci = {k: (params[k] - tq * stderr[k], params[k] + tq * stderr[k]) for k in names}
    y_model = simulate_tf(b0, tuple(den), u, T, delay)
    poles = tuple(np.roots(np.concatenate([[1.0], den])))
    return Fit(order, params, stderr, ci, poles, fit_percent(y[order:], y_model[order:]),
               delay, r, y_model, u.copy())


@dataclass(frozen=True)
class ResidualTests:
    """Whiteness of the residuals and their independence from the input, as MATLAB's
    ``resid``: autocorrelations (lags 1..M) and input cross-correlations (lags -M..M)
    inside the 99 % band ``+-2.58 / sqrt(N)``."""

    white: bool
    independent: bool
    max_autocorrelation: float
    max_cross_correlation: float
    band: float


def residual_tests(residuals, u, max_lag: int = 25) -> ResidualTests:
    """`ResidualTests` of `residuals` against the input `u` (aligned, same length)."""
    e = np.asarray(residuals, dtype=float) - np.mean(residuals)
    u = np.asarray(u, dtype=float)[-len(e):]
    u = u - u.mean()
    n = len(e)
    band = 2.58 / np.sqrt(n)
    r0 = e @ e
    auto = np.array([e[k:] @ e[:n - k] / r0 for k in range(1, max_lag + 1)])
    norm = np.sqrt(r0 * (u @ u))
    cross = np.array([(e[k:] @ u[:n - k] if k >= 0 else e[:n + k] @ u[-k:]) / norm
                      for k in range(-max_lag, max_lag + 1)])
    return ResidualTests(bool(np.all(np.abs(auto) <= band)),
                         bool(np.all(np.abs(cross) <= band)),
                         float(np.max(np.abs(auto))), float(np.max(np.abs(cross))), float(band))


AXIS_STICK = {"roll": ("S_phi", "w_phi"), "pitch": ("S_theta", "w_theta"),
              "yaw": ("S_psi", "w_psi")}


def identify(log: pd.DataFrame, axis: str = "roll", start: float | None = None,
             stop: float | None = None, order: int = 2, delay: int = 0,
             repair: bool = True) -> Fit:
    """The whole pipeline for one axis: validate, repair dropouts, body rates (zero-phase
    25-Hz filter), then `fit_oe` of stick -> body rate on ``[start, stop)`` seconds from the
    log's first sample."""
    if axis not in AXIS_STICK:
        raise LogError(f"axis must be one of {list(AXIS_STICK)}, got {axis!r}")
    log = validate_log(log)
    if repair:
        log = repair_dropouts(log)
    rates = body_rates(log)
    t = log["t"].to_numpy() - log["t"].iloc[0]
    keep = np.ones(len(t), dtype=bool)
    if start is not None:
        keep &= t >= start
    if stop is not None:
        keep &= t < stop
    if keep.sum() < 200:
        raise LogError(f"segment [{start}, {stop}) s has {int(keep.sum())} samples; "
                       "choose at least 2 s")
    stick, rate = AXIS_STICK[axis]
    T = float(np.median(np.diff(log["t"].to_numpy())))
    return fit_oe(log[stick].to_numpy()[keep], rates[rate].to_numpy()[keep], T, order, delay)


def summary(fit: Fit, axis: str) -> dict:
    """A JSON-ready summary of a fit: parameters, standard errors, intervals, poles,
    natural frequency, damping, DC gain, fit % and the residual tests."""
    tests = residual_tests(fit.residuals, fit.u[fit.order:])
    return {"axis": axis, "order": fit.order, "params": fit.params, "stderr": fit.stderr,
            "ci95": {k: list(v) for k, v in fit.ci95.items()},
            "poles": [{"re": float(np.real(p)), "im": float(np.imag(p))} for p in fit.poles],
            "natural_frequency": fit.natural_frequency, "damping": fit.damping,
            "dc_gain": fit.dc_gain, "fit_percent": fit.fit_percent, "delay": fit.delay,
            "residuals_white": tests.white, "residuals_independent": tests.independent}
