"""Chapter 16.2: a steady-state Kalman predictor of the platform's position from its Vicon
samples, as an alternative to the velocity compensation of eq. 12.1.

The report's ch. 16 asks for a "prediction of the platform's movement". Eq. 12.1 leads the
reference by ``lambda v`` with the platform's velocity ``v``; here the platform's state is
estimated from its noisy Vicon positions by a Kalman filter on a motion model (per axis,
x and y independent and alike) and its position is predicted ``lead`` seconds ahead:

    x_hat(k+1|k) = Phi x_hat(k|k-1) + L (z_k - H x_hat(k|k-1))      (predictor form)
    x_hat(k|k)   = x_hat(k|k-1) + M (z_k - H x_hat(k|k-1)),   M = Phi^-1 L
    p_ref(k)     = H expm(A lead) x_hat(k|k)                          (the lead)

with the steady-state gain ``L`` and the a-priori covariance ``P = cov(x - x_hat(k|k-1))``
from ``control.dlqe`` (the discrete Riccati equation is python-control's, not solved here).
The filter and predictor together are one discrete LTI system ``z -> p_ref`` (`predictor`)
run with ``control.forced_response``.

Motion models (continuous, per axis, discretised exactly at ``T``: ``Phi = expm(A T)``, the
process-noise covariance ``Q_d`` by Van Loan's matrix exponential, `MotionModel`):

* `constant_velocity`: white acceleration of intensity ``q`` [m^2/s^3] (states p, v).
* `singer`: Singer's (1970) acceleration, a first-order Markov process of variance
  ``sigma_a^2`` [m^2/s^4] and correlation time ``tau_m`` [s] (states p, v, a): a manoeuvre
  (the iRobot's stop, turn on the spot and restart) is an acceleration that lasts
  about ``tau_m``.

The intensities come from the platform model's own statistics (`platform_statistics`, over
long seeded `platform.random_path` runs): ``q`` is the measured diffusion rate of the
velocity, ``sum (Delta v)^2 / duration`` per axis (the velocity of a white-acceleration
model has that variance growth per second); Singer's ``tau_m`` is the mean duration of a
stop (turn on the spot), and ``sigma_a^2 = q / (2 tau_m)``, so that its velocity has the
same long-run diffusion ``2 sigma_a^2 tau_m`` as the constant-velocity model's.
Measurement noise: the Vicon precision of ch. 1.3 (`parameters.VICON_PRECISION_VARIANCE`).

The lead is the loop's measured lag (`loop_lag`): the phase delay ``-arg T(e^{jwT}) / w``
of the linear tracking loop ``r_x -> x`` at the platform's median velocity frequency
(`platform_frequency`: half the velocity power of the paths lies below it). The flights
that compare the predictor with eq. 12.1 on Test 8 are `fly_prediction`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import control as ct
import numpy as np
import pandas as pd
import scipy.linalg
import scipy.signal

from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters, finite_number
from quadmodel.simulation.platform import (YAW_FROM_TEST8, Z_REF, PlatformPath,
                                           TrackingReference, random_path,
                                           tracking_reference)
from quadmodel.simulation.scenarios import make_controllers, tracking_errors
from quadmodel.simulation.simulate import MixedBatch, simulate

__all__ = ["EstimatorError", "MotionModel", "constant_velocity", "singer",
           "PlatformStatistics", "STATISTICS_SEEDS", "statistics_paths", "platform_statistics",
           "platform_frequency", "loop_lag",
           "Gain", "steady_state_gain", "predictor", "predict", "vicon_positions",
           "eq_12_1_positions", "kalman_positions", "PredictedReference",
           "predicted_reference", "fly_prediction"]


class EstimatorError(QuadmodelError):
    """Arguments the platform estimator cannot use (non-finite, wrongly shaped, negative)."""


def _number(value, name: str, **kw) -> float:
    return finite_number(value, name, EstimatorError, **kw)


@dataclass(frozen=True)
class MotionModel:
    """A per-axis motion model ``x' = A x + B w`` (``w`` white, intensity `intensity`),
    measured as ``z = H x + v`` with ``var(v) = r`` [m^2], sampled at `T` [s].

    `Phi` ``= expm(A T)`` and `Qd` (Van Loan: the covariance the noise adds over one sample,
    exact for the continuous model) are computed when the model is made."""

    name: str
    A: np.ndarray
    B: np.ndarray
    intensity: float
    r: float
    T: float
    Phi: np.ndarray
    Qd: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def H(self) -> np.ndarray:
        """The measured position: ``[1, 0, ...]`` (1, n)."""
        return np.eye(1, self.n)

    def transition(self, lead: float) -> np.ndarray:
        """``expm(A lead)``: the noise-free state `lead` [s] ahead."""
        lead = _number(lead, "lead", nonnegative=True)
        return scipy.linalg.expm(self.A * lead)


def _model(name, A, B, intensity, T, r) -> MotionModel:
    T = _number(T, "T", positive=True)
    r = _number(r, "r (the measurement variance)", positive=True)
    n = A.shape[0]
    # Van Loan (1978): expm of [[-A, B W B'], [0, A']] T holds Phi' and Phi^-1 Qd.
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = intensity * B @ B.T
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * T)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    Qd = (Qd + Qd.T) / 2
    arrays = [np.array(a, dtype=float) for a in (A, B, Phi, Qd)]
    for a in arrays:
        a.setflags(write=False)
    A, B, Phi, Qd = arrays
    return MotionModel(name, A, B, float(intensity), r, T, Phi, Qd)


def constant_velocity(q: float, T: float | None = None, r: float = VICON_PRECISION_VARIANCE
                      ) -> MotionModel:
    """Constant velocity: states ``[p, v]``, white acceleration of intensity `q`
    [m^2/s^3]; `r` the Vicon variance [m^2] (ch. 1.3); `T` default ``Parameters().T``."""
    q = _number(q, "q", positive=True)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    return _model("constant velocity", A, B, q, Parameters().T if T is None else T, r)


def singer(sigma_a2: float, tau_m: float, T: float | None = None,
           r: float = VICON_PRECISION_VARIANCE) -> MotionModel:
    """Singer (1970): states ``[p, v, a]``, ``a' = -a / tau_m + w`` with the stationary
    acceleration variance `sigma_a2` [m^2/s^4] (white intensity ``2 sigma_a2 / tau_m``)
    and the manoeuvre time constant `tau_m` [s]; `r` [m^2]; `T` [s]."""
    sigma_a2 = _number(sigma_a2, "sigma_a2", positive=True)
    tau_m = _number(tau_m, "tau_m", positive=True)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0 / tau_m]])
    B = np.array([[0.0], [0.0], [1.0]])
    return _model("Singer", A, B, 2 * sigma_a2 / tau_m, Parameters().T if T is None else T, r)


@dataclass(frozen=True)
class PlatformStatistics:
    """Statistics of `random_path` runs: the velocity diffusion ``q`` [m^2/s^3] per axis,
    the mean stop (turn on the spot) ``tau_m`` [s], the mean time between wall contacts
    [s], and Singer's ``sigma_a2 = q / (2 tau_m)`` [m^2/s^4]."""

    q: float
    tau_m: float
    between_contacts: float
    sigma_a2: float
    duration: float
    seeds: tuple[int, ...]

    def models(self, T: float | None = None, r: float = VICON_PRECISION_VARIANCE
               ) -> dict[str, MotionModel]:
        """``{"CV": constant_velocity, "Singer": singer}`` with these intensities."""
        return {"CV": constant_velocity(self.q, T, r),
                "Singer": singer(self.sigma_a2, self.tau_m, T, r)}


