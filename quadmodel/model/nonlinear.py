"""The nonlinear plant of ch. 3 and 5 as a fast, vectorised right-hand side.

State order is eq. 7.14 (``quadmodel.model.linear.STATE_NAMES``); every function accepts a single
state ``(15,)`` or a batch ``(..., 15)``. Inputs are ``[S_phi, S_theta, C, S_psi]`` where the
collective ``C`` is either the net body-z force ``F_z = F_rot + m g`` [N] (eq. 6.20-6.21, the
linear model's input) or the stick ``S_col`` through the thrust polynomial (eq. 3.26) with
the battery discharge of eq. 5.1.

`rhs` is the model as documented and derived (tested against the SymPy equations of
`quadmodel.model.symbolic`); its equations are written once, in `derivative`, which `rhs`
evaluates on numpy arrays and the compiled loops on one run's scalars. `open_loop` and
`rk4_zoh` integrate it: classical RK4 over zero-order-hold sample periods, compiled with
numba into one loop per run (so a run costs microseconds per sample period and its numbers
do not depend on the rest of its batch). numba is optional (the ``fast`` extra): without it
the same RK4 runs on `rhs`, the reference the tests hold the compiled loop to.

`rk4_zoh_effects` is the same integrator with the plant additions of
`quadmodel.simulation.disturbances` (external earth-frame forces, horizontal drag, a
first-order motor lag on the collective): its own compiled loop (the lag), the same
`derivative` with its force and drag terms on, so the idealised plant's numbers are
untouched by them.

Threads: the compiled loops release the GIL, so `rk4_zoh` and `rk4_zoh_effects` split a
large batch into row ranges over a few threads (`quadmodel.model.threads`;
``QUADMODEL_THREADS=1`` for one). Each run's numbers depend on that run only, so they are
the same bits for any thread count.
"""

from __future__ import annotations

import numpy as np

from quadmodel.errors import QuadmodelError
from quadmodel.model import forces
from quadmodel.model.parameters import Parameters
from quadmodel.model.threads import split_rows

try:
    import numba
except ImportError:                       # the numpy integrator below is used instead
    numba = None

__all__ = ["N_STATES", "COLLECTIVES", "KERNEL_PARAMETERS", "SimulationError", "rhs",
           "derivative", "hover_input", "open_loop", "kernel_parameters", "rk4_zoh", "EFFECT_PARAMETERS",
           "rk4_zoh_effects", "vicon", "numerical_jacobians", "plant_thrust_coefficients"]

N_STATES = 15
COLLECTIVES = ("F_z", "S_col")
#: Parameters the compiled integrator reads, in the row order of `kernel_parameters`.
KERNEL_PARAMETERS = ("g", "m", "If", "c0", "c1", "c2", "c3", "d1", "d2", "d3",
                     "a1_phi", "a0_phi", "b0_phi", "a1_theta", "a0_theta", "b0_theta",
                     "a1_psi", "a0_psi", "b0_psi")
#: Parameters of the plant additions `rk4_zoh_effects` reads (rows of its ``E``).
EFFECT_PARAMETERS = ("drag_lin", "drag_quad", "motor_tau")


class SimulationError(QuadmodelError):
    """Inputs a simulation cannot use: wrong shapes, non-finite values, bad step sizes."""


def plant_thrust_coefficients(c0, c1, c2, c3, m, g, gain):
    """The eq. A.4 coefficients the plant flies with the in-flight collective-to-thrust
    gain `gain` (`Parameters.thrust_gain`): the thrust's deviation from the hover force
    ``m g`` scaled, ``m g + gain (thrust(S) - m g)``, so the hover stick stays where eq. A.4
    puts it and the slope about it is `gain` times the model's. Arguments broadcast."""
    return (gain * c0 + (1.0 - gain) * (m * g), gain * c1, gain * c2, gain * c3)


def _check(x: np.ndarray, u: np.ndarray) -> None:
    if x.shape[-1] != N_STATES:
        raise SimulationError(f"state must have {N_STATES} entries (eq. 7.14) on its last "
                              f"axis, got shape {x.shape}")
    if u.shape[-1] != 4:
        raise SimulationError(f"input must be [S_phi, S_theta, collective, S_psi], got shape "
                              f"{u.shape}")


