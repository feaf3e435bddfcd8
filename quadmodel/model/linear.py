"""The 15-state linear model of ch. 7, its ZOH discretisation (ch. 7.1) and analysis helpers.

`continuous` builds ``A, B, C`` from the scalar equations 7.2-7.20 (the printed matrices
eq. 7.23-7.25 are garbled; the tests check this model equal to the SymPy Jacobian of
`quadmodel.model.symbolic`). Every LTI operation is python-control's.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from quadmodel.errors import QuadmodelError
from quadmodel.memo import memo
from quadmodel.model.parameters import Parameters

__all__ = ["STATE_NAMES", "INPUT_NAMES", "OUTPUT_NAMES", "AXES", "ModelError", "continuous",
           "from_symbolic", "discrete", "zoh_blocks", "attitude_tf", "subsystem", "ranks",
           "frequency_response", "Margins", "margins", "phase_at"]

STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "v1", "v2", "v3",
               "w_phi", "w_theta", "w_psi", "wd_phi", "wd_theta", "wd_psi")  # eq. 7.14
INPUT_NAMES = ("S_phi", "S_theta", "F_z", "S_psi")
OUTPUT_NAMES = ("x", "y", "z", "phi", "theta", "psi")                       # eq. 7.25
AXES = ("phi", "theta", "psi")


class ModelError(QuadmodelError):
    """A model that cannot be analysed as asked (non-finite, wrong shape, unstable, ...)."""


def _index(name: str) -> int:
    return STATE_NAMES.index(name)


def continuous(p: Parameters | None = None) -> ct.StateSpace:
    """Continuous ``A, B, C`` (D = 0) of eq. 7.21-7.22 from the scalar eq. 7.2-7.20.

    Inputs ``[S_phi, S_theta, F_z, S_psi]`` (sticks in +-100 units, ``F_z`` in N, eq. 6.21);
    outputs the Vicon-measured positions [m] and Euler angles [rad].
    """
    p = p or Parameters()
    n = len(STATE_NAMES)
    A = np.zeros((n, n))
    B = np.zeros((n, len(INPUT_NAMES)))
    i = _index
    for pos, vel in (("x", "v1"), ("y", "v2"), ("z", "v3")):          # eq. 7.2-7.4
        A[i(pos), i(vel)] = 1.0
    for ang in AXES:                                                   # eq. 7.5-7.7
        A[i(ang), i(f"w_{ang}")] = 1.0
    A[i("v1"), i("theta")] = -p.g                                      # eq. 7.8
    A[i("v2"), i("phi")] = p.g                                         # eq. 7.9
    A[i("v3"), i("v3")] = p.If / p.m                                   # eq. 7.10
    B[i("v3"), INPUT_NAMES.index("F_z")] = 1.0 / p.m
    stick = {"phi": "S_phi", "theta": "S_theta", "psi": "S_psi"}
    for ang in AXES:                                                   # eq. 7.18-7.20
        b0, a1, a0 = p.transfer_function(ang)
        A[i(f"w_{ang}"), i(f"wd_{ang}")] = 1.0
        A[i(f"wd_{ang}"), i(f"w_{ang}")] = -a0
        A[i(f"wd_{ang}"), i(f"wd_{ang}")] = -a1
        B[i(f"wd_{ang}"), INPUT_NAMES.index(stick[ang])] = b0
    C = np.zeros((len(OUTPUT_NAMES), n))
    for k, name in enumerate(OUTPUT_NAMES):
        C[k, i(name)] = 1.0
    return ct.ss(A, B, C, 0, states=list(STATE_NAMES), inputs=list(INPUT_NAMES),
                 outputs=list(OUTPUT_NAMES), name="quadrotor")


def from_symbolic(p: Parameters | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` evaluated from the SymPy Jacobian at hover (`quadmodel.model.symbolic.jacobians`)."""
    from quadmodel.model import symbolic

    p = p or Parameters()
    A_sym, B_sym = symbolic.jacobians()
    values = {sym: getattr(p, name) for sym, name in symbolic.PARAMETER_SYMBOLS.items()}
    return (np.array(A_sym.subs(values), dtype=float), np.array(B_sym.subs(values), dtype=float))


def discrete(p: Parameters | None = None, method: str = "zoh") -> ct.StateSpace:
    """``Phi, Gamma, H`` of eq. 7.31-7.35: `continuous` sampled with ``c2d`` at ``p.T``.
    Computed once per parameter set and method (the designs, the observer, the noise model
    and the closed loops all start from it); every call returns its own copy."""
    return _discrete(p or Parameters(), method)


@memo(32, copy=True)
def _discrete(p: Parameters, method: str) -> ct.StateSpace:
    return ct.c2d(continuous(p), p.T, method=method)