def _paths_for(seeds, duration, T, path_kwargs) -> list[PlatformPath]:
    seeds = tuple(seeds)
    if not seeds:
        raise EstimatorError("seeds must be a non-empty sequence of path seeds")
    return [random_path(duration, s, T, **(path_kwargs or {})) for s in seeds]


#: The path seeds `platform_statistics` and `platform_frequency` measure by default (other
#: seeds than the flights', so the filter is not fitted to the paths it is judged on).
STATISTICS_SEEDS = tuple(range(100, 110))


def statistics_paths(seeds: Sequence[int] = STATISTICS_SEEDS,
                     duration: float | None = None, T: float | None = None,
                     **path_kwargs) -> list[PlatformPath]:
    """The platform paths ``random_path(duration, seed, T, **path_kwargs)`` (default
    `duration` `STATISTICS_DURATION`) that `platform_statistics` and `platform_frequency`
    measure: made once, they can be given to both (``paths=``)."""
    return _paths_for(seeds, STATISTICS_DURATION if duration is None else duration, T,
                      path_kwargs)


#: [s] Length of each path `platform_statistics` measures by default.
STATISTICS_DURATION = 600.0


def platform_statistics(seeds: Sequence[int] = STATISTICS_SEEDS,
                        duration: float = STATISTICS_DURATION,
                        T: float | None = None, *, paths: list[PlatformPath] | None = None,
                        **path_kwargs) -> PlatformStatistics:
    """Measure `PlatformStatistics` on ``random_path(duration, seed, T, **path_kwargs)`` for
    each seed (`STATISTICS_SEEDS` by default), or on the `paths` given (`statistics_paths`;
    then `duration` is recorded as given)."""
    paths = _paths_for(seeds, duration, T, path_kwargs) if paths is None else paths
    dv2 = sum(float(np.sum(np.diff(q.vx) ** 2) + np.sum(np.diff(q.vy) ** 2)) for q in paths)
    total = sum(q.duration for q in paths)
    contacts = sum(q.contacts.size for q in paths)
    if contacts == 0:
        raise EstimatorError("the paths never reach a wall: make them longer")
    stopped = sum(float(np.sum(np.hypot(q.vx, q.vy) == 0.0)) * q.T for q in paths)
    q = dv2 / (2 * total)
    tau_m = stopped / contacts
    return PlatformStatistics(q, tau_m, total / contacts, q / (2 * tau_m), float(duration),
                              tuple(int(s) for s in seeds))