def rhs(x, u, p: Parameters | None = None, collective: str = "F_z", t=0.0,
        battery: bool = False, force=None) -> np.ndarray:
    """``dx/dt`` of the revised model (ch. 3.4) at state `x`, input `u`, time `t` [s].

    Kinematics ``p_dot = eC_b v`` (eq. 3.19) and ``Theta_dot = eH_b omega`` (eq. 3.9);
    ``v_dot = F_tot / m - omega x v`` (eq. 3.23) with ``F_tot = F_rot + bC_e g m + I_f v3``
    (eq. 3.25-3.27); each body rate follows its transfer function (eq. 7.18-7.20).
    With ``battery=True`` (stick collective only) the plant sees ``S_col - offset(t)``
    (eq. 5.1; see `quadmodel.model.forces.battery_offset` for the sign).

    Plant additions (`quadmodel.simulation.disturbances`): `force` ``(..., 3)`` an external
    force in the earth frame [N], rotated into the body (``bC_e F``), and the drag of
    ``p.drag_lin``, ``p.drag_quad`` on the rotor-plane air speed ``(v1, v2)``:
    ``-(k_l + k_q sqrt(v1^2 + v2^2)) v_i`` [N] for ``i = 1, 2``; with a stick collective,
    ``p.thrust_gain`` scales the thrust about hover (`plant_thrust_coefficients`). With
    none of them (the default) the expressions are exactly those above.
    """
    p = p or Parameters()
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    _check(x, u)
    if collective not in COLLECTIVES:
        raise SimulationError(f"collective must be one of {COLLECTIVES}, got {collective!r}")
    gain = getattr(p, "thrust_gain", 1.0)
    thrust = ((p.c0, p.c1, p.c2, p.c3) if collective == "F_z" or np.all(gain == 1.0)
              else plant_thrust_coefficients(p.c0, p.c1, p.c2, p.c3, p.m, p.g, gain))
    kl, kq = getattr(p, "drag_lin", 0.0), getattr(p, "drag_quad", 0.0)
    effects = force is not None or bool(np.any(kl)) or bool(np.any(kq))
    F = np.zeros(3) if force is None else np.asarray(force, dtype=float)
    c = (p.g, p.m, p.If, *thrust, p.d1, p.d2, p.d3, p.a1_phi, p.a0_phi, p.b0_phi,
         p.a1_theta, p.a0_theta, p.b0_theta, p.a1_psi, p.a0_psi, p.b0_psi, kl, kq)
    k = derivative(tuple(x[..., i] for i in range(N_STATES)), u[..., 0], u[..., 1],
                   u[..., 2], u[..., 3], F[..., 0], F[..., 1], F[..., 2], t,
                   collective == "S_col", battery, effects, c)
    dx = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (N_STATES,)))
    for i in range(N_STATES):
        dx[..., i] = k[i]
    return dx


