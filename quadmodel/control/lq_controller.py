"""The ch. 11 LQ controller as a runtime object (`LQController`): observer, state feedback,
reference and integral gains, yaw scheduling (eq. 11.72) and the collective stick mapping.

numba is optional (the ``fast`` extra): with it a step runs the compiled `_lq_step_kernel`;
without it `LQController._step_numpy`, the same equations vectorised, which the tests hold
against the compiled kernel and a frozen term-by-term reference.
"""

from __future__ import annotations

import numpy as np

from quadmodel.errors import QuadmodelError
from quadmodel.control.frames import turn_xy, wrap_angle, wrap_scalar
from quadmodel.control.pid import PID_MEASUREMENTS, PID_REFERENCES, PID_STICKS
from quadmodel.control.signals import (check_finite_inputs, signal_array, step_inputs,
                                       velocity_reference)
from quadmodel.control import lq
from quadmodel.model import forces, linear
from quadmodel.model.parameters import Parameters, finite_number
from quadmodel.model.threads import split_rows

try:
    import numba
except ImportError:                       # the numpy step below is used instead
    numba = None

__all__ = ["LQ_MEASUREMENTS", "LQ_REFERENCES", "LQ_STICKS", "LQControllerError",
           "LQController"]

LQ_MEASUREMENTS = PID_MEASUREMENTS
LQ_REFERENCES = PID_REFERENCES
LQ_STICKS = PID_STICKS


class LQControllerError(QuadmodelError):
    """Designs, parameters or signals the LQ runtime controller cannot use."""