def platform_frequency(seeds: Sequence[int] = STATISTICS_SEEDS,
                       duration: float = STATISTICS_DURATION, T: float | None = None, *,
                       paths: list[PlatformPath] | None = None, **path_kwargs) -> float:
    """The median frequency [rad/s] of the platform's velocity (Welch spectrum of vx and vy,
    averaged over the paths): half the velocity power lies below it. Eq. 12.1's error
    ``lambda v`` is driven by the velocity, so that is the frequency its lead must fit.
    `paths`: measure these instead (`statistics_paths`)."""
    paths = _paths_for(seeds, duration, T, path_kwargs) if paths is None else paths
    spectra = []
    for q in paths:
        for v in (q.vx, q.vy):
            f, S = scipy.signal.welch(np.asarray(v), fs=1 / q.T, nperseg=min(8192, v.size))
            spectra.append(S)
    S = np.mean(spectra, axis=0)
    c = np.cumsum(S) / np.sum(S)
    return float(2 * np.pi * f[int(np.searchsorted(c, 0.5))])


def loop_lag(sys: ct.LTI, omega: float) -> float:
    """The phase delay [s] of a tracking loop `sys` (SISO ``r -> y``, discrete or
    continuous) at `omega` [rad/s]: ``-arg T(j omega) / omega``, the phase unwrapped from
    low frequency. For a reference ``v t`` plus slow changes it is the time the output
    trails by, the lead a predictor should give."""
    omega = _number(omega, "omega", positive=True)
    w = np.linspace(omega / 200, omega, 200)
    s = np.exp(1j * w * sys.dt) if sys.isdtime() else 1j * w
    fr = np.array([complex(np.squeeze(sys(x))) for x in s])
    return float(-np.unwrap(np.angle(fr))[-1] / omega)


@dataclass(frozen=True)
class Gain:
    """The steady-state filter of `model`: predictor gain `L` (``control.dlqe``), a-priori
    covariance `P` (``cov(x - x_hat(k|k-1))``), filter gain ``M = Phi^-1 L``, a-posteriori
    covariance ``Pf = (I - M H) P`` and the predictor's eigenvalues `E` (of
    ``Phi - L H``)."""

    L: np.ndarray
    P: np.ndarray
    M: np.ndarray
    Pf: np.ndarray
    E: np.ndarray


def steady_state_gain(model: MotionModel) -> Gain:
    """The steady-state Kalman gain and covariance of `model` (`Gain`) from
    ``control.dlqe(Phi, I, H, Qd, r)``."""
    if not isinstance(model, MotionModel):
        raise EstimatorError(f"model must be a MotionModel (constant_velocity or singer), "
                             f"got {model!r}")
    L, P, E = ct.dlqe(model.Phi, np.eye(model.n), model.H, model.Qd, [[model.r]])
    M = np.linalg.solve(model.Phi, L)
    Pf = (np.eye(model.n) - M @ model.H) @ P
    return Gain(L, P, M, (Pf + Pf.T) / 2, E)


def predictor(model: MotionModel, lead: float, gain: Gain | None = None) -> ct.StateSpace:
    """The filter and lead as one discrete system ``z -> p_ref`` (dt = ``model.T``): the
    state is ``x_hat(k|k-1)``, the output ``H expm(A lead) x_hat(k|k)`` [m]."""
    g = gain if gain is not None else steady_state_gain(model)
    H, Phi = model.H, model.Phi
    F = model.transition(lead)
    A = Phi - g.L @ H
    C = H @ F @ (np.eye(model.n) - g.M @ H)
    D = H @ F @ g.M
    return ct.ss(A, g.L, C, D, model.T)