def derivative(xs, u0, u1, u2, u3, F1, F2, F3, tj, stick, battery, effects, c):
    """The plant's ``dx/dt`` (the equations of `rhs`, whose docstring states them) at state
    `xs` (15 values), inputs ``u0..u3``, earth-frame force ``F1..F3`` [N] and time `tj` [s]:
    `stick` selects the ``S_col`` collective (else ``F_z``), `battery` its eq. 5.1 offset,
    `effects` adds the force and the drag. `c` holds the plant's constants: the rows of
    `KERNEL_PARAMETERS` (eq. A.4's coefficients those the plant flies) and ``drag_lin``,
    ``drag_quad``. Written once for every path: `rhs` evaluates it on numpy arrays (a
    batch), the compiled loops on one run's scalars, term by term in the same order, so
    both round alike. Returns the 15 derivatives."""
    g, m, If, c0, c1, c2, c3, d1, d2, d3, a1f, a0f, b0f, a1t, a0t, b0t, a1p, a0p, b0p, kl, kq = c
    v1, v2, v3, w1, w2, w3 = xs[6], xs[7], xs[8], xs[9], xs[10], xs[11]
    cf, sf = np.cos(xs[3]), np.sin(xs[3])
    ct_, st = np.cos(xs[4]), np.sin(xs[4])
    cp, sp_ = np.cos(xs[5]), np.sin(xs[5])
    # eq. 3.6 times v (eC_b = bC_e^T of eq. 3.4, with the (2,1) element as derived).
    k0 = ct_ * cp * v1 + (-cf * sp_ + sf * st * cp) * v2 + (sf * sp_ + cf * st * cp) * v3
    k1 = ct_ * sp_ * v1 + (cf * cp + sf * st * sp_) * v2 + (-sf * cp + cf * st * sp_) * v3
    k2 = -st * v1 + sf * ct_ * v2 + cf * ct_ * v3
    # eq. 3.9.
    tt = st / ct_
    k3 = w1 + tt * sf * w2 + tt * cf * w3
    k4 = cf * w2 - sf * w3
    k5 = (sf * w2 + cf * w3) / ct_
    if stick:
        S = u2
        if battery:
            S = u2 - ((d3 * tj + d2) * tj + d1) * tj
        rotor_z = -(((c3 * S + c2) * S + c1) * S + c0)
    else:
        rotor_z = u2 - m * g
    # Gravity in the body frame is the third column of bC_e times m g (eq. 3.25).
    k6 = -g * st - (w2 * v3 - w3 * v2)
    k7 = g * sf * ct_ - (w3 * v1 - w1 * v3)
    k8 = g * cf * ct_ + (rotor_z + If * v3) / m - (w1 * v2 - w2 * v1)
    if effects:
        # bC_e F: the transpose of the eC_b rows above.
        fb1 = ct_ * cp * F1 + ct_ * sp_ * F2 - st * F3
        fb2 = (-cf * sp_ + sf * st * cp) * F1 + (cf * cp + sf * st * sp_) * F2 + sf * ct_ * F3
        fb3 = (sf * sp_ + cf * st * cp) * F1 + (-sf * cp + cf * st * sp_) * F2 + cf * ct_ * F3
        drag = kl + kq * np.sqrt(v1 * v1 + v2 * v2)
        k6 = k6 + (fb1 - drag * v1) / m
        k7 = k7 + (fb2 - drag * v2) / m
        k8 = k8 + fb3 / m
    k12 = -a1f * xs[12] - a0f * w1 + b0f * u0
    k13 = -a1t * xs[13] - a0t * w2 + b0t * u1
    k14 = -a1p * xs[14] - a0p * w3 + b0p * u3
    return (k0, k1, k2, k3, k4, k5, k6, k7, k8, xs[12], xs[13], xs[14], k12, k13, k14)


#: The compiled loops' name for `derivative` (rebound to its compiled form below).
_derivative = derivative


def hover_input(p: Parameters | None = None, collective: str = "F_z") -> np.ndarray:
    """The input that holds hover (eq. 6.3-6.5): zero rate sticks and ``F_z = 0`` or the
    hover stick of the thrust polynomial."""
    p = p or Parameters()
    c = 0.0 if collective == "F_z" else forces.hover_stick(p)
    return np.array([0.0, 0.0, c, 0.0])


