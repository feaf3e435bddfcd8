"""Chapter 10: the PID cascade — the gains of Table 10.1, the runtime controller, its linearised analysis.

`pid_table`, `PIDStateVector`, `PIDController` (runtime), `pid_lti`, `pid_closed_loop`,
`pid_broken_loop`, `pid_loop_margins` (linearised, python-control).

The gains of Table 10.1, the velocity subtraction ``K`` and the filter cut-off are the
``pid_*`` fields of `quadmodel.model.parameters.Parameters` (so ``--set pid_kp_x=0.3``
reaches everything), and the sample time is ``Parameters.T``: every function here takes one
`Parameters`. Non-zero Ki on roll, pitch or velocity z, and any Kd, have no field: Table
10.1 has 0 there and the report gives no structure for them (Fig. 10.4 shows only the
generic PID block). Units: position gains in (m/s)/m and (m/s)/(m s); the horizontal
"velocity" output is an angle reference in rad per m/s (eq. 10.2); attitude gains in stick
units per rad; velocity z in stick units per m/s; yaw in stick units per rad (and per rad s).

The cascade is Fig. 10.1 / eq. 10.1-10.3 with the gains of Table 10.1:

* position PI per axis in the earth frame, ``v_ref = Kp (r - p) + Ki int (r - p)``;
* the horizontal velocity references rotated into the body frame with the yaw rotation
  ``C_z(psi)`` (eq. 3.3 = eq. 11.72; ch. 10.1: "via a direct cosine matrix transformed into
  the body frame");
* the velocity P controller of eq. 10.2, ``angle_ref = +-(v_ref - K v)``, then the attitude P
  controller of eq. 10.1, ``S = k (angle_ref - angle)``;
* z: position PI -> vertical velocity reference -> velocity P (Table 10.1 "velocity Z")
  -> collective stick around the hover stick;
* yaw: PI on the wrapped yaw error -> ``S_psi``.

Signs, from the model's conventions (ch. 2.1, Table 1.1, ch. 7):

* pitch: eq. 7.8 ``v1_dot = -g theta``, so positive pitch accelerates towards -x. To move
  towards +x the pitch reference must be negative: ``theta_ref = -(v1_ref - K v1)``.
  A vehicle at +x of its reference gets ``v1_ref < 0``, ``theta_ref > 0``, ``S_theta > 0``.
* roll: eq. 7.9 ``v2_dot = +g phi``: ``phi_ref = +(v2_ref - K v2)``; a vehicle at +y of its
  reference gets ``S_phi < 0``.
* attitude: eq. 4.4-4.6 have positive DC gains ``b0/a0`` from stick to body rate, and at
  hover ``Theta_dot = omega`` (eq. 3.9), so ``S = +k (angle_ref - angle)``.
* z points down (ch. 2.1) and 100 is minimum collective (Table 1.1): the thrust slope
  (`forces.thrust_slope`) is negative, so a larger ``S_col`` is less thrust, i.e. a larger
  downward body force ``F_z`` (eq. 6.20-6.21). A vehicle below its reference (``z > z_ref``)
  gets ``v3_ref < 0`` (climb) and ``S_col = S_hover + k_vz (v3_ref - v3) < S_hover``: more
  thrust.
* yaw: positive ``S_psi`` gives a positive yaw rate, so ``S_psi = Kp e + Ki int e`` with
  ``e = wrap(psi_ref - psi)``.

Eq. 10.1-10.3 are printed with all angles zero and pair the roll angle with the x reference
"for simplicity"; with the model's axes x is driven by pitch and y by roll, as above.

numba is optional (the ``fast`` extra): with it a step runs the compiled `_pid_step_kernel`;
without it `PIDController._step_numpy` with `PIDStateVector`, which the tests hold against
the compiled kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
from scipy import signal

from quadmodel.errors import QuadmodelError
from quadmodel.control.frames import plane, wrap_angle, wrap_scalar
from quadmodel.control.signals import (check_finite_inputs, signal_array, step_inputs,
                                       velocity_reference)
from quadmodel.model import forces, linear
from quadmodel.model.parameters import Parameters, finite_number, parameters_or_default

try:
    import numba
except ImportError:                       # the numpy step below is used instead
    numba = None

__all__ = ["PID_MEASUREMENTS", "PID_REFERENCES", "PID_STICKS", "PID_STATE_VECTOR",
           "PIDError", "STICK_LIMIT", "pid_table", "pid_butterworth", "PIDStateVector",
           "PIDController", "pid_feedforward",
           "pid_velocity_filter", "pid_lti", "pid_closed_loop", "pid_broken_loop",
           "PIDLoopMargins", "pid_loop_margins"]

PID_MEASUREMENTS = ("x", "y", "z", "phi", "theta", "psi")          # Vicon, eq. 7.25
PID_REFERENCES = ("x_ref", "y_ref", "z_ref", "psi_ref")
PID_STICKS = ("S_phi", "S_theta", "S_col", "S_psi")                 # Table 1.1 units
#: The 12-element output of the state-vector block (ch. 10.2), in the order of eq. 7.14.
PID_STATE_VECTOR = ("x", "y", "z", "phi", "theta", "psi", "v1", "v2", "v3",
                    "w_phi", "w_theta", "w_psi")


class PIDError(QuadmodelError):
    """Gains, parameters or signals the PID controller cannot use."""


# --- gains -------------------------------------------------------------------------------

#: Stick limit of Table 1.1 [stick units]: every command is saturated at +-100.
STICK_LIMIT = 100.0

_TABLE_10_1 = (("Position control", "Position X", "x"),
               ("Position control", "Position Y", "y"),
               ("Position control", "Position Z", "z"),
               ("Attitude/velocity control", "Roll", "phi"),
               ("Attitude/velocity control", "Pitch", "theta"),
               ("Attitude/velocity control", "velocity Z", "vz"),
               ("Yaw control", "Yaw", "psi"))


def _params(params) -> Parameters:
    return parameters_or_default(params, "params", PIDError,
                                 hint=" (the PID gains are its pid_* fields, e.g. "
                                      "Parameters().replace(pid_kp_x=0.3))")


def pid_table(params: Parameters | None = None) -> list[dict[str, object]]:
    """Rows of Table 10.1 (Simulink block, variable, Kp, Ki, Kd) from the ``pid_*`` gains of
    `params`; the entries with no term in the cascade (`parameters.PID_ZERO_TERMS`) are 0."""
    p = _params(params)
    return [{"block": b, "variable": v, "Kp": getattr(p, f"pid_kp_{s}"),
             "Ki": getattr(p, f"pid_ki_{s}") if s in ("x", "y", "z", "psi") else 0.0,
             "Kd": 0.0} for b, v, s in _TABLE_10_1]


def pid_butterworth(params: Parameters | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of the second-order Butterworth low-pass of the state-vector block.

    ``scipy.signal.butter(2, pid_cutoff_hz, fs=1 / T)`` (`Parameters` keeps the cut-off below
    the Nyquist frequency), by default ``butter(2, 25, fs=100)``: the bilinear transform with
    the cut-off pre-warped, which is what a digital Butterworth design (MATLAB ``butter``,
    Simulink's digital filter blocks) gives. At 100 Hz the 25-Hz cut-off is half the Nyquist
    frequency: a continuous filter discretised any other way would have its -3 dB point
    moved (frequency warping, aliasing with impulse invariance); the bilinear design puts
    -3 dB exactly at 25 Hz and both zeros at z = -1, i.e. full rejection at the 50-Hz
    Nyquist frequency. The result has ``a = [1, 0, 0.1716]``, poles at ``+-0.414 j``.
    """
    p = _params(params)
    b, a = signal.butter(2, p.pid_cutoff_hz, fs=1.0 / p.T)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


