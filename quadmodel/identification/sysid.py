"""Chapter 4: the output-error fit of eq. 4.1-4.3 (ZOH model, intervals, residual tests,
held-out validation) and the tables and Fig. 8.4-style plots of its fits.

The fit takes any uniformly sampled input/output pair of a tidy frame (`fit_columns`,
`identify_axes`): stick -> body rate of a Vicon log (`quadmodel.identification.logs`, whose
`body_rate_frame` adds the rates), or a Betaflight log's rate command -> gyro rate
(`quadmodel.identification.blackbox`). `identify` runs the whole Appendix A.1 pipeline for
one axis of a Vicon log. Nothing passed in is modified; bad input raises `logs.LogError`.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy import linalg, signal, stats
from scipy.optimize import least_squares

from quadmodel.identification.excitation import Excitation, check_input, check_vicon_pair
from quadmodel.identification.intervals import (MAX_CONDITION, bartlett_lag, hac_covariance,
                                                normal_inverse)
from quadmodel.identification.logs import AXIS_STICK, RATE_HZ, LogError, body_rate_frame

__all__ = ["zoh", "simulate_tf", "fit_percent", "bartlett_lag", "MAX_CONDITION",
           "hac_covariance", "Validation", "COVARIANCES", "Fit", "fit_oe", "validate_fit",
           "ResidualTests", "residual_tests", "fit_columns", "identify", "identify_axes",
           "summary", "fits_table", "plot_fits", "MIN_DELAYED_SHARE", "max_delay_limit"]


# --- output-error fit of eq. 4.1 ----------------------------------------------------------

def zoh(b0: float, den: tuple[float, ...], T: float) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator (coefficients of ``z^-k``) of ``b0 / (s^n + den[0] s^(n-1)
    + ... + den[-1])`` sampled with a zero-order hold at `T` [s], as
    ``control.c2d(..., method="zoh")``.

    Orders 1 and 2 in closed form (the ZOH equivalent reproduces the step response at the
    samples: ``b1 = y_step(T)`` and the DC gain fixes ``b2``), about a thousand times cheaper
    than ``control.c2d`` inside the least-squares loop and free of its root-finding error at
    repeated poles. Higher orders from the matrix exponential of ``[[A, B], [0, 0]] T``.
    """
    den = tuple(float(d) for d in den)
    n = len(den)
    if n == 1:
        a = den[0]
        gain = -math.expm1(-a * T) / a if a != 0 else T          # (1 - e^{-aT}) / a
        return np.array([0.0, b0 * gain]), np.array([1.0, -math.exp(-a * T)])
    if n == 2 and den[1] != 0:
        a1, a0 = den
        mu = -0.5 * a1
        x = cmath.sqrt(mu * mu - a0) * T        # the poles are mu +- x / T, real or not
        e1, e2 = cmath.exp(mu * T + x), cmath.exp(mu * T - x)
        # e^{mu T} cosh(x) and e^{mu T} sinh(x) / x without overflow or cancellation.
        ch = (0.5 * (e1 + e2)).real
        if abs(x) > 1e-3:
            shc = ((e1 - e2) / (2.0 * x)).real
        else:
            shc = math.exp(mu * T) * (1.0 + (x * x).real / 6.0 + (x ** 4).real / 120.0)
        d1, d2 = -2.0 * ch, math.exp(-a1 * T)
        k = b0 / a0
        b1 = k * (1.0 - ch + mu * T * shc)       # the step response at t = T
        return np.array([0.0, b1, k * (1.0 + d1 + d2) - b1]), np.array([1.0, d1, d2])
    M = np.zeros((n + 1, n + 1))
    M[0, :n] = -np.asarray(den) * T
    M[1:n, :n - 1] = np.eye(n - 1) * T
    M[0, n] = T
    E = linalg.expm(M)
    Ad, Bd = E[:n, :n], E[:n, n]
    C = np.zeros(n)
    C[-1] = b0
    # Matrix determinant lemma: C adj(zI - Ad) Bd = det(zI - Ad + Bd C) - det(zI - Ad).
    den_d = np.poly(Ad).real
    return np.poly(Ad - np.outer(Bd, C)).real - den_d, den_d