def open_loop(x0, u_samples, p: Parameters | None = None, collective: str = "F_z",
              substeps: int = 10, t0: float = 0.0, battery: bool = False) -> np.ndarray:
    """States at the sample instants for inputs held over each sample period (ZOH).

    `u_samples` has shape ``(N, ..., 4)``: one input per sample period ``p.T``; the plant is
    integrated with classical Runge-Kutta at step ``h = p.T / substeps``, time running from
    `t0` [s] (it matters only with `battery`). Returns ``(N + 1, ..., 15)`` states, the first
    being `x0`. Nothing passed in is modified.

    The integrator is `rk4_zoh`: the RK4 of `rhs` compiled into one loop per run (numba),
    or the same RK4 evaluated with `rhs` on numpy arrays when numba is not installed. Both
    give the same numbers to round-off (tested; on x86-64 Linux they agree bit for bit).
    """
    p = p or Parameters()
    x = np.array(x0, dtype=float)
    u_samples = np.asarray(u_samples, dtype=float)
    _check(x, u_samples)
    if collective not in COLLECTIVES:
        raise SimulationError(f"collective must be one of {COLLECTIVES}, got {collective!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise SimulationError(f"substeps must be an int >= 1, got {substeps!r}")
    if u_samples.ndim < 2:
        raise SimulationError(f"u_samples must have shape (N, ..., 4), got {u_samples.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u_samples))):
        raise SimulationError("initial state and inputs must be finite")
    batch = np.broadcast_shapes(x.shape[:-1], u_samples.shape[1:-1])
    N = u_samples.shape[0]
    xb = np.ascontiguousarray(np.broadcast_to(x, batch + (N_STATES,)).reshape(-1, N_STATES))
    # Each sample's input broadcasts against the state as in `rhs`: align trailing axes.
    ub = u_samples.reshape((N,) + (1,) * (len(batch) + 2 - u_samples.ndim)
                           + u_samples.shape[1:])
    ub = np.ascontiguousarray(np.broadcast_to(ub, (N,) + batch + (4,)).reshape(N, -1, 4))
    P = kernel_parameters(p, batch)
    out = rk4_zoh(xb, ub, P, float(p.T) / substeps, int(substeps), float(t0),
                  collective == "S_col", bool(battery))
    return out.reshape((N + 1,) + batch + (N_STATES,))


def kernel_parameters(p, batch: tuple[int, ...] | int,
                      names: tuple[str, ...] = KERNEL_PARAMETERS) -> np.ndarray:
    """The plant constants of `KERNEL_PARAMETERS` (or `names`, e.g. `EFFECT_PARAMETERS`)
    as a contiguous ``(19, B)`` array for a batch of ``B = prod(batch)`` runs. `p` is a
    `Parameters` or an object with the same attributes, each a float or an array that
    broadcasts to `batch` (per-run values)."""
    shape = (batch,) if isinstance(batch, (int, np.integer)) else tuple(batch)
    B = int(np.prod(shape, dtype=np.int64))
    P = np.empty((len(names), B))
    for i, name in enumerate(names):
        value = np.asarray(getattr(p, name), dtype=float)
        try:
            P[i] = np.broadcast_to(value, shape).reshape(B)
        except ValueError:
            raise SimulationError(f"parameter {name!r} of shape {value.shape} does not fit "
                                  f"the batch {shape}") from None
    gain = np.asarray(getattr(p, "thrust_gain", 1.0), dtype=float)
    if names == KERNEL_PARAMETERS and np.any(gain != 1.0):
        # The compiled loop reads eq. A.4's coefficients: give it those the plant flies.
        row = {n: i for i, n in enumerate(names)}
        k = np.broadcast_to(gain, shape).reshape(B)
        c = [row[n] for n in ("c0", "c1", "c2", "c3")]
        P[c] = plant_thrust_coefficients(*P[c], P[row["m"]], P[row["g"]], k)
    return P


def rk4_zoh(x: np.ndarray, u: np.ndarray, P: np.ndarray, h: float, substeps: int,
            t0: float, stick: bool, battery: bool, out: np.ndarray | None = None
            ) -> np.ndarray:
    """Classical RK4 of `rhs` over ``N`` zero-order-hold sample periods, for ``B`` runs.

    `x` ``(B, 15)`` initial states, `u` ``(N, B, 4)`` inputs, `P` ``(19, B)`` from
    `kernel_parameters`, step `h` [s], `substeps` steps per sample, start time `t0` [s]
    (advanced by ``h`` per step, as the battery offset of eq. 5.1 reads it), `stick`: the
    collective is ``S_col`` (eq. A.4) rather than ``F_z``. Returns (or fills `out`) the
    ``(N + 1, B, 15)`` states at the sample instants. Arrays must be float64 and
    C-contiguous; no other checking is done (`open_loop` is the checked entry point).
    """
    N, B = u.shape[0], x.shape[0]
    if out is None:
        out = np.empty((N + 1, B, N_STATES))
    if _rk4_zoh_compiled is not None:
        split_rows(_rk4_zoh_compiled, B, x, u, P, h, substeps, t0, stick, battery, out)
    else:
        _rk4_zoh_numpy(x, u, P, h, substeps, t0, stick, battery, out)
    return out


class _KernelParameters:
    """`P` rows as the attributes `rhs` reads (``(B,)`` arrays)."""

    def __init__(self, P: np.ndarray):
        for name, row in zip(KERNEL_PARAMETERS, P):
            setattr(self, name, row)


def _rk4_zoh_numpy(x, u, P, h, substeps, t0, stick, battery, out) -> None:
    """`rk4_zoh` evaluated with `rhs` on the whole batch: the reference implementation."""
    p = _KernelParameters(P)
    collective = "S_col" if stick else "F_z"
    x = np.array(x, dtype=float)
    out[0] = x
    t = t0
    for k in range(u.shape[0]):
        uk = u[k]
        for _ in range(substeps):
            k1 = rhs(x, uk, p, collective, t, battery)
            k2 = rhs(x + 0.5 * h * k1, uk, p, collective, t + 0.5 * h, battery)
            k3 = rhs(x + 0.5 * h * k2, uk, p, collective, t + 0.5 * h, battery)
            k4 = rhs(x + h * k3, uk, p, collective, t + h, battery)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        out[k + 1] = x


def _rk4_zoh_kernel(x, u, P, h, substeps, t0, stick, battery, out, lo, hi):
    # One run at a time, the state and the stages in tuples (registers, not memory): each
    # RK4 stage is `derivative` on the run's scalars, in `rhs`'s order, so the rounding is
    # that of the numpy path. Each run's numbers depend on that run only, whatever the
    # batch (runs never mix). Rows lo..hi-1 only: threads run disjoint ranges of one batch.
    N = u.shape[0]
    for b in range(lo, hi):
        c = (P[0, b], P[1, b], P[2, b], P[3, b], P[4, b], P[5, b], P[6, b], P[7, b], P[8, b],
             P[9, b], P[10, b], P[11, b], P[12, b], P[13, b], P[14, b], P[15, b], P[16, b],
             P[17, b], P[18, b], 0.0, 0.0)
        s = (x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4], x[b, 5], x[b, 6], x[b, 7], x[b, 8],
             x[b, 9], x[b, 10], x[b, 11], x[b, 12], x[b, 13], x[b, 14])
        for i in range(15):
            out[0, b, i] = x[b, i]
        t = t0
        for n in range(N):
            u0, u1, u2, u3 = u[n, b, 0], u[n, b, 1], u[n, b, 2], u[n, b, 3]
            for _ in range(substeps):
                k1 = _derivative(s, u0, u1, u2, u3, 0.0, 0.0, 0.0, t, stick, battery, False, c)
                k2 = _derivative(_stage_point(s, 0.5 * h, k1), u0, u1, u2, u3, 0.0, 0.0, 0.0,
                                 t + 0.5 * h, stick, battery, False, c)
                k3 = _derivative(_stage_point(s, 0.5 * h, k2), u0, u1, u2, u3, 0.0, 0.0, 0.0,
                                 t + 0.5 * h, stick, battery, False, c)
                k4 = _derivative(_stage_point(s, h, k3), u0, u1, u2, u3, 0.0, 0.0, 0.0, t + h,
                                 stick, battery, False, c)
                s = _rk4_update(s, h / 6.0, k1, k2, k3, k4)
                t += h
            for i in range(15):
                out[n + 1, b, i] = s[i]


# error_model="numpy": a division by zero gives inf/nan (caught by the callers' finiteness
# checks) instead of a per-division branch; nogil lets thread-based executors run chunks in
# parallel; cache=True keeps the machine code between processes (the first call compiles).
_rk4_zoh_compiled = (numba.njit(cache=True, nogil=True, error_model="numpy")(_rk4_zoh_kernel)
                     if numba is not None else None)


def rk4_zoh_effects(x: np.ndarray, u: np.ndarray, f: np.ndarray, P: np.ndarray,
                    E: np.ndarray, lag: np.ndarray, h: float, substeps: int, t0: float,
                    stick: bool, battery: bool, out: np.ndarray | None = None) -> np.ndarray:
    """`rk4_zoh` with the plant additions of `quadmodel.simulation.disturbances`.

    `f` ``(N, B, 3)``: external earth-frame force [N] held over each sample period (see
    `rhs`); `E` ``(3, B)``: `EFFECT_PARAMETERS` from ``kernel_parameters(p, B,
    EFFECT_PARAMETERS)``; `lag` ``(B,)``: the motor's collective at `t0`, updated in place.
    With ``motor_tau = tau_m > 0`` the collective the rotors produce follows the held
    command ``c`` as ``c + (lag - c) exp(-s / tau_m)`` at ``s`` seconds into the period
    (the exact first-order lag of a held input, so no extra state is integrated); with
    ``tau_m = 0`` it is ``c`` and `lag` is set to it. The other arguments are `rk4_zoh`'s.
    """
    N, B = u.shape[0], x.shape[0]
    if out is None:
        out = np.empty((N + 1, B, N_STATES))
    if _rk4_effects_compiled is not None:
        split_rows(_rk4_effects_compiled, B, x, u, f, P, E, lag, h, substeps, t0, stick,
                   battery, out)
    else:
        _rk4_effects_numpy(x, u, f, P, E, lag, h, substeps, t0, stick, battery, out)
    return out


def _lagged(c, lag, inv_tau, s):
    """The motor's collective ``s`` seconds into a period (see `rk4_zoh_effects`)."""
    return np.where(inv_tau > 0, c + (lag - c) * np.exp(-s * inv_tau), c)


def _rk4_effects_numpy(x, u, f, P, E, lag, h, substeps, t0, stick, battery, out) -> None:
    """`rk4_zoh_effects` evaluated with `rhs` on the whole batch: the reference."""
    p = _KernelParameters(P)
    p.drag_lin, p.drag_quad = E[0], E[1]
    inv_tau = np.where(E[2] > 0, 1.0 / np.where(E[2] > 0, E[2], 1.0), 0.0)
    collective = "S_col" if stick else "F_z"
    x = np.array(x, dtype=float)
    out[0] = x
    t = t0
    for k in range(u.shape[0]):
        fk = f[k]
        stages = []
        for i in range(substeps):
            row = []
            for c in (0.0, 0.5, 0.5, 1.0):
                uc = np.array(u[k])
                uc[:, 2] = _lagged(u[k, :, 2], lag, inv_tau, (i + c) * h)
                row.append(uc)
            stages.append(row)
        for i in range(substeps):
            u1, u2, u3, u4 = stages[i]
            k1 = rhs(x, u1, p, collective, t, battery, fk)
            k2 = rhs(x + 0.5 * h * k1, u2, p, collective, t + 0.5 * h, battery, fk)
            k3 = rhs(x + 0.5 * h * k2, u3, p, collective, t + 0.5 * h, battery, fk)
            k4 = rhs(x + h * k3, u4, p, collective, t + h, battery, fk)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        lag[:] = _lagged(u[k, :, 2], lag, inv_tau, substeps * h)
        out[k + 1] = x


def _stage_point(s, a, k):
    """``s + a k`` for 15-tuples (the RK4 stage points)."""
    return (s[0] + a * k[0], s[1] + a * k[1], s[2] + a * k[2], s[3] + a * k[3],
            s[4] + a * k[4], s[5] + a * k[5], s[6] + a * k[6], s[7] + a * k[7],
            s[8] + a * k[8], s[9] + a * k[9], s[10] + a * k[10], s[11] + a * k[11],
            s[12] + a * k[12], s[13] + a * k[13], s[14] + a * k[14])


def _rk4_update(s, a, k1, k2, k3, k4):
    """``s + a (k1 + 2 k2 + 2 k3 + k4)`` for 15-tuples, in the numpy RK4's order."""
    return (s[0] + a * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            s[1] + a * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
            s[2] + a * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
            s[3] + a * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3]),
            s[4] + a * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4]),
            s[5] + a * (k1[5] + 2 * k2[5] + 2 * k3[5] + k4[5]),
            s[6] + a * (k1[6] + 2 * k2[6] + 2 * k3[6] + k4[6]),
            s[7] + a * (k1[7] + 2 * k2[7] + 2 * k3[7] + k4[7]),
            s[8] + a * (k1[8] + 2 * k2[8] + 2 * k3[8] + k4[8]),
            s[9] + a * (k1[9] + 2 * k2[9] + 2 * k3[9] + k4[9]),
            s[10] + a * (k1[10] + 2 * k2[10] + 2 * k3[10] + k4[10]),
            s[11] + a * (k1[11] + 2 * k2[11] + 2 * k3[11] + k4[11]),
            s[12] + a * (k1[12] + 2 * k2[12] + 2 * k3[12] + k4[12]),
            s[13] + a * (k1[13] + 2 * k2[13] + 2 * k3[13] + k4[13]),
            s[14] + a * (k1[14] + 2 * k2[14] + 2 * k3[14] + k4[14]))