# --- state-vector block (Fig. 10.3) ------------------------------------------------------

class PIDStateVector:
    """The state-vector block of Fig. 10.3: the 12-element vector of ch. 10.2 from Vicon.

    Positions and Euler angles pass through; the earth-frame velocity and the Euler rates
    are backward differences ``(y[k] - y[k-1]) / T`` (angle differences wrapped to +-pi,
    so a yaw crossing +-pi gives no spike), each filtered by the second-order Butterworth
    low-pass of `pid_butterworth` (direct form II transposed). Then
    ``b_v = bC_e(Theta) e_v`` (= ``eC_b^T e_v``, eq. 3.4-3.6) and
    ``b_omega = bH_e(Theta) Theta_dot`` (eq. 3.7), with the measured angles of the
    same sample. Filtering the earth-frame derivatives before rotating is a choice: the
    report's figure is not in the text; at hover both orders give the same linear model.
    A leading batch shape is allowed.
    """

    def __init__(self, params: Parameters | None = None):
        self.params = _params(params)
        self.T = float(self.params.T)
        self._b, self._a = pid_butterworth(self.params)
        self._prev: np.ndarray | None = None
        self._z: np.ndarray | None = None

    @property
    def batch_shape(self) -> tuple[int, ...] | None:
        return None if self._prev is None else self._prev.shape[:-1]

    def reset(self, y0) -> None:
        """Start from measurement `y0` ``(..., 6)`` as if it had been constant: derivative
        and filter outputs are zero at the first `step` with the same measurement."""
        y0 = signal_array(y0, "y0", 6, PIDError)
        self._prev = y0
        self._z = np.zeros((2,) + y0.shape)

    def step(self, y) -> np.ndarray:
        """The 12-vector (order `PID_STATE_VECTOR`) for measurement `y` ``(..., 6)``."""
        if self._prev is None:
            raise PIDError("call reset(y0) before step()")
        y = signal_array(y, "y", 6, PIDError)
        if y.shape != self._prev.shape:
            raise PIDError(f"y must have shape {self._prev.shape} (as at reset), "
                           f"got {y.shape}")
        state, z, _, _ = self._advance(y)
        self._commit(y, z)
        return state

    def _advance(self, y: np.ndarray):
        """``(state, z, cos, sin)`` for a measurement `y` of the batch's shape: the 12-vector,
        the filter state after this sample and cos, sin of the measured ``phi, theta, psi``.
        Nothing is stored (`_commit` does), so a caller can check its own result first."""
        d = y - self._prev
        d[..., 3:] = wrap_angle(d[..., 3:])
        d /= self.T
        b, a, z = self._b, self._a, self._z
        out = b[0] * d + z[0]
        z_new = np.empty_like(z)
        z_new[0] = b[1] * d - a[1] * out + z[1]
        z_new[1] = b[2] * d - a[2] * out
        # b_v = C_x(phi) C_y(theta) C_z(psi) e_v (eq. 3.4) and b_omega = bH_e Theta_dot
        # (eq. 3.7) = C_x(phi) [w0 - st w2, w1, ct w2], as plane rotations: the same vectors
        # as the matrices of `body_from_earth` / `body_rates_matrix` (to rounding), without
        # building a 3x3 matrix per vehicle.
        cos, sin = np.cos(y[..., 3:]), np.sin(y[..., 3:])
        cf, ct_, cp = cos[..., 0], cos[..., 1], cos[..., 2]
        sf, st, sp_ = sin[..., 0], sin[..., 1], sin[..., 2]
        q0, q1 = plane(out[..., 0], out[..., 1], cp, sp_)          # C_z(psi), eq. 3.3
        p2, p0 = plane(out[..., 2], q0, ct_, st)                   # C_y(theta), eq. 3.2
        state = np.empty(y.shape[:-1] + (12,))
        state[..., :6] = y
        state[..., 6] = p0
        state[..., 7], state[..., 8] = plane(q1, p2, cf, sf)       # C_x(phi), eq. 3.1
        w2 = out[..., 5]
        state[..., 9] = out[..., 3] - st * w2
        state[..., 10], state[..., 11] = plane(out[..., 4], ct_ * w2, cf, sf)
        return state, z_new, cos, sin

    def _commit(self, y: np.ndarray, z: np.ndarray) -> None:
        self._prev = np.array(y, dtype=float)      # a copy: the caller may reuse its array
        self._z = z