def _rowwise(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M @ v`` for each vehicle of the batch ``v`` ``(..., n)``. ``einsum`` without BLAS:
    each vehicle's result is the same bits whatever the batch size (``v @ M.T`` goes
    through BLAS, whose rounding depends on the batch shape)."""
    return np.einsum("ij,...j->...i", M, v)


class LQController:
    """The ch. 11 LQ controller as a runtime object: ``reset(y0)``, then ``step(y, r) -> u``.

    `y` = ``[x, y, z, phi, theta, psi]`` (Vicon, eq. 7.25, m and rad), `r` =
    ``[x_ref, y_ref, z_ref, psi_ref]``; returns ``[S_phi, S_theta, S_col, S_psi]`` in stick
    units, each saturated at ``+-limit`` (Table 1.1). Per sample ``k`` (the loop of
    `quadmodel.control.closedloop`, eq. 11.26, 11.57 with forward Euler, 11.70):

        u(k)       = -Ks x_hat(k) - Kr r(k) - Ki x_i(k) + Kff v_ref(k)
        x_hat(k+1) = Phi x_hat(k) + Gamma u_sat(k) + L (y(k) - H x_hat(k))
        x_i(k+1)   = x_i(k) + T (r(k) - y(k))        (x, y, z, psi only; ch. 11.5.1)

    ``Kff v_ref`` is the velocity feed-forward (not in the report, which references
    positions only): `v_ref` ``[vx, vy, vz]`` [m/s] (earth frame, default zero) is the
    velocity the reference moves with, and ``Kff`` = `lq.velocity_feedforward` for the
    horizontal `drag` [N s/m] the controller assumes (default 0, the report's model): the
    state feedback then acts on ``x_hat - x_ref`` with a reference state that moves as the
    reference does, tilted against that drag, plus the input that holds it. Without it a
    moving reference is tracked only through the position error, behind by the loop's lag
    and, under drag, by the tilt the error must command. With ``v_ref`` zero the sticks are
    those without it, bit for bit.

    ``u(k)`` uses the prediction ``x_hat(k)``, not ``y(k)``: the measurement enters through
    the observer update, exactly as in `closedloop.Loop.closed_loop` (which this reproduces at
    hover, tested against the nonlinear plant in ``tests/test_simulate.py``).

    Collective: the design's input is the downward body force ``F_z = F_rot + m g`` [N]
    (eq. 6.20-6.21); the vehicle takes the stick through eq. A.4 linearised at hover,
    ``F_z = -slope (S_col - S_hover)``, i.e. ``S_col = S_hover - F_z / slope``, with
    ``S_hover = forces.hover_stick(params)`` and ``slope = forces.thrust_slope(S_hover)``
    (< 0: more stick, less thrust, more downward force; the convention of `pid_lti`) times
    `thrust_gain`, the in-flight collective-to-thrust gain the controller assumes
    (`Parameters.thrust_gain`; default 1, the model's slope).

    What the observer receives as ``u``: the *saturated* command, i.e. what the plant got,
    with the collective mapped back to force, ``F_z = -slope (S_col_sat - S_hover)``. Feeding
    the unsaturated command would make the observer predict motion the vehicle cannot make
    while a stick is at its limit. Below the limits both are the same.

    Yaw (ch. 11.6), with ``yaw_scheduling=True``: the x-y columns of ``Ks``, ``Kr`` and
    ``Ki`` are rotated by ``C_z(psi)`` of the *measured* yaw (`lq.yaw_scheduled`, applied as
    `rotate_xy` on the vectors). The observer, a model linearised at ``psi = 0`` in which
    ``x_dot = v1``, runs in the same heading frame: its position estimate and the measured
    position are rotated into the heading frame for the update and the estimate rotated back
    (at fixed yaw the linearisation in that frame is exactly the ``psi = 0`` one). The report
    does not say what its observer did; without this, at ``psi != 0`` the estimated body
    velocities would be earth-frame velocities and the claim of ch. 11.7.2 (responses
    unchanged at ``psi = 1``) could not hold. ``yaw_scheduling=False`` uses the gains and
    the observer as designed at ``psi = 0``.
    Yaw wrapping: the measured yaw is unwrapped against the observer's estimate, and the yaw
    reference is taken within ``+-pi`` of the measured yaw, so the yaw error (in the
    integrator and in ``-Ks x_hat - Kr r``) is the wrapped ``psi_ref - psi``.

    There is no anti-windup (the report describes none). Deterministic; arguments are never
    modified; a leading batch shape ``(B, 6)`` / ``(B, 4)`` runs B independent vehicles
    (fixed at `reset`).

    Runtime: `step` runs `_lq_step_kernel` compiled with numba (a few microseconds per call
    for one vehicle), or `_step_numpy` without numba; both compute the equations above, the
    numpy step with the operations of the first implementation (bit for bit), the compiled
    one to rounding (tested), and each gives a vehicle the same bits whatever its batch. Inputs are checked for shape at every
    call and for finiteness through the result, before any state changes. Gains, limit and
    constants are read at construction: make a new controller to change them.
    """

    def __init__(self, params: Parameters | None = None, design=None, *,
                 limit: float = 100.0, yaw_scheduling: bool = True, drag: float = 0.0,
                 thrust_gain: float = 1.0):

        self.params = params or Parameters()
        if not isinstance(self.params, Parameters):
            raise LQControllerError(f"params must be a Parameters, got {type(params)!r}")
        self.design = design if design is not None else lq.design(self.params)
        disc = linear.discrete(self.params)
        self.Phi, self.Gamma, self.H = (np.asarray(M, dtype=float)
                                        for M in (disc.A, disc.B, disc.C))
        n, k = self.Gamma.shape
        m = self.H.shape[0]
        expected = {"Ks": (k, n), "Kr": (k, 4), "Ki": (k, m), "L": (n, m)}
        for name, shape in expected.items():
            M = np.asarray(getattr(self.design, name), dtype=float)
            if M.shape != shape or not np.all(np.isfinite(M)):
                raise LQControllerError(f"design.{name} must be a finite {shape} matrix, got "
                                        f"shape {M.shape}")
        self.Ks = np.asarray(self.design.Ks, dtype=float)
        self.Kr = np.asarray(self.design.Kr, dtype=float)
        # Integrators on the referenced outputs x, y, z, psi (closedloop "references").
        self._ref_rows = [linear.OUTPUT_NAMES.index(o) for o in ("x", "y", "z", "psi")]
        self.Ki = np.asarray(self.design.Ki, dtype=float)[:, self._ref_rows]
        self.L = np.asarray(self.design.L, dtype=float)
        try:
            self.Kff = lq.velocity_feedforward(self.params, self.design, drag)
        except lq.DesignError as exc:
            raise LQControllerError(str(exc)) from None
        if isinstance(limit, bool) or not np.isfinite(limit) or limit <= 0:
            raise LQControllerError(f"limit must be a finite number > 0, got {limit!r}")
        self.limit = float(limit)
        self.yaw_scheduling = bool(yaw_scheduling)
        self.T = float(self.params.T)
        self.s_hover = float(forces.hover_stick(self.params))
        thrust_gain = finite_number(thrust_gain, "thrust_gain", LQControllerError, positive=True)
        self.slope = float(forces.thrust_slope(self.s_hover, self.params)) * thrust_gain
        if not self.slope < 0:
            raise LQControllerError(f"thrust slope at hover must be negative, got {self.slope}")
        self._xhat: np.ndarray | None = None
        self._xi: np.ndarray | None = None
        self.last_unsaturated: np.ndarray | None = None
        # The compiled step's arguments (`_lq_step_kernel`).
        self._kernel_matrices = tuple(np.ascontiguousarray(M) for M in (
            self.Ks, self.Kr, self.Ki, self.Phi, self.Gamma, self.L, self.H, self.Kff))
        self._kernel_constants = np.array([self.T, self.limit, self.s_hover, self.slope,
                                           float(self.yaw_scheduling)])

    @property
    def batch_shape(self) -> tuple[int, ...] | None:
        return None if self._xhat is None else self._xhat.shape[:-1]

    @property
    def observer_state(self) -> np.ndarray:
        """Copy of the observer estimate ``x_hat`` ``(..., 15)`` (earth-frame positions)."""
        if self._xhat is None:
            raise LQControllerError("controller not engaged: call reset(y0) first")
        return self._xhat.copy()

    @property
    def integrators(self) -> np.ndarray:
        """Copy of the integrator states ``(..., 4)``: int of the x, y, z, psi errors [m s,
        rad s]."""
        if self._xi is None:
            raise LQControllerError("controller not engaged: call reset(y0) first")
        return self._xi.copy()

    def stick_from_force(self, F_z):
        """``S_col = S_hover - F_z / slope`` (unsaturated; `slope` < 0)."""
        return self.s_hover - np.asarray(F_z, dtype=float) / self.slope

    def force_from_stick(self, S_col):
        """``F_z = -slope (S_col - S_hover)``."""
        return -self.slope * (np.asarray(S_col, dtype=float) - self.s_hover)

    def reset(self, y0, r0=None) -> None:
        """Engage at measurement `y0` ``(..., 6)``: observer at the measured positions and
        angles with zero velocities and rates, integrators zero. `r0` (optional) is only
        checked to fit the batch."""
        y0 = signal_array(y0, "y0", 6, LQControllerError)
        if r0 is not None:
            r0 = signal_array(r0, "r0", 4, LQControllerError)
            try:
                np.broadcast_to(r0, y0.shape[:-1] + (4,))
            except ValueError:
                raise LQControllerError(f"r0 of shape {r0.shape} does not fit the batch "
                                        f"{y0.shape[:-1]}") from None
        xhat = np.zeros(y0.shape[:-1] + (self.Phi.shape[0],))
        xhat[..., :6] = y0
        self._xhat = xhat
        self._xi = np.zeros(y0.shape[:-1] + (4,))
        self.last_unsaturated = None

    def step(self, y, r, v_ref=None) -> np.ndarray:
        """Sticks ``[S_phi, S_theta, S_col, S_psi]`` for measurement `y`, reference `r` and
        the reference's velocity `v_ref` (earth frame [m/s], default none)."""
        xhat, xi = self._xhat, self._xi
        if xhat is None:
            raise LQControllerError("controller not engaged: call reset(y0) first")
        batch = xhat.shape[:-1]
        y, r = step_inputs(y, r, batch, LQControllerError)
        vff = velocity_reference(v_ref, batch, LQControllerError)
        if _lq_step_compiled is None:
            return self._step_numpy(xhat, xi, y, r, vff)
        n, k = self.Gamma.shape
        flat = (-1,)
        u, sticks = np.empty((2,) + batch + (k,))
        xhat_next, xi_next = np.empty(batch + (n,)), np.empty(batch + (4,))
        # Split over threads for a large batch (`quadmodel.model.threads`): same bits.
        finite = all(split_rows(
            _lq_step_compiled, xhat.size // n,
            np.ascontiguousarray(xhat).reshape(flat + (n,)),
            np.ascontiguousarray(xi).reshape(flat + (4,)),
            np.ascontiguousarray(y).reshape(flat + (6,)),
            np.ascontiguousarray(r).reshape(flat + (4,)), vff.reshape(flat + (3,)),
            self._kernel_matrices,
            self._kernel_constants, u.reshape(flat + (k,)), sticks.reshape(flat + (k,)),
            xhat_next.reshape(flat + (n,)), xi_next.reshape(flat + (4,))))
        if not finite:
            check_finite_inputs(y, r, LQControllerError)
        self._xhat, self._xi, self.last_unsaturated = xhat_next, xi_next, u
        return sticks

    def _step_numpy(self, xhat, xi, y, r, vff=None) -> np.ndarray:
        """`step` on numpy arrays (without numba): the equations above product by product,
        the rotations with one cos and sin of the yaw."""
        # Yaw: measurement continuous with the estimate, reference within +-pi of it.
        yc, rc = y.copy(), np.array(r)
        yc[..., 5] = xhat[..., 5] + wrap_angle(y[..., 5] - xhat[..., 5])
        rc[..., 3] = yc[..., 5] + wrap_angle(r[..., 3] - yc[..., 5])
        if self.yaw_scheduling:
            # Heading frame: x_hat, y, r, x_i rotated by C_z(psi) (eq. 11.72).
            c, s = np.cos(yc[..., 5]), np.sin(yc[..., 5])
            z, yr, rr, xir = (turn_xy(v, c, s) for v in (xhat, yc, rc, xi))
            vh = None if vff is None else turn_xy(vff, c, s)
        else:
            z, yr, rr, xir, vh = xhat, yc, rc, xi, vff
        u = -(_rowwise(self.Ks, z) + _rowwise(self.Kr, rr) + _rowwise(self.Ki, xir))
        if vh is not None:
            u = u + _rowwise(self.Kff, vh)
        sticks = u.copy()
        sticks[..., 2] = self.stick_from_force(u[..., 2])
        sticks = np.minimum(np.maximum(sticks, -self.limit), self.limit)
        # Observer with what the plant got: saturated sticks, collective back to force.
        u_obs = sticks.copy()
        u_obs[..., 2] = self.force_from_stick(sticks[..., 2])
        znext = (_rowwise(self.Phi, z) + _rowwise(self.Gamma, u_obs)
                 + _rowwise(self.L, yr - _rowwise(self.H, z)))
        xi_next = xi + self.T * (rc - yc.take(self._ref_rows, -1))  # forward Euler, earth
        # znext depends on every entry of y and (through u or x_i) of r.
        if not (np.isfinite(znext).all() and np.isfinite(xi_next).all()):
            check_finite_inputs(y, r, LQControllerError)
        if self.yaw_scheduling:
            znext = turn_xy(znext, c, -s)                 # back: C_z(-psi)
        self._xhat, self._xi, self.last_unsaturated = znext, xi_next, u
        return sticks


def _lq_step_kernel(xhat, xi, y, r, vff, matrices, constants, u, sticks, xhat_next, xi_next,
                    lo, hi):
    """`LQController.step` for ``B`` vehicles, one at a time (compiled with numba).

    Inputs ``(B, .)`` C-contiguous: estimate, integrators, measurement, reference, velocity
    feed-forward ``(B, 3)`` (earth frame); `matrices` ``(Ks, Kr, Ki, Phi, Gamma, L, H,
    Kff)``, `constants` ``[T, limit, S_hover, slope, yaw_scheduling]``. Fills `u`
    (unsaturated), `sticks`, `xhat_next`, `xi_next`; returns False, leaving the outputs
    undefined, if any input is non-finite. Vehicles ``lo..hi-1`` only (threads run disjoint
    ranges of one batch). Per vehicle the operations are those of `LQController._step_numpy` with each matrix-vector product a
    sum over the columns in order, so a vehicle's numbers do not depend on its batch.
    """
    Ks, Kr, Ki, Phi, Gamma, L, H, Kff = matrices
    T, limit, s_hover, slope = constants[0], constants[1], constants[2], constants[3]
    schedule = constants[4] != 0.0
    n = xhat.shape[1]
    k, m, nr = Gamma.shape[1], H.shape[0], r.shape[1]
    z, zn, uo = np.empty(n), np.empty(n), np.empty(k)
    rr, xr, yr, innov = np.empty(nr), np.empty(nr), np.empty(m), np.empty(m)
    for b in range(lo, hi):
        for j in range(m):
            if not np.isfinite(y[b, j]):
                return False
        for j in range(nr):
            if not np.isfinite(r[b, j]):
                return False
        # Yaw: measurement continuous with the estimate, reference within +-pi of it.
        psi = xhat[b, 5] + wrap_scalar(y[b, 5] - xhat[b, 5])
        psi_r = psi + wrap_scalar(r[b, 3] - psi)
        c, s = (np.cos(psi), np.sin(psi)) if schedule else (1.0, 0.0)
        # Heading frame: the xy pairs rotated by C_z(psi) (eq. 11.72).
        for j in range(n):
            z[j] = xhat[b, j]
        for j in range(nr):
            rr[j] = r[b, j]
            xr[j] = xi[b, j]
        for j in range(m):
            yr[j] = y[b, j]
        rr[3], yr[5] = psi_r, psi
        # The integrators, forward Euler in the earth frame (before rotating rr, yr).
        xi_next[b, 0] = xi[b, 0] + T * (rr[0] - yr[0])
        xi_next[b, 1] = xi[b, 1] + T * (rr[1] - yr[1])
        xi_next[b, 2] = xi[b, 2] + T * (rr[2] - yr[2])
        xi_next[b, 3] = xi[b, 3] + T * (rr[3] - yr[5])
        z[0], z[1] = c * xhat[b, 0] + s * xhat[b, 1], -s * xhat[b, 0] + c * xhat[b, 1]
        rr[0], rr[1] = c * r[b, 0] + s * r[b, 1], -s * r[b, 0] + c * r[b, 1]
        xr[0], xr[1] = c * xi[b, 0] + s * xi[b, 1], -s * xi[b, 0] + c * xi[b, 1]
        yr[0], yr[1] = c * y[b, 0] + s * y[b, 1], -s * y[b, 0] + c * y[b, 1]
        vh0, vh1 = c * vff[b, 0] + s * vff[b, 1], -s * vff[b, 0] + c * vff[b, 1]
        # u = -Ks z_hat - Kr r - Ki x_i; sticks with the collective mapped and saturated;
        # the observer's input is what the plant got.
        for i in range(k):
            a1 = 0.0
            for j in range(n):
                a1 += Ks[i, j] * z[j]
            a2 = 0.0
            a3 = 0.0
            for j in range(nr):
                a2 += Kr[i, j] * rr[j]
                a3 += Ki[i, j] * xr[j]
            # + Kff v_ref: exactly 0.0 without feed-forward, so the same bits as without.
            ui = -(a1 + a2 + a3) + (Kff[i, 0] * vh0 + Kff[i, 1] * vh1 + Kff[i, 2] * vff[b, 2])
            u[b, i] = ui
            si = s_hover - ui / slope if i == 2 else ui
            si = min(max(si, -limit), limit)
            sticks[b, i] = si
            uo[i] = -slope * (si - s_hover) if i == 2 else si
        # Observer Phi z_hat + Gamma u_obs + L (y - H z_hat), then back to the earth frame.
        for q in range(m):
            hz = 0.0
            for j in range(n):
                hz += H[q, j] * z[j]
            innov[q] = yr[q] - hz
        for i in range(n):
            a1 = 0.0
            for j in range(n):
                a1 += Phi[i, j] * z[j]
            a2 = 0.0
            for j in range(k):
                a2 += Gamma[i, j] * uo[j]
            a3 = 0.0
            for q in range(m):
                a3 += L[i, q] * innov[q]
            zn[i] = a1 + a2 + a3
        for i in range(2, n):
            xhat_next[b, i] = zn[i]
        xhat_next[b, 0] = c * zn[0] - s * zn[1]
        xhat_next[b, 1] = s * zn[0] + c * zn[1]
    return True


if numba is not None:
    # cache=True keeps the machine code between processes (the first call compiles).
    _lq_step_compiled = numba.njit(cache=True, nogil=True)(_lq_step_kernel)
else:
    _lq_step_compiled = None

