"""Chapter 11: discrete LQ design — Riccati value iteration (Algorithm 1), reference
augmentation (eq. 11.38-11.53), observer poles (Algorithm 2), and recovering the unpublished
input weight ``Q2`` from the printed gains (inverse LQ).

Gains follow the report's sign convention ``u = -K x`` (eq. 11.3), inputs
``[S_phi, S_theta, F_z, S_psi]`` and the state order of eq. 7.14.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import least_squares

from quadmodel.errors import QuadmodelError
from quadmodel import published
from quadmodel.model import linear, spectrum
from quadmodel.model.parameters import Parameters, finite_number

__all__ = ["H_R", "DesignError", "RICCATI_FAILURE", "ValueIteration", "value_iteration", "reference_augmented",
           "ReferenceDesign", "reference_design", "KS_ENTRIES", "KR_ENTRY", "KR_INDICES",
           "REFERENCE_NAMES", "TF_ENTRY", "TF_NAMES", "printed_Ks", "PrintedGain",
           "printed_gains", "algorithm_1_reference", "gain_input_rounding", "InverseLQ",
           "inverse_lq", "fit_input_weights", "POLE_SPACING", "observer_poles",
           "observer_gain", "OBSERVERS", "NOISE_CHANNELS", "NoiseModel", "noise_model",
           "kalman_gain",
           "Design", "weights", "design", "yaw_scheduled", "velocity_feedforward"]

#: eq. 11.53: the reference drives x, y, z and psi (rows are the outputs of eq. 7.25).
H_R = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]], dtype=float)


class DesignError(QuadmodelError):
    """Weights or systems an LQ design cannot use (wrong shapes, not PSD, not converging),
    or a design that is not fit to use (non-finite gains, unstable closed-loop poles)."""


#: What a Riccati failure means for this model, in the user's terms.
RICCATI_FAILURE = ("the LQ design's Riccati equation (eq. 11.18-11.19) has no stabilising "
                   "solution: some mode cannot be moved by the inputs (b0_*, m) or is not "
                   "seen by the weights (q1e_*), or the plant is badly scaled (T, a1_*, a0_*)")


@dataclass(frozen=True)
class ValueIteration:
    """Result of Algorithm 1: gain `K`, Riccati matrix `S`, iterations run, and whether the
    printed stopping rule was met before `max_iter`."""

    K: np.ndarray
    S: np.ndarray
    iterations: int
    converged: bool
    history: tuple[float, ...] = ()


def _check_weights(Phi, Gamma, Q1, Q2) -> tuple[np.ndarray, ...]:
    Phi, Gamma, Q1, Q2 = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (Phi, Gamma, Q1, Q2))
    n, k = Gamma.shape
    if Phi.shape != (n, n) or Q1.shape != (n, n) or Q2.shape != (k, k):
        raise DesignError(f"shapes do not fit: Phi {Phi.shape}, Gamma {Gamma.shape}, "
                          f"Q1 {Q1.shape}, Q2 {Q2.shape}")
    for name, M in (("Phi", Phi), ("Gamma", Gamma), ("Q1", Q1), ("Q2", Q2)):
        if not np.all(np.isfinite(M)):
            raise DesignError(f"{name} has non-finite entries")
    for name, M in (("Q1", Q1), ("Q2", Q2)):
        if not np.allclose(M, M.T) or np.min(np.linalg.eigvalsh((M + M.T) / 2)) < -1e-12:
            raise DesignError(f"{name} must be symmetric positive semi-definite")
    if np.min(np.linalg.eigvalsh(Q2)) <= 0:
        raise DesignError("Q2 must be positive definite (eq. 11.15 inverts Q2 + Gamma' S Gamma)")
    return Phi, Gamma, Q1, Q2


def value_iteration(Phi, Gamma, Q1, Q2, rtol: float = 1e-6, max_iter: int = 100_000,
                    reference: np.ndarray | None = None) -> ValueIteration:
    """Algorithm 1 as printed: iterate eq. 11.18-11.19 from ``S = Q1`` until
    ``|K - K_old| <= rtol |K|`` (matrix 2-norms, MATLAB's ``norm``).

    With a `reference` gain (e.g. ``control.dlqr``'s), ``history`` records the relative
    distance ``|K - reference| / |reference|`` after each iteration."""
    Phi, Gamma, Q1, Q2 = _check_weights(Phi, Gamma, Q1, Q2)
    history: list[float] = []
    ref_norm = np.linalg.norm(reference, 2) if reference is not None else 1.0

    def record(K: np.ndarray) -> None:
        if reference is not None:
            history.append(float(np.linalg.norm(K - reference, 2) / ref_norm))

    S = Q1.copy()
    K_old = np.zeros((Gamma.shape[1], Phi.shape[0]))
    K = np.linalg.solve(Q2 + Gamma.T @ S @ Gamma, Gamma.T @ S @ Phi)
    S = Q1 + Phi.T @ S @ Phi - K.T @ Gamma.T @ S @ Phi
    record(K)
    iterations = 1
    while np.linalg.norm(K - K_old, 2) > rtol * np.linalg.norm(K, 2):
        if iterations >= max_iter:
            return ValueIteration(K, S, iterations, False, tuple(history))
        K_old = K
        K = np.linalg.solve(Q2 + Gamma.T @ S @ Gamma, Gamma.T @ S @ Phi)
        S = Q1 + Phi.T @ S @ Phi - K.T @ Gamma.T @ S @ Phi
        record(K)
        iterations += 1
    return ValueIteration(K, S, iterations, True, tuple(history))


def reference_augmented(disc: ct.StateSpace, Q1e: np.ndarray, H_r: np.ndarray = H_R
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``Phi, Gamma, H_e, Q1`` of the system augmented with a step reference model
    ``x_r(k+1) = x_r(k)`` (eq. 11.40-11.48): ``e = [-H_s  H_r] x`` and
    ``Q1 = H_e' Q1e H_e``."""
    n, k = disc.B.shape
    r = H_r.shape[1]
    Phi = np.block([[disc.A, np.zeros((n, r))], [np.zeros((r, n)), np.eye(r)]])
    Gamma = np.vstack([disc.B, np.zeros((r, k))])
    H_e = np.hstack([-disc.C, H_r])
    return Phi, Gamma, H_e, H_e.T @ Q1e @ H_e


@dataclass(frozen=True)
class ReferenceDesign:
    """``u = -Ks x_s - Kr x_r`` (eq. 11.50) for the weights `Q1e`, `Q2`."""

    Ks: np.ndarray
    Kr: np.ndarray
    Q1e: np.ndarray
    Q2: np.ndarray
    closed_loop_poles: np.ndarray


def reference_design(disc: ct.StateSpace, Q2, Q1e: np.ndarray, H_r: np.ndarray = H_R) -> ReferenceDesign:
    """The DARE solution of the reference-augmented problem, obtained without a DARE solver
    on the augmented system (its reference modes sit on the unit circle and are
    uncontrollable, so the augmented pair is not stabilisable).

    ``Ks`` is ``control.dlqr`` of the plant with ``Q1 = H_s' Q1e H_s``: the uncontrollable
    reference states do not change it. ``Kr = (Q2 + G' S G)^-1 G' S_sr`` where the
    plant-reference block ``S_sr`` of the Riccati matrix solves the Stein equation
    ``S_sr = -H_s' Q1e H_r + (Phi - G Ks)' S_sr`` (eq. 11.19 restricted to that block,
    with ``Phi_r = I``).
    """
    Q2 = np.atleast_2d(np.asarray(Q2, dtype=float))
    A, B, C = disc.A, disc.B, disc.C
    try:
        Ks, S, poles = ct.dlqr(A, B, C.T @ Q1e @ C, Q2)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        # slycot's SB02OD says "generalized Schur form ... stability condition": a mode that
        # the inputs cannot move or the weights do not see, or a badly scaled plant.
        raise DesignError(RICCATI_FAILURE + f" ({type(exc).__name__})") from None
    Acl = A - B @ Ks
    n, r = A.shape[0], H_r.shape[1]
    rhs = -C.T @ Q1e @ H_r
    # vec(X) - (I_r kron Acl') vec(X) = vec(rhs) for X = rhs + Acl' X.
    M = np.eye(n * r) - np.kron(np.eye(r), Acl.T)
    S_sr = np.linalg.solve(M, rhs.reshape(-1, order="F")).reshape((n, r), order="F")
    Kr = np.linalg.solve(Q2 + B.T @ S @ B, B.T @ S_sr)
    return ReferenceDesign(np.asarray(Ks), Kr, Q1e, Q2, spectrum.canonical_order(poles))


#: The four rows of eq. 11.56 in ``data/published.toml`` (one entry per row).
KS_ENTRIES = ("eq-11.56-Ks-roll", "eq-11.56-Ks-pitch", "eq-11.56-Ks-z", "eq-11.56-Ks-yaw")
#: eq. 11.55 in ``data/published.toml``; its four numbers are the ``Kr`` entries
#: (S_phi, r_y), (S_theta, r_x), (F_z, r_z), (S_psi, r_psi), as (input, reference) indices
#: with the references in the column order of `H_R` (r_x, r_y, r_z, r_psi).
KR_ENTRY = "eq-11.55-Kr"
KR_INDICES = ((0, 1), (1, 0), (2, 2), (3, 3))
REFERENCE_NAMES = ("r_x", "r_y", "r_z", "r_psi")
#: eq. 4.4-4.6 in ``data/published.toml``: the printed transfer-function coefficients
#: (b0, a1, a0 for roll, pitch, yaw) whose rounding propagates into the gains.
TF_ENTRY = "eq-4.4-4.6-tf"
TF_NAMES = tuple(f"{k}_{a}" for a in linear.AXES for k in ("b0", "a1", "a0"))


def printed_Ks(as_printed: bool = False) -> np.ndarray:
    """eq. 11.56 as a 4x15 matrix from ``data/published.toml``; ``as_printed`` keeps the
    print's column positions (the yaw row's misplaced entries) instead of where they belong."""
    Ks = np.zeros((4, len(linear.STATE_NAMES)))
    for entry_id in KS_ENTRIES:
        e = published.entry(entry_id)
        cols = e.get("printed_columns", e["columns"]) if as_printed else e["columns"]
        row = linear.INPUT_NAMES.index(e["row"])
        for name, value in zip(cols, e["published"]):
            Ks[row, linear.STATE_NAMES.index(name)] = value
    return Ks


@dataclass(frozen=True)
class PrintedGain:
    """One printed gain: its entry in ``published.toml``, its place in ``[Ks Kr]`` (row,
    column; Kr's columns follow Ks's 15), the printed value and its half-unit rounding."""

    entry_id: str
    label: str
    row: int
    column: int
    printed: float
    half_unit: float


def printed_gains(as_printed: bool = False) -> tuple[PrintedGain, ...]:
    """The 19 printed non-zero gains: 15 of ``Ks`` (eq. 11.56) and 4 of ``Kr``
    (eq. 11.55), each with the tolerance its entry states (half a unit in the last printed
    digit). ``as_printed`` keeps the yaw row's two entries in the print's columns."""
    n = len(linear.STATE_NAMES)
    gains = []
    for entry_id in KS_ENTRIES:
        e = published.entry(entry_id)
        cols = e.get("printed_columns", e["columns"]) if as_printed else e["columns"]
        row = linear.INPUT_NAMES.index(e["row"])
        for k, (name, value) in enumerate(zip(cols, e["published"])):
            gains.append(PrintedGain(entry_id, f"Ks[{e['row']}, {name}]", row,
                                     linear.STATE_NAMES.index(name), float(value),
                                     published.half_unit(entry_id, k)))
    for k, (row, ref) in enumerate(KR_INDICES):
        gains.append(PrintedGain(KR_ENTRY, f"Kr[{linear.INPUT_NAMES[row]}, "
                                 f"{REFERENCE_NAMES[ref]}]", row, n + ref,
                                 float(published.value(KR_ENTRY, k)),
                                 published.half_unit(KR_ENTRY, k)))
    return tuple(gains)


def algorithm_1_reference(disc: ct.StateSpace, Q2, Q1e: np.ndarray, H_r: np.ndarray = H_R
                          ) -> ReferenceDesign:
    """``Ks, Kr`` as the report computed them: Algorithm 1 with its printed stopping rule
    on the reference-augmented system (eq. 11.40-11.53). It stops short of
    `reference_design`'s stationary solution by up to 0.013 on the position gains, more than
    their printed rounding (notebook 11), so the inverse LQ fits this computation."""
    Phi, Gamma, _, Q1 = reference_augmented(disc, Q1e, H_r)
    vi = value_iteration(Phi, Gamma, Q1, Q2)
    if not vi.converged:
        raise DesignError(f"Algorithm 1 did not meet its stopping rule in {vi.iterations} "
                          "iterations: check that the weights are positive")
    n = disc.A.shape[0]
    Ks, Kr = vi.K[:, :n], vi.K[:, n:]
    return ReferenceDesign(Ks, Kr, Q1e, np.atleast_2d(np.asarray(Q2, dtype=float)),
                           spectrum.eigenvalues(disc.A - disc.B @ Ks))


def _q2_diagonal(q2) -> np.ndarray:
    q2 = np.asarray(q2, dtype=float)
    if q2.shape != (4,) or not np.all(np.isfinite(q2)) or np.any(q2 <= 0):
        raise DesignError("Q2 must be given as its four diagonal elements, finite and > 0 "
                          f"(S_phi, S_theta, F_z, S_psi); got {q2!r}")
    return q2.copy()


def gain_input_rounding(p: Parameters, q2, gains: tuple[PrintedGain, ...] | None = None
                        ) -> np.ndarray:
    """How far the rounding of the printed transfer-function coefficients (eq. 4.4-4.6,
    half a unit each, from ``published.toml``) can move each gain in `gains`: the
    linearised envelope ``sum_n |dK/dtheta_n| h_n``, by central differences over each
    coefficient's half-unit (same unit as the gain). Sensitivities come from the stationary
    design (`reference_design`), which Algorithm 1's early stop would make ragged."""
    q2 = _q2_diagonal(q2)
    gains = printed_gains() if gains is None else gains
    Q1e = weights(p)[0]
    rows = np.array([g.row for g in gains])
    cols = np.array([g.column for g in gains])

    def K(q: Parameters) -> np.ndarray:
        ref = reference_design(linear.discrete(q), np.diag(q2), Q1e)
        return np.hstack([ref.Ks, ref.Kr])[rows, cols]

    spread = np.zeros(len(gains))
    for k, name in enumerate(TF_NAMES):
        h = published.half_unit(TF_ENTRY, k)
        v = getattr(p, name)
        spread += np.abs(K(p.replace(**{name: v + h})) - K(p.replace(**{name: v - h}))) / 2
    return spread


@dataclass(frozen=True)
class InverseLQ:
    """The inverse-LQ objective at one diagonal ``Q2`` (see `inverse_lq`).

    ``computed`` are the gains by Algorithm 1, ``tolerance = half_unit + input_rounding``
    and ``residual = (computed - printed) / tolerance``, one per `gains` entry; ``objective``
    is ``sum(residual**2)``. ``converged``, ``evaluations`` (of the objective) and
    ``optimality`` (scipy's first-order measure) describe the optimiser when the value comes
    from `fit_input_weights`."""

    q2: np.ndarray
    gains: tuple[PrintedGain, ...]
    computed: np.ndarray
    half_unit: np.ndarray
    input_rounding: np.ndarray
    residual: np.ndarray
    objective: float
    converged: bool | None = None
    evaluations: int | None = None
    optimality: float | None = None

    @property
    def printed(self) -> np.ndarray:
        return np.array([g.printed for g in self.gains])

    @property
    def tolerance(self) -> np.ndarray:
        return self.half_unit + self.input_rounding

    @property
    def half_units(self) -> np.ndarray:
        """Error of each gain in units of its printed rounding alone (|.| <= 1: the printed
        digits are reproduced)."""
        return (self.computed - self.printed) / self.half_unit

    @property
    def relative_error(self) -> np.ndarray:
        return (self.computed - self.printed) / np.abs(self.printed)


def inverse_lq(p: Parameters, q2, gains: tuple[PrintedGain, ...] | None = None) -> InverseLQ:
    """The inverse-LQ objective at the diagonal input weight `q2` (S_phi, S_theta, F_z,
    S_psi), with ``Q1e`` (eq. 11.54) and the plant of `p`:

        J(q2) = sum_k ((K_k(q2) - P_k) / (h_k + e_k(q2)))^2

    over the printed gains `gains` (default: the 19 of eq. 11.55-11.56, `printed_gains`).
    ``K_k`` is computed as the report did, by Algorithm 1 on the reference-augmented system
    (`algorithm_1_reference`); ``P_k`` is the printed value, ``h_k`` its half-unit rounding
    and ``e_k`` the rounding of eq. 4.4-4.6 propagated into it (`gain_input_rounding`) —
    the tolerance rule of ``published.toml``: half a unit in the last printed digit plus
    propagated input rounding. ``|residual| <= 1`` means the entry is reproduced within it.
    """
    q2 = _q2_diagonal(q2)
    gains = printed_gains() if gains is None else gains
    ref = algorithm_1_reference(linear.discrete(p), np.diag(q2), weights(p)[0])
    K = np.hstack([ref.Ks, ref.Kr])
    computed = np.array([K[g.row, g.column] for g in gains])
    half = np.array([g.half_unit for g in gains])
    rounding = gain_input_rounding(p, q2, gains)
    residual = (computed - np.array([g.printed for g in gains])) / (half + rounding)
    return InverseLQ(q2, gains, computed, half, rounding, residual,
                     float(np.sum(residual ** 2)))


def fit_input_weights(p: Parameters, x0=None, gains: tuple[PrintedGain, ...] | None = None
                      ) -> InverseLQ:
    """Inverse LQ: the diagonal ``Q2`` that minimises the objective of `inverse_lq` (least
    squares in ``log Q2``, so the weights stay positive). `x0` is the starting diagonal
    (default ``[1e-3, 1e-3, 0.1, 1e-3]``, a decade-level guess). Rows of ``Ks`` depend
    almost only on their own weight; Algorithm 1's integer stopping iteration shared by all
    rows adds jumps of about 0.05 half-units, so the finite-difference step is 0.1 % of each
    weight (about 7 half-units on the position gains), well above them."""
    gains = printed_gains() if gains is None else gains
    x0 = _q2_diagonal([1e-3, 1e-3, 0.1, 1e-3] if x0 is None else x0)
    # Unknowns y = log(Q2 / x0): steps of 1e-3 in y, 0.1 % of each weight.
    sol = least_squares(lambda y: inverse_lq(p, x0 * np.exp(y), gains).residual,
                        x0=np.zeros(4), diff_step=1e-3, xtol=1e-12, ftol=1e-12, gtol=1e-10)
    fit = inverse_lq(p, x0 * np.exp(sol.x), gains)
    return dataclasses.replace(fit, converged=bool(sol.success), evaluations=int(sol.nfev),
                               optimality=float(sol.optimality))


#: Algorithm 2 spreads the observer poles by this much so that they are distinct.
POLE_SPACING = 0.001


def observer_poles(disc: ct.StateSpace, p_scale: float = 4.0,
                   spacing: float = POLE_SPACING) -> np.ndarray:
    """Observer poles of Algorithm 2: ``pole_fastest / p_scale + spacing * k`` for
    ``k = 1..n``, where ``pole_fastest`` is the smallest eigenvalue of ``Phi`` (eq. 11.31)."""
    if p_scale <= 0:
        raise DesignError(f"p_scale must be > 0, got {p_scale}")
    eig = np.linalg.eigvals(disc.A)
    fastest = float(np.min(np.abs(eig)))
    poles = fastest / p_scale + spacing * np.arange(1, disc.A.shape[0] + 1)
    if np.max(np.abs(poles)) >= 1:
        raise DesignError(f"observer poles up to {np.max(np.abs(poles)):.4g} are outside the "
                          f"unit circle (fastest plant pole {fastest:.4g}, p_scale "
                          f"{p_scale:g}, spacing {spacing:g}): raise p_scale or reduce the "
                          "spacing")
    return poles


def observer_gain(disc: ct.StateSpace, poles: np.ndarray | None = None,
                  method: str = "varga") -> np.ndarray:
    """``L`` with ``eig(Phi - L H) = poles`` by pole placement on the dual system
    (``L = place(Phi', H', poles)'``, Algorithm 2). `method` ``"varga"`` uses slycot's
    SB01BD (``control.place_varga``), ``"yt"`` scipy's Yang-Tits (``control.place``).
    With six outputs ``L`` is not unique: compare designs by ``eig(Phi - L H)``."""
    poles = observer_poles(disc) if poles is None else np.asarray(poles, dtype=float)
    if method not in ("varga", "yt"):
        raise DesignError(f"method must be 'varga' or 'yt', got {method!r}")
    import warnings
    try:
        with warnings.catch_warnings():
            # SB01BD flags large feedback norms (|L| ~ 2500 here is expected for poles four
            # times faster than the plant); scipy's Yang-Tits warns that it stopped iterating
            # with the poles placed. The placed poles are checked by the tests.
            warnings.simplefilter("ignore")
            place = ct.place_varga if method == "varga" else ct.place
            L = place(disc.A.T, disc.C.T, poles).T
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"the observer poles of Algorithm 2 cannot be placed "
                          f"({type(exc).__name__}: {str(exc).splitlines()[0][:80]}): the plant "
                          "(b0_*, a1_*, a0_*, m, If, T) or p_scale makes them unreachable"
                          ) from None
    return np.asarray(L)


#: Observers `design` can give the LQ controller: Algorithm 2's placed poles (the report's)
#: or the steady-state Kalman filter of ch. 16.3 (`kalman_gain`).
OBSERVERS = ("algorithm-2", "kalman")

#: The process-noise channels of `noise_model`: a disturbance on each plant input, then the
#: earth-frame forces of the plant additions (`quadmodel.simulation.disturbances`).
NOISE_CHANNELS = tuple(f"d_{u}" for u in linear.INPUT_NAMES) + ("F_x", "F_y", "F_z_earth")


@dataclass(frozen=True)
class NoiseModel:
    """``x(k+1) = Phi x + Gamma u + G w``, ``y = H x + v`` with ``E[w w'] = QN`` and
    ``E[v v'] = RN`` (white; channels of `w`: `NOISE_CHANNELS`)."""

    G: np.ndarray
    QN: np.ndarray
    RN: np.ndarray


def noise_model(p: Parameters) -> NoiseModel:
    """The noise model of the ch. 16.3 Kalman filter for `p`.

    Measurement: ``RN = vicon_variance I_6`` (ch. 5.2: independent, on positions [m^2] and
    angles [rad^2]). Process, all held over a sample (ZOH, like the sticks):

    * a white disturbance on each plant input, standard deviation ``kf_sigma_stick`` on
      ``S_phi, S_theta, S_psi`` [stick] and ``kf_sigma_fz`` on ``F_z`` [N]; it enters
      through ``Gamma``;
    * the coloured force disturbances of the plant additions, ``dist_sigma_{x,y,z}`` [N]
      with correlation times ``dist_tau_{x,y,z}`` [s] (calibrated to Table 14.1:
      ``quadmodel.studies.calibrate.load_calibrated()``; 0 at the defaults). They enter
      the velocities as ``F / m`` (hover, ``psi = 0``: earth and body axes agree). A
      Gauss-Markov process is not white, and the 15 observer states of `LQController` leave
      no room for its states, so it is replaced by the white noise of the same low-frequency
      power: intensity ``2 sigma^2 tau`` [N^2 s] (its spectral density at 0), i.e. variance
      ``2 sigma^2 tau / T`` per held sample. Above ``1 / tau`` this overstates the
      disturbance, which makes the filter a little faster than the optimum.

    The torque disturbances ``dist_sigma_{phi,theta,psi}`` are stick-unit inputs (eq.
    4.4-4.6) and add to the input term. Raises `DesignError` for a measurement variance of
    0 (the filter would invert a singular ``C M C' + RN``)."""
    if not p.vicon_variance > 0:
        raise DesignError(f"the Kalman filter needs measurement noise: vicon_variance must "
                          f"be > 0 m^2 (ch. 5.2: 0.002), got {p.vicon_variance!r}")
    disc = linear.discrete(p)
    n = disc.A.shape[0]
    Bf = np.zeros((n, 3))
    for j, v in enumerate(("v1", "v2", "v3")):
        Bf[linear.STATE_NAMES.index(v), j] = 1.0 / p.m
    Gf = linear.zoh_blocks(linear.continuous(p).A, Bf, p.T)[1]
    stick = [p.kf_sigma_stick ** 2 + getattr(p, f"dist_sigma_{a}") ** 2 for a in linear.AXES]
    q_input = [stick[0], stick[1], p.kf_sigma_fz ** 2, stick[2]]
    q_force = [2 * getattr(p, f"dist_sigma_{c}") ** 2 * getattr(p, f"dist_tau_{c}") / p.T
               for c in ("x", "y", "z")]
    return NoiseModel(np.hstack([disc.B, Gf]), np.diag(q_input + q_force),
                      p.vicon_variance * np.eye(disc.C.shape[0]))


def kalman_gain(disc: ct.StateSpace, noise: NoiseModel) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """Steady-state Kalman gain ``L``, prediction covariance ``M`` and poles
    ``eig(Phi - L H)`` of `noise` on `disc` by ``control.dlqe``.

    dlqe's ``L = Phi M H' (H M H' + RN)^-1`` is the gain of the *predictor*
    ``x_hat(k+1) = Phi x_hat + Gamma u + L (y - H x_hat)``, the form of Algorithm 2's
    observer in `LQController` (eq. 11.26), so it drops in for ``L`` unchanged (tested)."""
    try:
        L, M, poles = ct.dlqe(disc.A, noise.G, disc.C, noise.QN, noise.RN)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError("the Kalman filter's Riccati equation has no stabilising solution "
                          "(a mode without process noise or not seen by the Vicon outputs: "
                          "kf_sigma_stick, kf_sigma_fz, dist_sigma_*, vicon_variance; "
                          f"{type(exc).__name__})") from None
    return np.asarray(L), np.asarray(M), spectrum.canonical_order(poles)


@dataclass(frozen=True)
class Design:
    """The LQ controller of ch. 11 for one parameter set: weights, gains and poles.
    `observer` names how ``L`` was designed (`OBSERVERS`)."""

    Q1e: np.ndarray
    Q2: np.ndarray
    Ks: np.ndarray
    Kr: np.ndarray
    Ki: np.ndarray
    L: np.ndarray
    observer_poles: np.ndarray
    regulator_poles: np.ndarray
    observer: str = "algorithm-2"


def weights(p: Parameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Q1e`` (6x6, eq. 11.54), ``Q2`` (4x4) and ``Ki`` (4x6, eq. 11.71) from `p`.

    ``Ki``'s sign pattern is eq. 11.71's: an x error is corrected by pitch (negative x
    acceleration for positive pitch, eq. 7.8), a y error by roll.
    """
    Q1e = np.diag([p.q1e_x, p.q1e_y, p.q1e_z, 0.0, 0.0, p.q1e_psi])
    Q2 = np.diag([p.q2_phi, p.q2_theta, p.q2_z, p.q2_psi])
    Ki = np.zeros((4, 6))
    Ki[0, 1], Ki[1, 0], Ki[2, 2], Ki[3, 5] = -p.ki_xy, p.ki_xy, -p.ki_z, -p.ki_psi
    return Q1e, Q2, Ki


def design(p: Parameters | None = None, observer: str = "algorithm-2") -> Design:
    """Gains of ch. 11 for parameters `p`: ``Ks, Kr`` (reference design with the weights in
    `p`), ``Ki`` (eq. 11.71) and the observer ``L``: Algorithm 2's (``p.p_scale``) by
    default, or with ``observer="kalman"`` the steady-state Kalman filter of ch. 16.3 for
    the noise model of `p` (`noise_model`, `kalman_gain`); the regulator is the same."""
    p = p or Parameters()
    if observer not in OBSERVERS:
        raise DesignError(f"observer must be one of {OBSERVERS}, got {observer!r}")
    disc = linear.discrete(p)
    Q1e, Q2, Ki = weights(p)
    ref = reference_design(disc, Q2, Q1e)
    if observer == "kalman":
        L, _, poles = kalman_gain(disc, noise_model(p))
    else:
        poles = observer_poles(disc, p.p_scale)
        L = observer_gain(disc, poles)
    return Design(Q1e, Q2, ref.Ks, ref.Kr, Ki, L, poles, ref.closed_loop_poles, observer)


def yaw_scheduled(K: np.ndarray, psi: float, columns: tuple[int, int]) -> np.ndarray:
    """Gain scheduling of ch. 11.6: the columns of `K` acting on the earth-frame pair
    (x, y) at `columns` are multiplied by the yaw rotation ``C_z(psi)`` (eq. 11.72), so the
    gain acts on the position error seen in the vehicle's heading frame.

    Apply it to ``Ks`` (x, y states), ``Kr`` (x, y references) and ``Ki`` (x, y integral
    states); the body-frame velocities ``v1, v2`` need no rotation. ``psi = 0`` returns `K`.
    """
    K = np.array(K, dtype=float, copy=True)
    c, s = np.cos(psi), np.sin(psi)
    C_z = np.array([[c, s], [-s, c]])
    i, j = columns
    K[:, [i, j]] = K[:, [i, j]] @ C_z
    return K


def velocity_feedforward(p: Parameters, design: Design, drag: float = 0.0) -> np.ndarray:
    """``Kff`` (4 x 3): the input added to ``u`` per m/s of reference velocity ``[v1, v2,
    v3]`` (heading frame, z down), so that a reference moving at constant velocity is held
    with no position error (not in the report, whose references are positions).

    The reference state moving at ``v`` is the equilibrium of the continuous eq. 7.21
    without positions, ``A_r x_r + B_r u = 0`` with ``v1, v2, v3 = v`` and ``psi = 0``,
    solved as ``x_r = N_x v``, ``u = N_u v``; then ``Kff = Ks_r N_x + N_u`` (the state
    feedback acting on ``x_hat - x_ref``, plus the input that holds it). `drag` [N s/m]
    adds a linear horizontal drag ``-drag / m`` on ``v1, v2`` (eq. 7.8-7.9 have none), so
    the equilibrium holds a tilt against it; 0 gives ``N_x`` the velocity rows only and
    ``N_u`` the collective against eq. 7.10's inflow damping. Units: sticks and F_z [N]
    per m/s."""
    drag = finite_number(drag, "drag", DesignError, nonnegative=True)
    sys = linear.continuous(p)
    A, B = np.array(sys.A), np.array(sys.B)
    names = linear.STATE_NAMES
    for v in ("v1", "v2"):
        A[names.index(v), names.index(v)] -= drag / p.m
    rows = [k for k, n in enumerate(names) if n not in ("x", "y", "z")]
    nr, k = len(rows), B.shape[1]
    fixed = [rows.index(names.index(n)) for n in ("v1", "v2", "v3", "psi")]
    M = np.zeros((nr + k, nr + k))
    M[:nr, :nr], M[:nr, nr:] = A[np.ix_(rows, rows)], B[rows]
    M[nr + np.arange(4), fixed] = 1.0
    rhs = np.zeros((nr + k, 3))
    rhs[nr:nr + 3] = np.eye(3)
    try:
        Z = np.linalg.solve(M, rhs)
    except np.linalg.LinAlgError:
        raise DesignError("the model has no equilibrium moving at a constant velocity "
                          "(singular steady-state equations): check b0_*, a0_*, m") from None
    return np.asarray(design.Ks, dtype=float)[:, rows] @ Z[:nr] + Z[nr:]