# --- runtime controller ------------------------------------------------------------------

class PIDController:
    """The ch. 10 PID cascade as a runtime object: ``reset(y0)``, then ``step(y, r) -> u``.

    `y` = ``[x, y, z, phi, theta, psi]`` (Vicon, eq. 7.25, m and rad), `r` =
    ``[x_ref, y_ref, z_ref, psi_ref]``; returns ``[S_phi, S_theta, S_col, S_psi]`` in stick
    units, each saturated at ``+-limit`` (Table 1.1). Gains are the ``pid_*`` fields of
    `params` (Table 10.1), the sample time ``params.T``. Integrators are forward Euler
    (``i[k+1] = i[k] + T e[k]``, the output uses ``i[k]``), reset to zero by `reset` as the
    "auto" reset of Fig. 10.4 does on engaging. There is no anti-windup (the report
    describes none). Deterministic; arguments are never modified; a leading batch shape
    ``(B, 6)`` / ``(B, 4)`` runs B independent vehicles (fixed at `reset`).

    Velocity feed-forward (not in the report): `step`'s optional `v_ref` ``[vx, vy, vz]``
    [m/s] (earth frame) is the velocity the reference moves with. It is added to the
    position PI's output, the velocity reference of eq. 10.3, times `pid_feedforward`'s
    gains for the horizontal `drag` [N s/m] the controller assumes (default 0): the
    velocity reference that holds that velocity with zero position error. With ``v_ref``
    zero the sticks are those without it, bit for bit. `thrust_gain` (default 1, the
    model) is the in-flight collective-to-thrust gain the controller assumes
    (`Parameters.thrust_gain`): the collective's ``kp_vz`` is divided by it, so the z loop
    commands the designed force per m/s.

    Runtime: `step` runs `_pid_step_kernel` compiled with numba, or `_step_numpy` (with
    `PIDStateVector`) without numba; the two agree to rounding (tested) and each gives a
    vehicle the same bits whatever its batch. Inputs are checked for shape at every call and
    for finiteness through the result, before any state changes. The gains are read at
    construction.
    """

    def __init__(self, params: Parameters | None = None, *, limit: float = STICK_LIMIT,
                 drag: float = 0.0, thrust_gain: float = 1.0):
        self.params = p = _params(params)
        self.T = float(p.T)
        self.limit = finite_number(limit, "limit", PIDError, positive=True)
        self._sv = PIDStateVector(p)
        # Per-channel gains of the x, y, z position PI and the yaw PI, in the order of r.
        self._kp = np.array([p.pid_kp_x, p.pid_kp_y, p.pid_kp_z, p.pid_kp_psi])
        self._ki = np.array([p.pid_ki_x, p.pid_ki_y, p.pid_ki_z, p.pid_ki_psi])
        self._ref_cols = [PID_MEASUREMENTS.index(n) for n in ("x", "y", "z", "psi")]
        self._feedforward = pid_feedforward(p, drag)
        self._kp_vz = p.pid_kp_vz / finite_number(thrust_gain, "thrust_gain", PIDError,
                                                  positive=True)
        # The compiled step's gains (`_pid_step_kernel`).
        self._kernel_gains = np.concatenate([self._kp, self._ki, [
            p.pid_K, p.pid_kp_phi, p.pid_kp_theta, self._kp_vz, self.T, self.limit],
            self._feedforward])
        self._i: np.ndarray | None = None
        self._u_hover: np.ndarray | None = None
        self.last_state: np.ndarray | None = None

    @property
    def integrators(self) -> np.ndarray:
        """Copy of the integrator states ``(..., 4)``: int of the x, y, z, psi errors."""
        if self._i is None:
            raise PIDError("controller not engaged: call reset(y0) first")
        return self._i.copy()

    def reset(self, y0, u_hover=None) -> None:
        """Engage at measurement `y0`: integrators zero, filters at rest at `y0`.

        `u_hover` is the collective stick the z loop works around (default
        ``forces.hover_stick(params)``); scalar or one per vehicle.
        """
        y0 = signal_array(y0, "y0", 6, PIDError)
        if u_hover is None:
            u_hover = forces.hover_stick(self.params)
        try:
            u_hover = np.array(u_hover, dtype=float)
        except (TypeError, ValueError):
            raise PIDError(f"u_hover must be numeric, got {u_hover!r}") from None
        if not np.all(np.isfinite(u_hover)):
            raise PIDError(f"u_hover must be finite, got {u_hover}")
        if np.any(np.abs(u_hover) > self.limit):
            raise PIDError(f"u_hover must be within +-{self.limit}, got {u_hover}")
        try:
            self._u_hover = np.broadcast_to(u_hover, y0.shape[:-1]).copy()
        except ValueError:
            raise PIDError(f"u_hover shape {u_hover.shape} does not fit the batch "
                           f"{y0.shape[:-1]}") from None
        self._sv.reset(y0)
        self._i = np.zeros(y0.shape[:-1] + (4,))
        self.last_state = None

    def step(self, y, r, v_ref=None) -> np.ndarray:
        """Sticks ``[S_phi, S_theta, S_col, S_psi]`` for measurement `y`, reference `r` and
        the reference's velocity `v_ref` (earth frame [m/s], default none)."""
        i = self._i
        if i is None:
            raise PIDError("controller not engaged: call reset(y0) first")
        batch = i.shape[:-1]
        y, r = step_inputs(y, r, batch, PIDError)
        vff = velocity_reference(v_ref, batch, PIDError)
        if _pid_step_compiled is None:
            return self._step_numpy(i, y, r, vff)
        sv, flat = self._sv, (-1,)
        sticks, i_next = np.empty(batch + (4,)), np.empty(batch + (4,))
        state, z = np.empty(batch + (12,)), np.empty((2,) + batch + (6,))
        finite = _pid_step_compiled(
            np.ascontiguousarray(y).reshape(flat + (6,)),
            np.ascontiguousarray(r).reshape(flat + (4,)), vff.reshape(flat + (3,)),
            sv._prev.reshape(flat + (6,)),
            sv._z.reshape((2, -1, 6)), np.ascontiguousarray(i).reshape(flat + (4,)),
            self._u_hover.reshape(flat), sv._b, sv._a, self._kernel_gains,
            sticks.reshape(flat + (4,)), state.reshape(flat + (12,)), z.reshape((2, -1, 6)),
            i_next.reshape(flat + (4,)))
        if not finite:
            check_finite_inputs(y, r, PIDError)
        sv._commit(y, z)
        self.last_state, self._i = state, i_next
        return sticks

    def _step_numpy(self, i, y, r, vff=None) -> np.ndarray:
        """`step` on numpy arrays (without numba): the same equations, vectorised."""
        p = self.params
        s, z, cos, sin = self._sv._advance(y)
        v1, v2, v3 = s[..., 6], s[..., 7], s[..., 8]

        # Errors of x, y, z and the wrapped yaw error; PI outputs with the integrators i[k]:
        # the velocity references of eq. 10.3 (earth frame) and S_psi.
        e = r - y.take(self._ref_cols, -1)
        e[..., 3] = wrap_angle(r[..., 3] - y[..., 5])
        v = self._kp * e + self._ki * i
        if vff is not None:
            v[..., :3] = v[..., :3] + self._feedforward * vff
        # Into the body frame by the yaw rotation C_z(psi) (ch. 10.1, eq. 3.3); z unchanged.
        v1_ref, v2_ref = plane(v[..., 0], v[..., 1], cos[..., 2], sin[..., 2])
        # Velocity P with the subtraction K (eq. 10.2). Pitch: v1_dot = -g theta (eq. 7.8),
        # so the pitch reference has the opposite sign; roll: v2_dot = +g phi (eq. 7.9).
        u = np.empty_like(v)
        u[..., 0] = p.pid_kp_phi * (v2_ref - p.pid_K * v2 - y[..., 3])        # eq. 10.1
        u[..., 1] = p.pid_kp_theta * (-(v1_ref - p.pid_K * v1) - y[..., 4])   # pitch
        # z down, larger S_col = less thrust = more downward F_z: S_col rises with v3_ref - v3.
        u[..., 2] = self._u_hover + self._kp_vz * (v[..., 2] - v3)
        u[..., 3] = v[..., 3]
        # u depends on every entry of y and r: a finite u means finite inputs.
        if not np.isfinite(u).all():
            check_finite_inputs(y, r, PIDError)
        self._sv._commit(y, z)
        self.last_state = s
        self._i = i + self.T * e                        # forward Euler
        return np.minimum(np.maximum(u, -self.limit), self.limit)