if numba is not None:
    # The helpers compiled: both loops call them as compiled functions (inlined).
    _derivative, _stage_point, _rk4_update = (
        numba.njit(cache=True, inline="always", error_model="numpy")(fn)
        for fn in (derivative, _stage_point, _rk4_update))


def _rk4_effects_kernel(x, u, f, P, E, lag, h, substeps, t0, stick, battery, out, lo, hi):
    # `_rk4_zoh_kernel` with `derivative`'s force and drag terms and the lagged collective,
    # in `_rk4_effects_numpy`'s order (so both give the same rounding); the lag's exp
    # factors depend only on (substep, stage, tau), so they are computed once per distinct
    # tau, not per step.
    # Rows lo..hi-1 only (see `_rk4_zoh_kernel`).
    N = u.shape[0]
    cs = np.array([0.0, 0.5, 0.5, 1.0])
    decay = np.ones((substeps, 4))
    decay_end = 1.0
    decay_of = 0.0                        # the inv_tau `decay` holds (0: none yet)
    for b in range(lo, hi):
        c = (P[0, b], P[1, b], P[2, b], P[3, b], P[4, b], P[5, b], P[6, b], P[7, b], P[8, b],
             P[9, b], P[10, b], P[11, b], P[12, b], P[13, b], P[14, b], P[15, b], P[16, b],
             P[17, b], P[18, b], E[0, b], E[1, b])
        inv_tau = 1.0 / E[2, b] if E[2, b] > 0 else 0.0
        if inv_tau > 0 and inv_tau != decay_of:
            for ii in range(substeps):
                for j in range(4):
                    decay[ii, j] = np.exp(-((ii + cs[j]) * h) * inv_tau)
            decay_end = np.exp(-(substeps * h) * inv_tau)
            decay_of = inv_tau
        s = (x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4], x[b, 5], x[b, 6], x[b, 7], x[b, 8],
             x[b, 9], x[b, 10], x[b, 11], x[b, 12], x[b, 13], x[b, 14])
        for i in range(15):
            out[0, b, i] = x[b, i]
        t = t0
        for n in range(N):
            u0, u1, ucmd, u3 = u[n, b, 0], u[n, b, 1], u[n, b, 2], u[n, b, 3]
            F1, F2, F3 = f[n, b, 0], f[n, b, 1], f[n, b, 2]
            held = lag[b]
            for ii in range(substeps):
                if inv_tau > 0:
                    ua = ucmd + (held - ucmd) * decay[ii, 0]
                    ub = ucmd + (held - ucmd) * decay[ii, 1]
                    uc = ucmd + (held - ucmd) * decay[ii, 2]
                    ud = ucmd + (held - ucmd) * decay[ii, 3]
                else:
                    ua = ub = uc = ud = ucmd
                k1 = _derivative(s, u0, u1, ua, u3, F1, F2, F3, t, stick, battery, True, c)
                k2 = _derivative(_stage_point(s, 0.5 * h, k1), u0, u1, ub, u3, F1, F2, F3,
                                 t + 0.5 * h, stick, battery, True, c)
                k3 = _derivative(_stage_point(s, 0.5 * h, k2), u0, u1, uc, u3, F1, F2, F3,
                                 t + 0.5 * h, stick, battery, True, c)
                k4 = _derivative(_stage_point(s, h, k3), u0, u1, ud, u3, F1, F2, F3, t + h,
                                 stick, battery, True, c)
                s = _rk4_update(s, h / 6.0, k1, k2, k3, k4)
                t += h
            if inv_tau > 0:
                lag[b] = ucmd + (held - ucmd) * decay_end
            else:
                lag[b] = ucmd
            for i in range(15):
                out[n + 1, b, i] = s[i]


