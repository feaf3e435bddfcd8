"""The nonlinear plant of ch. 3 and 5 as a fast, vectorised right-hand side.

State order is eq. 7.14 (``quadmodel.linear.STATE_NAMES``); every function accepts a single
state ``(15,)`` or a batch ``(..., 15)``. Inputs are ``[S_phi, S_theta, C, S_psi]`` where the
collective ``C`` is either the net body-z force ``F_z = F_rot + m g`` [N] (eq. 6.20-6.21, the
linear model's input) or the stick ``S_col`` through the thrust polynomial (eq. 3.26) with
the battery discharge of eq. 5.1.
"""

from __future__ import annotations

import numpy as np

from quadmodel import forces
from quadmodel.parameters import Parameters

N_STATES = 15
COLLECTIVES = ("F_z", "S_col")


class SimulationError(ValueError):
    """Inputs a simulation cannot use: wrong shapes, non-finite values, bad step sizes."""


def _check(x: np.ndarray, u: np.ndarray) -> None:
    if x.shape[-1] != N_STATES:
        raise SimulationError(f"state must have {N_STATES} entries (eq. 7.14) on its last "
                              f"axis, got shape {x.shape}")
    if u.shape[-1] != 4:
        raise SimulationError(f"input must be [S_phi, S_theta, collective, S_psi], got shape "
                              f"{u.shape}")


def rhs(x, u, p: Parameters | None = None, collective: str = "F_z", t=0.0,
        battery: bool = False) -> np.ndarray:
    """``dx/dt`` of the revised model (ch. 3.4) at state `x`, input `u`, time `t` [s].

    Kinematics ``p_dot = eC_b v`` (eq. 3.19) and ``Theta_dot = eH_b omega`` (eq. 3.9);
    ``v_dot = F_tot / m - omega x v`` (eq. 3.23) with ``F_tot = F_rot + bC_e g m + I_f v3``
    (eq. 3.25-3.27); each body rate follows its transfer function (eq. 7.18-7.20).
    With ``battery=True`` (stick collective only) the plant sees ``S_col - offset(t)``
    (eq. 5.1; see `quadmodel.forces.battery_offset` for the sign).
    """
    p = p or Parameters()
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    _check(x, u)
    phi, theta, psi = x[..., 3], x[..., 4], x[..., 5]
    v1, v2, v3 = x[..., 6], x[..., 7], x[..., 8]
    w1, w2, w3 = x[..., 9], x[..., 10], x[..., 11]
    wd1, wd2, wd3 = x[..., 12], x[..., 13], x[..., 14]
    cf, sf = np.cos(phi), np.sin(phi)
    ct_, st = np.cos(theta), np.sin(theta)
    cp, sp_ = np.cos(psi), np.sin(psi)

    dx = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (N_STATES,)))
    # eq. 3.6 times v (eC_b = bC_e^T of eq. 3.4, with the (2,1) element as derived).
    dx[..., 0] = ct_ * cp * v1 + (-cf * sp_ + sf * st * cp) * v2 + (sf * sp_ + cf * st * cp) * v3
    dx[..., 1] = ct_ * sp_ * v1 + (cf * cp + sf * st * sp_) * v2 + (-sf * cp + cf * st * sp_) * v3
    dx[..., 2] = -st * v1 + sf * ct_ * v2 + cf * ct_ * v3
    # eq. 3.9.
    tt = st / ct_
    dx[..., 3] = w1 + tt * sf * w2 + tt * cf * w3
    dx[..., 4] = cf * w2 - sf * w3
    dx[..., 5] = (sf * w2 + cf * w3) / ct_

    if collective == "F_z":
        rotor_z = u[..., 2] - p.m * p.g
    elif collective == "S_col":
        stick = u[..., 2] - forces.battery_offset(t, p) if battery else u[..., 2]
        rotor_z = -forces.thrust(stick, p)
    else:
        raise SimulationError(f"collective must be one of {COLLECTIVES}, got {collective!r}")
    # Gravity in the body frame is the third column of bC_e times m g (eq. 3.25).
    dx[..., 6] = -p.g * st - (w2 * v3 - w3 * v2)
    dx[..., 7] = p.g * sf * ct_ - (w3 * v1 - w1 * v3)
    dx[..., 8] = p.g * cf * ct_ + (rotor_z + p.If * v3) / p.m - (w1 * v2 - w2 * v1)

    dx[..., 9], dx[..., 10], dx[..., 11] = wd1, wd2, wd3
    dx[..., 12] = -p.a1_phi * wd1 - p.a0_phi * w1 + p.b0_phi * u[..., 0]
    dx[..., 13] = -p.a1_theta * wd2 - p.a0_theta * w2 + p.b0_theta * u[..., 1]
    dx[..., 14] = -p.a1_psi * wd3 - p.a0_psi * w3 + p.b0_psi * u[..., 3]
    return dx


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
    integrated with classical Runge-Kutta at step ``p.T / substeps``. Returns ``(N + 1, ...,
    15)`` states, the first being `x0`. Nothing passed in is modified.
    """
    p = p or Parameters()
    x = np.array(x0, dtype=float)
    u_samples = np.asarray(u_samples, dtype=float)
    _check(x, u_samples)
    if substeps < 1:
        raise SimulationError(f"substeps must be >= 1, got {substeps}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u_samples))):
        raise SimulationError("initial state and inputs must be finite")
    h = p.T / substeps
    out = np.empty((u_samples.shape[0] + 1,) + np.broadcast_shapes(x.shape, u_samples.shape[1:-1]
                                                                  + (N_STATES,)))
    out[0] = x
    t = t0
    for k, u in enumerate(u_samples):
        for _ in range(substeps):
            k1 = rhs(x, u, p, collective, t, battery)
            k2 = rhs(x + 0.5 * h * k1, u, p, collective, t + 0.5 * h, battery)
            k3 = rhs(x + 0.5 * h * k2, u, p, collective, t + 0.5 * h, battery)
            k4 = rhs(x + h * k3, u, p, collective, t + h, battery)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        out[k + 1] = x
    return out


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