# --- linearised analysis -----------------------------------------------------------------

def pid_velocity_filter(params: Parameters | None = None) -> ct.TransferFunction:
    """Backward difference times Butterworth, position [m] -> filtered velocity [m/s]:
    ``H_bw(z) (z - 1) / (T z)`` (discrete, dt = ``params.T``)."""
    p = _params(params)
    b, a = pid_butterworth(p)
    num = np.polymul(b, [1.0, -1.0]) / p.T
    den = np.polymul(a, [1.0, 0.0])
    return ct.tf(num, den, dt=p.T, inputs="p", outputs="v", name="velocity_filter")


def pid_feedforward(params: Parameters | None = None, drag: float = 0.0) -> np.ndarray:
    """The velocity references [m/s per m/s] that hold the reference's velocity ``[vx, vy,
    vz]`` with zero position error (`PIDController`'s feed-forward; not in the report).

    At a steady velocity ``v`` the cascade's sticks settle where the attitude model
    (eq. 7.18-7.20, an integrator from stick to angle) holds still, ``S = 0``: eq. 10.1-10.2
    give ``v_ref = K v - theta`` (pitch) and ``K v + phi`` (roll), with the tilt that holds
    `drag` [N s/m] off, ``g theta = -(drag / m) v1`` (eq. 7.8 plus drag), so ``K + drag /
    (m g)`` in the plane. In z the collective must hold eq. 7.10's inflow damping,
    ``F_z = -If v3``: ``v3_ref = (1 + If / (slope kp_vz)) v3`` with the thrust `slope` at
    hover."""
    p = _params(params)
    drag = finite_number(drag, "drag", PIDError, nonnegative=True)
    slope = float(forces.thrust_slope(forces.hover_stick(p), p))
    plane_gain = p.pid_K + drag / (p.m * p.g)
    return np.array([plane_gain, plane_gain, 1.0 + p.If / (slope * p.pid_kp_vz)])