def _positions(z, name: str) -> np.ndarray:
    try:
        z = np.array(z, dtype=float)
    except (TypeError, ValueError):
        raise EstimatorError(f"{name} must be an array of numbers, got {type(z).__name__}"
                             ) from None
    if z.ndim not in (1, 2) or z.shape[0] < 2:
        raise EstimatorError(f"{name} must have shape (K,) or (K, axes) with K >= 2 samples, "
                             f"got {z.shape}")
    if not np.all(np.isfinite(z)):
        raise EstimatorError(f"{name} must be finite: fill or drop the missing Vicon samples "
                             "first")
    return z


def predict(model: MotionModel, z, lead: float, x0=None, gain: Gain | None = None
            ) -> np.ndarray:
    """The predicted positions [m] `lead` [s] ahead from the Vicon positions `z` [m],
    ``(K,)`` or ``(K, axes)`` sampled at ``model.T``; same shape as `z`. `x0`: the initial
    ``x_hat(0|-1)``, ``(n,)`` or ``(n, axes)``; default: at the first sample, at rest."""
    z = _positions(z, "z")
    lead = _number(lead, "lead", nonnegative=True)
    Z = z.reshape(z.shape[0], -1)
    if x0 is None:
        X0 = np.zeros((model.n, Z.shape[1]))
        X0[0] = Z[0]
    else:
        X0 = _positions(x0, "x0")
        if X0.size != model.n * Z.shape[1]:
            raise EstimatorError(f"x0 must have shape ({model.n},) or ({model.n}, "
                                 f"{Z.shape[1]}), got {np.shape(x0)}")
        X0 = X0.reshape(model.n, Z.shape[1])
    sys = predictor(model, lead, gain)
    t = np.arange(Z.shape[0]) * model.T
    out = np.column_stack([ct.forced_response(sys, t, Z[:, j], X0=X0[:, j]).outputs
                           for j in range(Z.shape[1])])
    return out.reshape(z.shape)


def vicon_positions(path: PlatformPath, variance: float = VICON_PRECISION_VARIANCE,
                    seed: int = 0) -> np.ndarray:
    """The platform's ``(x, y)`` [m] as the Vicon measures it, ``(K, 2)``: the path plus
    white noise of `variance` [m^2] from ``numpy.random.default_rng(seed)``."""
    variance = _number(variance, "variance", nonnegative=True)
    rng = np.random.default_rng(seed)
    xy = np.column_stack([path.x, path.y])
    return xy + math.sqrt(variance) * rng.standard_normal(xy.shape)


def eq_12_1_positions(path: PlatformPath, lam: float) -> np.ndarray:
    """Eq. 12.1's compensated ``(x, y)`` [m] at the samples, ``(K, 2)``: the path's exact
    position plus `lam` [s] times its exact velocity (`platform.TrackingReference`)."""
    lam = _number(lam, "lam")
    return np.column_stack([path.x + lam * path.vx, path.y + lam * path.vy])


def kalman_positions(path: PlatformPath, model: MotionModel, lead: float, seed: int = 0
                     ) -> np.ndarray:
    """The predicted ``(x, y)`` [m], ``(K, 2)``, from the Vicon samples of `path`
    (`vicon_positions` with ``model.r`` and `seed`), `lead` [s] ahead."""
    if not math.isclose(path.T, model.T, rel_tol=1e-12):
        raise EstimatorError(f"the path samples at T = {path.T} s, the model at "
                             f"{model.T} s: build both with one T")
    return predict(model, vicon_positions(path, model.r, seed), lead)


@dataclass(frozen=True)
class PredictedReference:
    """A tracking reference whose x, y are given per run at the samples (`xy`,
    ``(B, 2, K)``); z, yaw and the platform come from `base` (a `TrackingReference`).
    `lead` ``(B,)`` [s] replaces eq. 12.1's lambda; `scenarios.tracking_errors` reads it
    like a `TrackingReference` (platform position minus vehicle position)."""

    base: TrackingReference
    xy: np.ndarray
    lead: np.ndarray

    paths = property(lambda self: self.base.paths)
    samples = property(lambda self: self.base.samples)
    path_index = property(lambda self: self.base.path_index)
    T = property(lambda self: self.base.T)
    n_runs = property(lambda self: self.base.n_runs)
    duration = property(lambda self: self.base.duration)
    lam = property(lambda self: self.lead)

    def __call__(self, t: float) -> np.ndarray:
        r = np.atleast_2d(self.base(t)).copy()
        k = min(max(int(round(t / self.T)), 0), self.xy.shape[-1] - 1)
        r[:, :2] = self.xy[:, :, k]
        return r