def zoh_blocks(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = e^{AT}``, ``Gamma = int_0^T e^{A eta} d eta B`` (eq. 7.31-7.32).

    Computed independently of ``c2d`` from the exponential of the block matrix
    ``[[A, B], [0, 0]] T`` (Van Loan), for the tests.
    """
    from scipy.linalg import expm

    n, k = B.shape
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def attitude_tf(axis: str, p: Parameters | None = None) -> ct.TransferFunction:
    """Stick-to-body-rate transfer function of eq. 4.4-4.6 for `axis` (phi, theta, psi)."""
    b0, a1, a0 = (p or Parameters()).transfer_function(axis)
    return ct.tf([b0], [1.0, a1, a0], inputs=f"S_{axis}", outputs=f"w_{axis}",
                 name=f"H_{axis}")


def subsystem(sys: ct.StateSpace, inp: str, out: str) -> ct.StateSpace:
    """The SISO channel `inp` -> `out` of a named MIMO system, reduced to its minimal form."""
    try:
        i = list(sys.input_labels).index(inp)
        o = list(sys.output_labels).index(out)
    except ValueError:
        raise ModelError(f"no channel {inp} -> {out}; inputs {sys.input_labels}, "
                         f"outputs {sys.output_labels}") from None
    return ct.minreal(sys[o, i], verbose=False)


def ranks(sys: ct.StateSpace) -> tuple[int, int]:
    """Ranks of the controllability and observability matrices (eq. 11.22-11.29)."""
    return (int(np.linalg.matrix_rank(ct.ctrb(sys.A, sys.B))),
            int(np.linalg.matrix_rank(ct.obsv(sys.A, sys.C))))


def frequency_response(sys: ct.LTI, omega: np.ndarray) -> np.ndarray:
    """Complex SISO response at `omega` [rad/s], on the unit circle for discrete systems.

    Evaluated directly, ``C (sI - A)^-1 B + D`` by batched solves for state-space models and
    polynomial ratios for transfer functions, without converting between the two (ss -> tf
    loses accuracy on this model's larger loops).
    """
    omega = np.asarray(omega, dtype=float)
    s = np.exp(1j * omega * sys.dt) if ct.isdtime(sys, strict=True) else 1j * omega
    if not sys.issiso():
        raise ModelError("frequency_response needs a SISO system")
    if isinstance(sys, ct.StateSpace):
        A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
        n = A.shape[0]
        if n == 0:
            return np.full(s.shape, D[0, 0], dtype=complex)
        flat = s.ravel()
        M = flat[:, None, None] * np.eye(n) - A
        X = np.linalg.solve(M, np.broadcast_to(B, (flat.size, n, 1)))
        H = (C @ X)[:, 0, 0] + D[0, 0]
        return H.reshape(s.shape)
    num, den = sys.num[0][0], sys.den[0][0]
    return np.polyval(num, s) / np.polyval(den, s)


@dataclass(frozen=True)
class Margins:
    """Unity-feedback stability margins of a SISO loop: gain margin [-] (the smallest
    factor > 1 that destabilises) at the phase crossover `w_pc` [rad/s], phase margin [deg]
    at the gain crossover `w_gc` [rad/s]. A conditionally stable loop also has a
    `lower_gain_margin` (the largest factor < 1 that destabilises, at `w_pc_lower`); 0 when
    no reduction of the gain destabilises."""

    gain_margin: float
    phase_margin: float
    w_pc: float
    w_gc: float
    lower_gain_margin: float = 0.0
    w_pc_lower: float = float("nan")


def margins(loop: ct.LTI, w_min: float = 1e-3, w_max: float | None = None,
            points: int = 20000) -> Margins:
    """Margins from a dense logarithmic frequency scan, crossings refined by root finding.

    Independent of ``control.stability_margins``, whose polynomial route is wrong on some
    loops of this model (notebook 13, "Margins (eq. 13.13-13.18): which loop did the report
    use?": on the 34-state closed loop its x and y margins are wrong); where several
    crossings exist, the smallest margin is returned. ``inf`` means no crossing in the
    scanned band.
    """
    from scipy.optimize import brentq

    if not loop.issiso():
        raise ModelError("margins needs a SISO loop; select a channel with `subsystem`")
    if w_max is None:
        w_max = np.pi / loop.dt if ct.isdtime(loop, strict=True) else 1e4
        w_max *= 0.999999
    w = np.geomspace(w_min, w_max, points)
    H = frequency_response(loop, w)
    if not np.all(np.isfinite(H)):
        raise ModelError("loop frequency response is not finite in the scanned band "
                         "(a pole on the axis inside it?)")
    mag = np.abs(H)

    def at(wk: float) -> complex:
        return complex(frequency_response(loop, np.array([wk]))[0])

    def logmag(wk: float) -> float:
        return float(np.log(abs(at(wk))))

    def imag(wk: float) -> float:
        return at(wk).imag

    pm, w_gc = np.inf, np.nan
    for k in np.flatnonzero(np.diff(np.sign(np.log(mag))) != 0):
        wk = brentq(logmag, w[k], w[k + 1], xtol=1e-12)
        phase = float(np.angle(at(wk), deg=True))
        margin = (phase + 180.0) % 360.0
        margin = margin - 360.0 if margin > 180.0 else margin
        if abs(margin) < abs(pm):
            pm, w_gc = margin, wk
    gm, w_pc = np.inf, np.nan
    gm_low, w_pc_low = 0.0, np.nan
    for k in np.flatnonzero(np.diff(np.sign(H.imag)) != 0):
        if H.real[k] >= 0 and H.real[k + 1] >= 0:
            continue  # crossing of the positive real axis: not a phase crossover
        wk = brentq(imag, w[k], w[k + 1], xtol=1e-12)
        re = at(wk).real
        if re >= 0:
            continue
        factor = 1.0 / abs(re)
        if factor >= 1.0 and factor < gm:
            gm, w_pc = factor, wk
        elif factor < 1.0 and factor > gm_low:
            gm_low, w_pc_low = factor, wk
    return Margins(float(gm), float(pm), float(w_pc), float(w_gc), float(gm_low),
                   float(w_pc_low))


def phase_at(sys: ct.LTI, omega: float) -> float:
    """Phase [deg] of a SISO system at `omega` [rad/s], unwrapped from low frequency."""
    w = np.geomspace(min(1e-3, omega / 10), omega, 2000)
    return float(np.degrees(np.unwrap(np.angle(frequency_response(sys, w))))[-1])