def _pid_blocks(p: Parameters, with_reference: bool, feedforward: bool = False
                ) -> ct.StateSpace:
    T = p.T
    slope = float(forces.thrust_slope(forces.hover_stick(p), p))   # N per stick unit, < 0
    blocks = []
    for ax, vel in (("x", "v1"), ("y", "v2"), ("z", "v3")):
        blocks.append(ct.ss(pid_velocity_filter(p), inputs=ax, outputs=vel,
                            name=f"diff_butter_{ax}"))
    for ax in ("x", "y", "z", "psi"):
        ref = [f"{ax}_ref"] if with_reference else []
        blocks.append(ct.summing_junction(ref + [f"-{ax}"], f"e_{ax}", name=f"err_{ax}"))
        blocks.append(ct.ss(ct.tf([T], [1.0, -1.0], dt=T), inputs=f"e_{ax}",
                            outputs=f"i_{ax}", name=f"int_{ax}"))
    # The static part of the cascade at hover (psi = 0: C_z = I, bC_e = I, bH_e = I).
    inputs = ["e_x", "e_y", "e_z", "e_psi", "i_x", "i_y", "i_z", "i_psi",
              "v1", "v2", "v3", "phi", "theta"] + (["vff_x", "vff_y", "vff_z"]
                                                   if feedforward else [])
    col = {n: k for k, n in enumerate(inputs)}
    D = np.zeros((4, len(inputs)))
    kphi, kth, K = p.pid_kp_phi, p.pid_kp_theta, p.pid_K
    D[0, col["e_y"]], D[0, col["i_y"]] = kphi * p.pid_kp_y, kphi * p.pid_ki_y
    D[0, col["v2"]], D[0, col["phi"]] = -kphi * K, -kphi
    D[1, col["e_x"]], D[1, col["i_x"]] = -kth * p.pid_kp_x, -kth * p.pid_ki_x
    D[1, col["v1"]], D[1, col["theta"]] = kth * K, -kth
    fz = -slope * p.pid_kp_vz                 # dF_z / d(v3_ref - v3) [N per m/s], > 0
    D[2, col["e_z"]], D[2, col["i_z"]], D[2, col["v3"]] = (fz * p.pid_kp_z, fz * p.pid_ki_z,
                                                           -fz)
    D[3, col["e_psi"]], D[3, col["i_psi"]] = p.pid_kp_psi, p.pid_ki_psi
    if feedforward:
        # The reference's velocity (its backward difference) into eq. 10.3's velocity
        # reference as `PIDController` adds it (`pid_feedforward`, no drag as the model).
        for ax in ("x", "y", "z"):
            blocks.append(ct.ss(ct.tf([1.0, -1.0], [T, 0.0], T), inputs=f"{ax}_ref",
                                outputs=f"vff_{ax}", name=f"feedforward_{ax}"))
        ff_x, ff_y, ff_z = pid_feedforward(p)
        D[0, col["vff_y"]] = kphi * ff_y
        D[1, col["vff_x"]] = -kth * ff_x
        D[2, col["vff_z"]] = fz * ff_z
    blocks.append(ct.ss([], [], [], D, dt=T, inputs=inputs, outputs=list(linear.INPUT_NAMES),
                        name="cascade"))
    inplist = list(PID_MEASUREMENTS) + (list(PID_REFERENCES) if with_reference else [])
    return ct.interconnect(blocks, inplist=inplist, outlist=list(linear.INPUT_NAMES),
                           inputs=inplist, outputs=list(linear.INPUT_NAMES), name="pid",
                           dt=T)