def predicted_reference(paths: Sequence[PlatformPath], xy: Sequence, lead, z: float = Z_REF,
                        psi: float = 0.0, *, yaw_from: float | None = None
                        ) -> PredictedReference:
    """A `PredictedReference` for `simulate`: run ``i`` flies ``xy[i]`` ``(K, 2)`` over
    ``paths[i]``; `lead` [s] per run (or one); `z`, `psi`, `yaw_from` as
    `platform.tracking_reference`."""
    paths = list(paths)
    arrays = [_positions(a, "xy") for a in xy]
    if len(arrays) != len(paths):
        raise EstimatorError(f"{len(arrays)} position arrays for {len(paths)} paths: give one "
                             "per run")
    base = tracking_reference(paths, 0.0, z, psi, yaw_from=yaw_from)
    K = base.samples.shape[-1]
    if any(a.shape[0] < K or a.ndim != 2 or a.shape[1] != 2 for a in arrays):
        raise EstimatorError(f"each xy must have shape (K, 2) with K >= {K} samples")
    stacked = np.stack([a[:K].T for a in arrays])
    stacked.setflags(write=False)
    lead_a = np.array(np.broadcast_to(np.asarray(lead, dtype=float), (len(paths),)))
    if not np.all(np.isfinite(lead_a)):
        raise EstimatorError(f"lead must be finite, got {lead!r}")
    lead_a.setflags(write=False)
    return PredictedReference(base, stacked, lead_a)


def fly_prediction(methods: dict, seeds: Sequence[int] = (0, 1, 2), *,
                   controllers: Sequence[str] = ("PID", "LQ"), duration: float = 180.0,
                   transient: float = 10.0, params: Parameters | None = None, design=None,
                   vicon_variance: float | None = None, noise: bool = True,
                   battery: bool = True, substeps: int = 4, sim_seed: int = 0,
                   yaw_from: float | None = YAW_FROM_TEST8) -> pd.DataFrame:
    """Fly Test 8 (App. A.4.2) with each reference of `methods` over each platform seed.

    ``methods = {label: fn}`` with ``fn(controller, path) -> (xy (K, 2), lead [s])``: e.g.
    eq. 12.1 at its best lambda (`eq_12_1_positions`) or a Kalman predictor
    (`kalman_positions`). All runs are one `simulate` call from hover at (0, 0, -1) with
    Test 8's settings (`campaign.run_campaign`'s: Vicon noise of the vehicle
    `vicon_variance`, default ch. 1.3's `parameters.VICON_PRECISION_VARIANCE`, battery,
    yaw tracked from `yaw_from`).
    Returns `scenarios.tracking_errors` after `transient` [s] with ``controller``,
    ``method`` and ``lead`` columns, one row per (controller, method, seed)."""
    if not methods:
        raise EstimatorError("methods must name at least one reference")
    p = params or Parameters()
    p = p.replace(vicon_variance=VICON_PRECISION_VARIANCE if vicon_variance is None
                  else vicon_variance)
    factories = make_controllers(p, design)
    paths = _paths_for(seeds, duration, p.T, None)
    runs = [(c, m, q) for c in controllers for m in methods for q in paths]
    xy, leads = zip(*[methods[m](c, q) for c, m, q in runs])
    ref = predicted_reference([q for _, _, q in runs], xy, leads, Z_REF, 0.0,
                              yaw_from=yaw_from)
    parts = [(factories[c](), [i for i, r in enumerate(runs) if r[0] == c])
             for c in controllers]
    ctrl = parts[0][0] if len(parts) == 1 else MixedBatch(parts)
    start = np.tile([0.0, 0.0, Z_REF], (len(runs), 1))
    res = simulate(ctrl, ref, duration, params=p, position=start, seed=sim_seed,
                   substeps=substeps, noise=noise, battery=battery)
    table = tracking_errors(res, ref, transient=transient)
    table.insert(0, "method", [m for _, m, _ in runs])
    table.insert(0, "controller", [c for c, _, _ in runs])
    return table.rename(columns={"lam": "lead"})