def simulate_tf(b0: float, den: tuple[float, ...], u: np.ndarray, T: float, delay: int = 0
                ) -> np.ndarray:
    """Response of ``b0 / (s^n + ...)`` (ZOH-sampled, `zoh`) to the input sequence `u` held
    over each sample, from rest, delayed by `delay` samples."""
    num, dend = zoh(b0, den, T)
    u = np.asarray(u, dtype=float)
    if delay:
        u = np.concatenate([np.zeros(delay), u[:-delay]])
    return signal.lfilter(num, dend, u)


def fit_percent(y: np.ndarray, y_model: np.ndarray) -> float:
    """NRMSE fit [%] as MATLAB's ``compare``: ``100 (1 - |y - y_m| / |y - mean(y)|)``."""
    y, y_model = np.asarray(y, float), np.asarray(y_model, float)
    return float(100.0 * (1.0 - np.linalg.norm(y - y_model) / np.linalg.norm(y - y.mean())))


@dataclass(frozen=True)
class Validation:
    """The model of a `Fit` simulated from rest over a held-out segment: times `t` [s],
    input `u`, measured `y`, simulated `y_model` and the fit % (samples after the first
    ``order``, as for estimation)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_model: np.ndarray
    fit_percent: float


COVARIANCES = ("hac", "white")


@dataclass(frozen=True)
class Fit:
    """Output-error estimate of ``b0 / (s^2 + a1 s + a0)`` (eq. 4.1: phi0, theta1, theta0)
    or ``b0 / (s + a0)`` (order 1), with standard errors and 95 % intervals.

    `covariance` names how the intervals were computed (``"hac"``: Newey-West sandwich with
    `lag` samples; ``"white"``: ``s^2 (J'J)^-1``); `at_bound` lists bounded parameters
    (``wn``, ``zeta``) that ended on a bound, whose intervals then mean little. `t` and `y`
    are the estimation segment's times and measurements, `validation` a held-out check.
    `excitation` is what the input offered (`excitation.Excitation`), `warnings` one line
    each about the data or the search (weak excitation, skipped delays, a suspect unit).
    """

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
    T: float = 1.0 / RATE_HZ
    covariance: str = "hac"
    lag: int = 0
    at_bound: tuple[str, ...] = ()
    t: np.ndarray | None = None
    y: np.ndarray | None = None
    validation: Validation | None = None
    excitation: Excitation | None = None
    warnings: tuple[str, ...] = ()

    @property
    def dc_gain(self) -> float:
        return self.params["b0"] / self.params["a0"]

    @property
    def natural_frequency(self) -> float:
        """``sqrt(a0)`` [rad/s] (order 2)."""
        return float(np.sqrt(self.params["a0"])) if self.order == 2 else float("nan")

    @property
    def damping(self) -> float:
        """``a1 / (2 sqrt(a0))`` (order 2)."""
        if self.order != 2:
            return float("nan")
        return float(self.params["a1"] / (2.0 * np.sqrt(self.params["a0"])))

    @property
    def validation_fit_percent(self) -> float | None:
        return None if self.validation is None else self.validation.fit_percent


def _arx_start(u: np.ndarray, y: np.ndarray, T: float, order: int) -> np.ndarray:
    """Continuous ``[b0, a...]`` from a least-squares ARX fit, poles mapped by ``s = ln z / T``;
    where the ARX poles are not real and stable, a critically damped guess at ``0.2 / T``
    rad/s (20 rad/s at the Vicon's 100 Hz)."""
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
        w = 0.2 / T
        den = np.array([2.0 * w, w * w]) if n == 2 else np.array([w])
        b0 = 0.0
    return np.concatenate([[b0], den])


def _check_bounds(bounds: dict | None, order: int) -> dict | None:
    """Bounds as ``{"wn": (lo, hi), "zeta": (lo, hi)}`` with defaults for a missing key; for
    order 1, ``wn`` bounds the pole ``a0`` [rad/s] and ``zeta`` is ignored."""
    if bounds is None:
        return None
    unknown = set(bounds) - {"wn", "zeta"}
    if unknown or not bounds:
        raise LogError(f"bounds may give 'wn' [rad/s] and 'zeta', got {sorted(bounds)}; "
                       "e.g. bounds={'wn': (10, 1000), 'zeta': (0.2, 3)}")
    out = {}
    for k in ("wn", "zeta") if order == 2 else ("wn",):
        lo, hi = bounds.get(k, (1e-6, np.inf))
        if not (0 < lo < hi):
            raise LogError(f"bounds[{k!r}] = ({lo}, {hi}) must satisfy 0 < low < high")
        out[k] = (float(lo), float(hi))
    return out


def _fit_one(u, y, T, order, delay, covariance, lag, bounds,
             names=("input", "output")) -> Fit:
    """`_fit_once`, with a fit that diverges or breaks the linear algebra said as a
    `LogError` about the data."""
    diverged = (f"the fit of {names[1]} to {names[0]} (delay {delay}) diverged")
    try:
        fit = _fit_once(u, y, T, order, delay, covariance, lag, bounds)
    except np.linalg.LinAlgError as exc:
        raise LogError(f"{diverged}: {exc}; the data do not determine eq. 4.1") from None
    except ValueError as exc:       # scipy: "Residuals are not finite", "infs or NaNs"
        if "finite" not in str(exc) and "NaN" not in str(exc):
            raise
        raise LogError(f"{diverged}: the model's response is not finite from the start; "
                       f"check the units and scale of {names[0]} and {names[1]} and that "
                       "the segment is excited, or bound the fit (wn, zeta)") from None
    if not (np.all(np.isfinite(list(fit.params.values())))
            and np.all(np.isfinite(fit.residuals))):
        raise LogError(f"{diverged}: its parameters or residuals are not finite; the data "
                       "do not determine eq. 4.1")
    return fit


def _fit_once(u, y, T, order, delay, covariance, lag, bounds) -> Fit:
    start = _arx_start(u, y, T, order)
    names = ["b0", "a1", "a0"] if order == 2 else ["b0", "a0"]
    if start[0] == 0.0:
        start[0] = np.dot(u, y) / np.dot(u, u) * start[-1]
    if bounds is None:
        # Log-space denominators keep the model stable without bounds.
        def natural(theta):
            return np.concatenate([[theta[0]], np.exp(theta[1:])])

        def grad(theta):            # d natural / d theta, for the delta method
            return np.diag(np.concatenate([[1.0], np.exp(theta[1:])]))

        x0 = np.concatenate([[start[0]], np.log(np.maximum(start[1:], 1e-3))])
        lo, hi = None, None
    else:
        # (b0, wn, zeta) or (b0, a0): eq. 4.1 through a1 = 2 zeta wn, a0 = wn^2.
        if order == 2:
            def natural(theta):
                return np.array([theta[0], 2 * theta[2] * theta[1], theta[1] ** 2])

            def grad(theta):
                b0, wn, zeta = theta
                return np.array([[1, 0, 0], [0, 2 * zeta, 2 * wn], [0, 2 * wn, 0]], float)

            wn0 = np.sqrt(max(start[2], 1e-6))
            x0 = np.array([start[0], wn0, start[1] / (2 * wn0)])
            lo = np.array([-np.inf, bounds["wn"][0], bounds["zeta"][0]])
            hi = np.array([np.inf, bounds["wn"][1], bounds["zeta"][1]])
        else:
            def natural(theta):
                return np.asarray(theta, float)

            def grad(theta):
                return np.eye(2)

            x0 = np.array(start, float)
            lo = np.array([-np.inf, bounds["wn"][0]])
            hi = np.array([np.inf, bounds["wn"][1]])
        span = np.where(np.isfinite(hi), hi - lo, 0.0)
        x0 = np.clip(x0, lo + 1e-6 * span, hi - 1e-6 * span)
        # Natural b0 scales with a0: keep the DC gain of the start when clipping moved a0.
        x0[0] = start[0] / start[-1] * natural(x0)[-1]

    def residual(theta: np.ndarray) -> np.ndarray:
        values = natural(theta)
        return (y - simulate_tf(values[0], tuple(values[1:]), u, T, delay))[order:]

    if lo is None:
        sol = least_squares(residual, x0, method="lm", xtol=1e-12, ftol=1e-12)
        at_bound: tuple[str, ...] = ()
    else:
        sol = least_squares(residual, x0, method="trf", bounds=(lo, hi), xtol=1e-12,
                            ftol=1e-12, x_scale="jac")
        inner = ["wn", "zeta"] if order == 2 else ["wn"]
        at_bound = tuple(k for k, v, a, b in zip(inner, sol.x[1:], lo[1:], hi[1:])
                         if np.isclose(v, a, rtol=1e-6) or np.isclose(v, b, rtol=1e-6))
    theta = sol.x
    r = residual(theta)
    J = sol.jac
    dof = max(len(r) - len(theta), 1)
    if covariance == "white":
        cov_theta, used = float(r @ r) / dof * normal_inverse(J), 0
    else:
        cov_theta, used = hac_covariance(J, r, lag)
    D = grad(theta)
    if np.all(np.isfinite(cov_theta)):
        cov = D @ cov_theta @ D.T
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    else:
        se = np.full(len(theta), np.inf)            # not determined by these data
    values = natural(theta)
    tq = stats.t.ppf(0.975, dof)
    params = dict(zip(names, map(float, values)))
    stderr = dict(zip(names, map(float, se)))
    ci = {k: (params[k] - tq * stderr[k], params[k] + tq * stderr[k]) for k in names}
    y_model = simulate_tf(values[0], tuple(values[1:]), u, T, delay)
    poles = tuple(np.roots(np.concatenate([[1.0], values[1:]])))
    return Fit(order, params, stderr, ci, poles, fit_percent(y[order:], y_model[order:]),
               delay, r, y_model, u.copy(), T=float(T), covariance=covariance, lag=int(used),
               at_bound=at_bound, y=y.copy())


#: The delay search ranks its candidates by their residual sums over the same samples, and a
#: candidate delayed by d samples has no model output over the first d of them: every
#: candidate must leave the model at least this share of the segment to fit, so that the
#: sums compare fits of (nearly) the same data rather than a shrinking remainder.
MIN_DELAYED_SHARE = 0.9


def max_delay_limit(samples: int, order: int = 2) -> int:
    """The largest `max_delay` [samples] of ``delay="auto"`` on a segment of `samples`:
    every candidate keeps `MIN_DELAYED_SHARE` of the fitted samples (``k >= order``)."""
    return max(int((1.0 - MIN_DELAYED_SHARE) * (samples - order)), 0)


def fit_oe(u, y, T: float = 1.0 / RATE_HZ, order: int = 2, delay: int | str = 0, *,
           covariance: str = "hac", lag: int | None = None, max_delay: int = 10,
           bounds: dict | None = None, names: tuple[str, str] = ("input", "output"),
           progress=None) -> Fit:
    """Output-error (PEM with OE noise model) fit of eq. 4.1-4.3: minimise
    ``sum_k (y[k] - H(theta) * u[k])^2`` over ``k >= order``, the model simulated from rest
    by ZOH at `T` [s] with an input delay of `delay` samples.

    - ``delay="auto"`` fits every integer delay ``0..max_delay`` and keeps the one with the
      smallest residual sum of squares (all fits use the same samples); a candidate whose
      fit diverges is skipped and named in ``Fit.warnings``. `max_delay` may be at most
      `max_delay_limit` of the segment (a tenth of it); ``progress(done, total)``, if
      given, is called after each candidate.
    - Before fitting, `excitation.check_input` refuses a constant input or output and an
      input that moves in fewer than `excitation.MIN_ACTIVE_SAMPLES` samples; `names`
      (input, output) name the columns in its messages.
    - Unbounded (default): Levenberg-Marquardt on ``(b0, ln a1, ln a0)``, so the denominator
      stays positive. ``bounds={"wn": (lo, hi), "zeta": (lo, hi)}`` instead fits
      ``(b0, wn, zeta)`` by a bounded trust-region method (for data whose excitation stays
      well below the poles); the result is still reported as eq. 4.1.
    - ``covariance="hac"`` (default): Newey-West sandwich (`hac_covariance`, lag `lag` or
      Andrews' rule), for coloured residuals. ``"white"``: ``s^2 (J'J)^-1`` with ``N - p``
      degrees of freedom, right only for white residuals. Both are carried to the natural
      parameters by the delta method; intervals use Student's t.

    Measured on eq. 4.4 with the Appendix A.1 pipeline (30 s at 100 Hz, angle noise of
    the ch. 1.3 precision differentiated and filtered; tests/test_sysid.py): the
    differentiated noise sits above the input band, so the white covariance *overstates*
    the spread (~2.5x) and the HAC one less (~1.4x); with a slow (0.3 Hz) rate disturbance
    the white 95 % intervals cover ~58 % and the HAC ones ~90 %. At the ch. 5.2 variance
    (0.002 rad^2) the rate is drowned (fit ~1 %) and no asymptotic interval means much.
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
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise LogError("input or output holds NaN or inf; repair or drop those samples")
    exc = check_input(u, y, names)
    if covariance not in COVARIANCES:
        raise LogError(f"covariance must be one of {list(COVARIANCES)}, got {covariance!r}")
    bounds = _check_bounds(bounds, order)
    if isinstance(delay, str):
        if delay != "auto":
            raise LogError(f"delay must be a number of samples or 'auto', got {delay!r}")
        limit = max_delay_limit(len(u), order)
        if (isinstance(max_delay, bool) or int(max_delay) != max_delay
                or not 0 <= max_delay <= limit):
            raise LogError(
                f"max_delay (--max-delay) must be a whole number in [0, {limit}] samples "
                f"(0-{limit * T:.4g} s) for this segment of {len(u)} samples, so that every "
                f"candidate delay leaves the fit {MIN_DELAYED_SHARE:.0%} of it; got "
                f"{max_delay!r}: search fewer delays or fit a longer segment")
        fits, failed = [], {}
        for d in range(int(max_delay) + 1):
            try:
                fits.append(_fit_one(u, y, T, order, d, covariance, lag, bounds, names))
            except LogError as why:
                failed[d] = str(why)
            if progress is not None:
                progress(d + 1, int(max_delay) + 1)
        if not fits:
            raise LogError(f"no delay in 0..{max_delay} samples gives a fit: {failed[0]}")
        best = min(fits, key=lambda f: float(f.residuals @ f.residuals))
        notes = () if not failed else (
            f"delay search skipped {len(failed)} of {max_delay + 1} candidates whose fit "
            f"diverged (delays {', '.join(map(str, failed))}) and searched the rest",)
        return replace(best, excitation=exc, warnings=best.warnings + notes)
    if int(delay) != delay or not 0 <= delay < len(u) // 2:
        raise LogError(f"delay must be a whole number of samples in [0, {len(u) // 2}), "
                       f"got {delay!r}")
    return replace(_fit_one(u, y, T, order, int(delay), covariance, lag, bounds, names),
                   excitation=exc)


def validate_fit(fit: Fit, u, y, t=None) -> Validation:
    """`fit`'s model simulated from rest on held-out input `u` against measured `y`."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1 or len(u) <= 20 * (fit.order + 1):
        raise LogError(f"validation input and output must be 1-D, of equal length and longer "
                       f"than {20 * (fit.order + 1)} samples, got {u.shape} and {y.shape}")
    den = tuple(fit.params[k] for k in (("a1", "a0") if fit.order == 2 else ("a0",)))
    y_model = simulate_tf(fit.params["b0"], den, u, fit.T, fit.delay)
    t = np.arange(len(u)) * fit.T if t is None else np.asarray(t, dtype=float)
    return Validation(t, u.copy(), y.copy(), y_model,
                      fit_percent(y[fit.order:], y_model[fit.order:]))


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


def _segment(t: np.ndarray, span: tuple | None, what: str, min_samples: int) -> np.ndarray:
    """Boolean mask of ``span[0] <= t < span[1]`` (either end may be None)."""
    start, stop = (None, None) if span is None else span
    if start is not None and stop is not None and not start < stop:
        raise LogError(f"{what} segment [{start}, {stop}) s is empty: start must be before "
                       "stop")
    keep = np.ones(len(t), dtype=bool)
    if start is not None:
        keep &= t >= start
    if stop is not None:
        keep &= t < stop
    if keep.sum() < min_samples:
        T = float(np.median(np.diff(t))) if len(t) > 1 else float("nan")
        raise LogError(f"{what} segment [{start}, {stop}) s has {int(keep.sum())} samples; "
                       f"choose at least {min_samples} ({min_samples * T:.3g} s); the log "
                       f"spans [0, {t[-1]:.3g}] s")
    return keep


def fit_columns(frame: pd.DataFrame, input: str, output: str, *, time: str = "t",
                start: float | None = None, stop: float | None = None,
                validate: tuple[float, float] | None = None, order: int = 2,
                delay: int | str = 0, max_delay: int = 10, covariance: str = "hac",
                lag: int | None = None, bounds: dict | None = None,
                min_samples: int = 200, model_axis: str | None = None,
                progress=None) -> Fit:
    """`fit_oe` of column `output` against column `input` of a uniformly sampled tidy
    `frame` (any pair: stick -> body rate for a Vicon log, rate command -> gyro rate for a
    Betaflight log) on ``[start, stop)`` seconds from the first sample of column `time`.

    ``validate=(start, stop)`` holds out a second segment: the fitted model is simulated from
    rest over it and its fit % stored in ``Fit.validation``; one that lies inside the
    estimation segment is refused (it would not be held out), a partial overlap is said in
    ``Fit.warnings``. The returned `Fit` carries the segment's times ``t`` [s from the first
    sample] and measurements ``y``.

    ``model_axis`` (roll, pitch, yaw) says the pair is a Vicon log's stick -> body rate:
    before fitting, `excitation.check_vicon_pair` reports the stick's power in the band of
    the eq. 4.4-4.6 model and refuses a gain that betrays a unit slip (angles in degrees,
    sticks in +-1). `progress`: as in `fit_oe`.
    """
    if not isinstance(frame, pd.DataFrame):
        raise LogError(f"frame must be a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in (time, input, output) if c not in frame.columns]
    if missing:
        raise LogError(f"frame has no column(s) {missing}; its columns are "
                       f"{list(frame.columns)}")
    t = frame[time].to_numpy(dtype=float)
    t = t - t[0]
    dt = np.diff(t)
    T = float(np.median(dt))
    if not np.all(np.abs(dt - T) <= 0.05 * T):
        row = int(np.flatnonzero(np.abs(dt - T) > 0.05 * T)[0]) + 1
        raise LogError(f"column {time!r}, row {row}: sampling interval {dt[row - 1]:.4g} s, "
                       f"median {T:.4g} s; resample the frame to a uniform rate")
    u_all = frame[input].to_numpy(dtype=float)
    y_all = frame[output].to_numpy(dtype=float)
    keep = _segment(t, (start, stop), "estimation", min_samples)
    notes: list[str] = []
    held = None
    if validate is not None:
        if len(validate) != 2:
            raise LogError(f"validate must be (start, stop) in s, got {validate!r}")
        held = _segment(t, tuple(validate), "validation", min_samples)
        shared = float(np.mean(keep[held]))
        span = f"[{t[keep][0]:.4g}, {t[keep][-1] + T:.4g}) s"
        if shared == 1.0:
            raise LogError(f"validation segment [{validate[0]}, {validate[1]}) s lies inside "
                           f"the estimation segment {span}: its fit % would not be a "
                           "held-out check; choose a validation segment outside it")
        if shared > 0.0:
            notes.append(f"validation segment [{validate[0]}, {validate[1]}) s overlaps the "
                         f"estimation segment {span} in {shared:.0%} of its samples: its "
                         "fit % is partly not held out")
    names = (input, output)
    if model_axis is not None:
        exc, found = check_vicon_pair(u_all[keep], y_all[keep], T, model_axis, names)
        notes = found + notes
    fit = fit_oe(u_all[keep], y_all[keep], T, order, delay, covariance=covariance, lag=lag,
                 max_delay=max_delay, bounds=bounds, names=names, progress=progress)
    if model_axis is not None:
        fit = replace(fit, excitation=exc)
    validation = None if held is None else validate_fit(fit, u_all[held], y_all[held], t[held])
    return replace(fit, t=t[keep], validation=validation,
                   warnings=tuple(notes) + fit.warnings)


def identify(log: pd.DataFrame, axis: str = "roll", start: float | None = None,
             stop: float | None = None, order: int = 2, delay: int | str = 0,
             repair: bool = True, *, validate: tuple[float, float] | None = None,
             covariance: str = "hac", bounds: dict | None = None) -> Fit:
    """The whole pipeline for one axis of a Vicon log: validate, repair dropouts, body rates
    (zero-phase 25-Hz filter), then `fit_columns` of stick -> body rate (eq. 4.1) on
    ``[start, stop)`` seconds from the log's first sample, excitation and units checked
    against the axis' model (``model_axis``)."""
    if axis not in AXIS_STICK:
        raise LogError(f"axis must be one of {list(AXIS_STICK)}, got {axis!r}")
    stick, rate = AXIS_STICK[axis]
    return fit_columns(body_rate_frame(log, repair), stick, rate, start=start, stop=stop,
                       validate=validate, order=order, delay=delay, covariance=covariance,
                       bounds=bounds, model_axis=axis)


def identify_axes(frame: pd.DataFrame, pairs: dict[str, tuple[str, str]], *,
                  orders: tuple[int, ...] = (1, 2),
                  segments: dict[str, tuple] | None = None,
                  validate: dict[str, tuple] | None = None,
                  **options) -> tuple[pd.DataFrame, dict[tuple[str, int], Fit]]:
    """`fit_columns` for every axis of `pairs` (``axis -> (input, output)``) and every order
    in `orders`: the tidy table of `fits_table` (one row per axis and order) and the fits
    keyed ``(axis, order)``. `segments` and `validate` map an axis to its ``(start, stop)``
    [s]; other keyword `options` go to `fit_columns` (``delay``, ``covariance``, ...)."""
    segments, validate = segments or {}, validate or {}
    unknown = (set(segments) | set(validate)) - set(pairs)
    if unknown:
        raise LogError(f"segments/validate name axes {sorted(unknown)} that are not in "
                       f"pairs {list(pairs)}")
    fits = {}
    for axis, (u, y) in pairs.items():
        start, stop = segments.get(axis, (None, None))
        for order in orders:
            fits[axis, order] = fit_columns(frame, u, y, start=start, stop=stop,
                                            validate=validate.get(axis), order=order,
                                            **options)
    return fits_table(fits), fits


def summary(fit: Fit, axis: str) -> dict:
    """A JSON-ready summary of a fit: parameters, standard errors, intervals, poles,
    natural frequency, damping, DC gain, fit % (estimation and validation), delay, the
    covariance used, the residual tests, the excitation and the warnings."""
    tests = residual_tests(fit.residuals, fit.u[fit.order:])
    return {"axis": axis, "order": fit.order, "params": fit.params, "stderr": fit.stderr,
            "ci95": {k: list(v) for k, v in fit.ci95.items()},
            "poles": [{"re": float(np.real(p)), "im": float(np.imag(p))} for p in fit.poles],
            "natural_frequency": fit.natural_frequency, "damping": fit.damping,
            "dc_gain": fit.dc_gain, "fit_percent": fit.fit_percent,
            "validation_fit_percent": fit.validation_fit_percent,
            "delay": fit.delay, "delay_s": fit.delay * fit.T, "T": fit.T,
            "samples": len(fit.u), "covariance": fit.covariance, "lag": fit.lag,
            "at_bound": list(fit.at_bound),
            "residuals_white": tests.white, "residuals_independent": tests.independent,
            "excitation": None if fit.excitation is None else fit.excitation.as_dict(),
            "warnings": list(fit.warnings)}


def fits_table(fits: dict) -> pd.DataFrame:
    """One row per fit (keys ``(axis, order)`` or ``axis``): parameters and standard errors
    (``se_*``), wn [rad/s], zeta, DC gain, fit % (estimation, validation), delay [samples and
    s], the residual tests and the covariance used."""
    rows = []
    for key, fit in fits.items():
        axis = key[0] if isinstance(key, tuple) else key
        s = summary(fit, axis)
        row = {"axis": axis, "order": fit.order}
        for k in ("b0", "a1", "a0"):
            row[k] = fit.params.get(k, np.nan)
            row[f"se_{k}"] = fit.stderr.get(k, np.nan)
        row.update({k: s[k] for k in ("natural_frequency", "damping", "dc_gain",
                                      "fit_percent", "validation_fit_percent", "delay",
                                      "delay_s", "samples", "residuals_white",
                                      "residuals_independent", "covariance", "lag")})
        row["at_bound"] = ",".join(fit.at_bound)
        rows.append(row)
    table = pd.DataFrame(rows)
    return table.astype({"validation_fit_percent": float}) if rows else table


def plot_fits(fits: dict, title: str = "Model vs measured body rate (cf. Fig. 8.4)",
              unit: str = "rad/s"):
    """A figure in the style of Fig. 8.4: per fit (keys axis or ``(axis, order)``) the
    measured rate and the model's simulated rate against time, validation segments
    included. Returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    from quadmodel import plotting

    plotting.use_style()
    fig, axes = plt.subplots(len(fits), 1, figsize=(7.0, 2.2 * len(fits) + 0.6),
                             squeeze=False)
    for ax, (key, fit) in zip(axes[:, 0], fits.items()):
        label = key if isinstance(key, str) else f"{key[0]} (order {key[1]})"
        t = fit.t if fit.t is not None else np.arange(len(fit.u)) * fit.T
        # Fig. 8.4's colours (measured blue, model red); the measurement is drawn on top
        # and the model dashed, so neither hides the other where they agree.
        ax.plot(t, fit.y, color="C0", lw=1.0, zorder=3, label="measured")
        ax.plot(t, fit.y_model, color="C3", ls="--", lw=1.4, zorder=2,
                label=f"model, fit {fit.fit_percent:.0f} %")
        if fit.validation is not None:
            v = fit.validation
            ax.plot(v.t, v.y, color="C0", lw=1.0, zorder=3)
            ax.plot(v.t, v.y_model, color="C1", ls="--", lw=1.4, zorder=2,
                    label=f"validation, fit {v.fit_percent:.0f} %")
        ax.set_ylabel(f"{label} [{unit}]")
        ax.legend(loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title(title)
    fig.tight_layout()
    return fig