def pid_lti(params: Parameters | None = None) -> ct.StateSpace:
    """`PIDController` linearised at hover (psi = 0) as a discrete state space
    (dt = ``params.T``, gains ``params.pid_*``).

    Inputs ``[x, y, z, phi, theta, psi, x_ref, y_ref, z_ref, psi_ref]``, outputs
    ``[S_phi, S_theta, F_z, S_psi]`` — the collective as the force deviation ``F_z`` [N] of
    the linear plant, ``F_z = -thrust_slope(S_hover) (S_col - S_hover)``. 13 states: per
    position axis the backward difference and the two Butterworth states (3 x 3), and the
    x, y, z, psi integrators. The Euler-rate branch of the state-vector block is left out:
    with Kd = 0 it does not reach the output. Saturation is not modelled.
    """
    return _pid_blocks(_params(params), with_reference=True)


def pid_closed_loop(params: Parameters | None = None, feedforward: bool = False
                    ) -> ct.StateSpace:
    """Linear discrete closed loop ``linear.discrete(p)`` + `pid_lti`, from
    ``[x_ref, y_ref, z_ref, psi_ref]`` to ``[x, y, z, phi, theta, psi]`` (15 + 13 states).
    `feedforward` (not in the report): each position reference's backward difference is
    fed forward as `PIDController`'s velocity feed-forward (3 more states)."""
    p = _params(params)
    plant = linear.discrete(p)
    ctrl = _pid_blocks(p, with_reference=True, feedforward=bool(feedforward))
    return ct.interconnect([plant, ctrl], inplist=list(PID_REFERENCES),
                           outlist=list(linear.OUTPUT_NAMES), inputs=list(PID_REFERENCES),
                           outputs=list(linear.OUTPUT_NAMES), name="pid_closed_loop")