_rk4_effects_compiled = (numba.njit(cache=True, nogil=True, error_model="numpy")(
    _rk4_effects_kernel) if numba is not None else None)


def vicon(x, rng: np.random.Generator, p: Parameters | None = None) -> np.ndarray:
    """Vicon measurement of positions and Euler angles ``(..., 6)`` with the Gaussian noise
    of ch. 5.2 (mean 0, variance ``p.vicon_variance``), drawn from the given generator."""
    p = p or Parameters()
    x = np.asarray(x, dtype=float)
    y = x[..., :6].copy()
    return y + rng.normal(0.0, np.sqrt(p.vicon_variance), size=y.shape)


def numerical_jacobians(p: Parameters | None = None, eps: float = 1e-6
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference ``df/dx, df/du`` of `rhs` at hover with ``F_z`` collective."""
    p = p or Parameters()
    x0 = np.zeros(N_STATES)
    u0 = hover_input(p)
    A = np.empty((N_STATES, N_STATES))
    B = np.empty((N_STATES, 4))
    for j in range(N_STATES):
        d = np.zeros(N_STATES)
        d[j] = eps
        A[:, j] = (rhs(x0 + d, u0, p) - rhs(x0 - d, u0, p)) / (2 * eps)
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        B[:, j] = (rhs(x0, u0 + d, p) - rhs(x0, u0 - d, p)) / (2 * eps)
    return A, B