def _structural_reduce(sys: ct.StateSpace) -> ct.StateSpace:
    """`sys` restricted to the states that the input reaches and that reach the output
    through non-zero entries of A, B, C. The transfer function is unchanged exactly: every
    term of ``C A^k B`` is a product along such a path."""
    A, B, C = (np.asarray(M) for M in (sys.A, sys.B, sys.C))
    step = A != 0                                   # step[j, i]: state i drives state j

    def closure(start: np.ndarray, forward: bool) -> np.ndarray:
        seen = start.copy()
        while True:
            grown = seen | ((step if forward else step.T) @ seen > 0)
            if (grown == seen).all():
                return seen
            seen = grown

    keep = np.flatnonzero(closure(np.any(B != 0, axis=1), True)
                          & closure(np.any(C != 0, axis=0), False))
    labels = [sys.state_labels[k] for k in keep]
    return ct.ss(A[np.ix_(keep, keep)], B[keep], C[:, keep], sys.D, sys.dt,
                 inputs=sys.input_labels, outputs=sys.output_labels, states=labels,
                 name=sys.name)


def pid_broken_loop(inp: str, params: Parameters | None = None, reduce: bool = True
                    ) -> ct.StateSpace:
    """Loop transfer ``L`` broken at plant input `inp` (one of ``S_phi, S_theta, F_z,
    S_psi``), the other three loops closed, references zero.

    With the path ``G`` from the injected plant input to the controller's output at the
    same place, closing the loop is ``u_in = u_out = G u_in``, i.e. unity *negative*
    feedback around ``L = -G`` — the convention of `linear.margins`. At hover the axes
    are decoupled, so most of the 28 states do not reach the channel; `reduce` keeps only
    the states on a path from the input to the output (`_structural_reduce`: exact, no
    tolerance, unlike ``control.minreal``, which with its default ``tol`` removes nothing
    here; tests check the margins equal to the full loop's).
    """
    p = _params(params)
    if inp not in linear.INPUT_NAMES:
        raise PIDError(f"inp must be one of {linear.INPUT_NAMES}, got {inp!r}")
    plant = linear.discrete(p)
    names = [f"{n}_in" if n == inp else n for n in linear.INPUT_NAMES]
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, plant.dt, inputs=names,
                  outputs=list(linear.OUTPUT_NAMES), name="plant")
    ctrl = _pid_blocks(p, with_reference=False)
    G = ct.interconnect([plant, ctrl], inplist=[f"{inp}_in"], outlist=[inp],
                        inputs=[f"{inp}_in"], outputs=[inp])
    L = ct.ss(G.A, G.B, -G.C, -G.D, G.dt, inputs=inp, outputs=inp, name=f"L_{inp}")
    return _structural_reduce(L) if reduce else L


@dataclass(frozen=True)
class PIDLoopMargins:
    """Margins of the loop broken at plant input `input` (others closed).

    `phase_margin` [deg] at `w_gc` [rad/s] and `margins` are `linear.margins`. The cascade
    loops are conditionally stable (the outer integrators give low-frequency phase below
    -180 deg), so there are two gain margins: `gain_up` (factor the loop gain may grow by,
    ``inf`` if unbounded) and `gain_down` (factor it may shrink to, 0 if unbounded), at the
    phase crossovers `w_up`, `w_down` [rad/s] (`linear.margins`' `gain_margin` and
    `lower_gain_margin`).
    """

    input: str
    gain_up: float
    w_up: float
    gain_down: float
    w_down: float
    phase_margin: float
    w_gc: float
    margins: linear.Margins


def pid_loop_margins(params: Parameters | None = None, reduce: bool = True
                     ) -> dict[str, PIDLoopMargins]:
    """Loop-at-a-time margins at each plant input ``S_phi, S_theta, F_z, S_psi``
    (`pid_broken_loop`, `linear.margins`, and the gain margins both ways)."""
    out = {}
    for inp in linear.INPUT_NAMES:
        loop = pid_broken_loop(inp, params, reduce=reduce)
        m = linear.margins(loop)
        out[inp] = PIDLoopMargins(inp, m.gain_margin, m.w_pc, m.lower_gain_margin,
                                  m.w_pc_lower, m.phase_margin, m.w_gc, m)
    return out



def _pid_step_kernel(y, r, vff, prev, z, i, u_hover, b, a, gains, sticks, state, z_next,
                     i_next):
    """`PIDController.step` for ``B`` vehicles, one at a time (compiled with numba).

    Inputs C-contiguous: measurement ``(B, 6)``, reference ``(B, 4)``, velocity
    feed-forward ``(B, 3)`` (earth frame), the state-vector
    block's previous measurement ``(B, 6)`` and filter state ``(2, B, 6)``, integrators
    ``(B, 4)``, hover sticks ``(B,)``, Butterworth ``b, a``, `gains` ``[kp_x, kp_y, kp_z,
    kp_psi, ki_x, ki_y, ki_z, ki_psi, K, kp_phi, kp_theta, kp_vz, T, limit, ff_x, ff_y,
    ff_z]`` (``ff`` the feed-forward gains of `pid_feedforward`). Fills
    `sticks`, the 12-vector `state`, `z_next`, `i_next`; returns False, leaving them
    undefined, if any input is non-finite. The operations of
    `PIDStateVector._advance` and `PIDController._step_numpy`, vehicle by vehicle.
    """
    K, kp_phi, kp_theta, kp_vz, T, limit = (gains[8], gains[9], gains[10], gains[11],
                                            gains[12], gains[13])
    B = y.shape[0]
    out, e = np.empty(6), np.empty(4)
    for v in range(B):
        for j in range(6):
            if not np.isfinite(y[v, j]):
                return False
        for j in range(4):
            if not np.isfinite(r[v, j]):
                return False
        # State-vector block (Fig. 10.3): backward differences (angles wrapped), filtered.
        for j in range(6):
            d = y[v, j] - prev[v, j]
            if j >= 3:
                d = wrap_scalar(d)
            d /= T
            out[j] = b[0] * d + z[0, v, j]
            z_next[0, v, j] = b[1] * d - a[1] * out[j] + z[1, v, j]
            z_next[1, v, j] = b[2] * d - a[2] * out[j]
            state[v, j] = y[v, j]
        cf, ct_, cp = np.cos(y[v, 3]), np.cos(y[v, 4]), np.cos(y[v, 5])
        sf, st, sp_ = np.sin(y[v, 3]), np.sin(y[v, 4]), np.sin(y[v, 5])
        q0, q1 = cp * out[0] + sp_ * out[1], cp * out[1] - sp_ * out[0]   # C_z(psi)
        p2, p0 = ct_ * out[2] + st * q0, ct_ * q0 - st * out[2]           # C_y(theta)
        state[v, 6] = p0
        state[v, 7], state[v, 8] = cf * q1 + sf * p2, cf * p2 - sf * q1   # C_x(phi)
        w2 = ct_ * out[5]
        state[v, 9] = out[3] - st * out[5]
        state[v, 10], state[v, 11] = cf * out[4] + sf * w2, cf * w2 - sf * out[4]
        # Position and yaw PI, C_z(psi) into the body frame, velocity and attitude P.
        for j in range(3):
            e[j] = r[v, j] - y[v, j]
        e[3] = wrap_scalar(r[v, 3] - y[v, 5])
        # + the feed-forward: exactly 0.0 without it, so the same bits as without.
        vx = gains[0] * e[0] + gains[4] * i[v, 0] + gains[14] * vff[v, 0]
        vy = gains[1] * e[1] + gains[5] * i[v, 1] + gains[15] * vff[v, 1]
        vz = gains[2] * e[2] + gains[6] * i[v, 2] + gains[16] * vff[v, 2]
        v1_ref, v2_ref = cp * vx + sp_ * vy, cp * vy - sp_ * vx
        sticks[v, 0] = kp_phi * (v2_ref - K * state[v, 7] - y[v, 3])
        sticks[v, 1] = kp_theta * (-(v1_ref - K * state[v, 6]) - y[v, 4])
        sticks[v, 2] = u_hover[v] + kp_vz * (vz - state[v, 8])
        sticks[v, 3] = gains[3] * e[3] + gains[7] * i[v, 3]
        for j in range(4):
            sticks[v, j] = min(max(sticks[v, j], -limit), limit)
            i_next[v, j] = i[v, j] + T * e[j]
    return True


_pid_step_compiled = (numba.njit(cache=True, nogil=True)(_pid_step_kernel)
                      if numba is not None else None)
