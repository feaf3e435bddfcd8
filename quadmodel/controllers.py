"""Runtime controllers for the X-3D-BL and their linearised analysis.

PID controller of ch. 10 (`PIDGains`, `PIDStateVector`, `PIDController`, `pid_lti`,
`pid_closed_loop`, `pid_broken_loop`, `pid_loop_margins`).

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
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy import signal

from quadmodel import forces, linear
from quadmodel.parameters import Parameters, check_finite_numbers

try:
    import numba
except ImportError:                       # the numpy steps below are used instead
    numba = None

PID_MEASUREMENTS = ("x", "y", "z", "phi", "theta", "psi")          # Vicon, eq. 7.25
PID_REFERENCES = ("x_ref", "y_ref", "z_ref", "psi_ref")
PID_STICKS = ("S_phi", "S_theta", "S_col", "S_psi")                 # Table 1.1 units
#: The 12-element output of the state-vector block (ch. 10.2), in the order of eq. 7.14.
PID_STATE_VECTOR = ("x", "y", "z", "phi", "theta", "psi", "v1", "v2", "v3",
                    "w_phi", "w_theta", "w_psi")


class PIDError(ValueError):
    """Gains, parameters or signals the PID controller cannot use."""


# --- gains -------------------------------------------------------------------------------

def _g(default: float, source: str):
    return dataclasses.field(default=default, metadata={"source": source})


_T101 = "Table 10.1"


@dataclass(frozen=True)
class PIDGains:
    """Gains of Table 10.1, the velocity subtraction ``K`` and the state-vector filter.

    Every Table 10.1 entry is held, zeros included. The cascade implements the non-zero
    ones; a non-zero Ki on roll/pitch/velocity z or any non-zero Kd is rejected, because
    the report gives no structure for them (Fig. 10.4 shows only the generic PID block).
    Units: position gains in (m/s)/m and (m/s)/(m s); the horizontal "velocity" output is
    an angle reference in rad per m/s (eq. 10.2); attitude gains in stick units per rad;
    velocity z in stick units per m/s; yaw in stick units per rad (and per rad s).
    """

    kp_x: float = _g(0.2, _T101 + ", position control, Position X")
    ki_x: float = _g(0.03, _T101 + ", position control, Position X")
    kd_x: float = _g(0.0, _T101 + ", position control, Position X")
    kp_y: float = _g(0.2, _T101 + ", position control, Position Y")
    ki_y: float = _g(0.03, _T101 + ", position control, Position Y")
    kd_y: float = _g(0.0, _T101 + ", position control, Position Y")
    kp_z: float = _g(0.45, _T101 + ", position control, Position Z")
    ki_z: float = _g(0.15, _T101 + ", position control, Position Z")
    kd_z: float = _g(0.0, _T101 + ", position control, Position Z")
    kp_phi: float = _g(200.0, _T101 + ", attitude/velocity control, Roll")
    ki_phi: float = _g(0.0, _T101 + ", attitude/velocity control, Roll")
    kd_phi: float = _g(0.0, _T101 + ", attitude/velocity control, Roll")
    kp_theta: float = _g(200.0, _T101 + ", attitude/velocity control, Pitch")
    ki_theta: float = _g(0.0, _T101 + ", attitude/velocity control, Pitch")
    kd_theta: float = _g(0.0, _T101 + ", attitude/velocity control, Pitch")
    kp_vz: float = _g(30.0, _T101 + ", attitude/velocity control, velocity Z")
    ki_vz: float = _g(0.0, _T101 + ", attitude/velocity control, velocity Z")
    kd_vz: float = _g(0.0, _T101 + ", attitude/velocity control, velocity Z")
    kp_psi: float = _g(50.0, _T101 + ", yaw control, Yaw")
    ki_psi: float = _g(5.0, _T101 + ", yaw control, Yaw")
    kd_psi: float = _g(0.0, _T101 + ", yaw control, Yaw")
    K: float = _g(0.2, "ch. 10.2: the subtraction of horizontal velocities of Fig. 10.1 / "
                  "eq. 10.2, in the attitude/velocity control block")
    cutoff_hz: float = _g(25.0, "ch. 10.2 / Fig. 10.3: both second-order Butterworth filters "
                          "of the state-vector block")
    T: float = _g(0.01, "sample time: the Vicon rate of 100 Hz (ch. 1.3); not printed in "
                  "ch. 10 (same value as Parameters.T)")
    limit: float = _g(100.0, "Table 1.1: stick inputs are +-100")

    def __post_init__(self) -> None:
        check_finite_numbers(self, PIDError, "gain")
        for name in ("T", "cutoff_hz", "limit"):
            if getattr(self, name) <= 0:
                raise PIDError(f"{name!r} must be > 0, got {getattr(self, name)!r}")
        if not self.cutoff_hz < 0.5 / self.T:
            raise PIDError(f"cutoff_hz {self.cutoff_hz} must be below the Nyquist frequency "
                           f"{0.5 / self.T} Hz")
        unsupported = [n for n in ("ki_phi", "ki_theta", "ki_vz", "kd_x", "kd_y", "kd_z",
                                   "kd_phi", "kd_theta", "kd_vz", "kd_psi")
                       if getattr(self, n) != 0]
        if unsupported:
            raise PIDError(f"gain(s) {', '.join(unsupported)} must be 0: Table 10.1 has 0 "
                           "there and the cascade of Fig. 10.1 has no such term")

    def replace(self, **changes: float) -> "PIDGains":
        """A copy with some gains changed; unknown names raise `PIDError`."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise PIDError(f"unknown gain(s) {', '.join(unknown)}; known: {sorted(known)}")
        return dataclasses.replace(self, **changes)

    def table(self) -> list[dict[str, object]]:
        """Rows of Table 10.1 (Simulink block, variable, Kp, Ki, Kd)."""
        rows = (("Position control", "Position X", "x"),
                ("Position control", "Position Y", "y"),
                ("Position control", "Position Z", "z"),
                ("Attitude/velocity control", "Roll", "phi"),
                ("Attitude/velocity control", "Pitch", "theta"),
                ("Attitude/velocity control", "velocity Z", "vz"),
                ("Yaw control", "Yaw", "psi"))
        return [{"block": b, "variable": v, "Kp": getattr(self, f"kp_{s}"),
                 "Ki": getattr(self, f"ki_{s}"), "Kd": getattr(self, f"kd_{s}")}
                for b, v, s in rows]


def pid_butterworth(gains: PIDGains | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of the second-order Butterworth low-pass of the state-vector block.

    ``scipy.signal.butter(2, 25, fs=100)``: the bilinear transform with the cut-off
    pre-warped, which is what a digital Butterworth design (MATLAB ``butter``, Simulink's
    digital filter blocks) gives. At 100 Hz the 25-Hz cut-off is half the Nyquist frequency:
    a continuous filter discretised any other way would have its -3 dB point moved
    (frequency warping, aliasing with impulse invariance); the bilinear design puts -3 dB
    exactly at 25 Hz and both zeros at z = -1, i.e. full rejection at the 50-Hz Nyquist
    frequency. The result has ``a = [1, 0, 0.1716]``, poles at ``+-0.414 j``.
    """
    gains = gains or PIDGains()
    b, a = signal.butter(2, gains.cutoff_hz, fs=1.0 / gains.T)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


# --- numeric rotations (eq. 3.3, 3.4, 3.7) -----------------------------------------------

def yaw_rotation(psi) -> np.ndarray:
    """``C_z(psi)`` of eq. 3.3 / 11.72 for scalar or batched `psi`: shape ``(..., 3, 3)``."""
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    o, i = np.zeros_like(psi), np.ones_like(psi)
    return np.stack([np.stack([c, s, o], -1), np.stack([-s, c, o], -1),
                     np.stack([o, o, i], -1)], -2)


def body_from_earth(phi, theta, psi) -> np.ndarray:
    """``bC_e = C_x(phi) C_y(theta) C_z(psi)`` (eq. 3.4 with the (2,1) element as derived,
    not as printed), shape ``(..., 3, 3)``; ``bC_e = eC_b^T`` maps earth to body vectors."""
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                            for a in (phi, theta, psi)))
    cf, sf, ct_, st, cp, sp_ = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                                np.cos(psi), np.sin(psi))
    rows = [[ct_ * cp, ct_ * sp_, -st],
            [-cf * sp_ + sf * st * cp, cf * cp + sf * st * sp_, sf * ct_],
            [sf * sp_ + cf * st * cp, -sf * cp + cf * st * sp_, cf * ct_]]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def body_rates_matrix(phi, theta) -> np.ndarray:
    """``bH_e(Theta)`` of eq. 3.7 (``b_omega = bH_e Theta_dot``), shape ``(..., 3, 3)``."""
    phi, theta = np.broadcast_arrays(np.asarray(phi, dtype=float),
                                     np.asarray(theta, dtype=float))
    cf, sf, ct_, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    o, i = np.zeros_like(phi), np.ones_like(phi)
    rows = [[i, o, -st], [o, cf, sf * ct_], [o, -sf, cf * ct_]]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def wrap_angle(a):
    """Angle(s) wrapped to ``[-pi, pi)`` (Table 1.1: orientations are +-pi)."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


# --- input checks ------------------------------------------------------------------------

def _signal(value, name: str, n: int, error: type[ValueError] = PIDError) -> np.ndarray:
    """A float copy of `value` with `n` entries on its last axis, all finite; `error` is
    the exception raised otherwise."""
    try:
        a = np.array(value, dtype=float)  # a copy: the caller's array is never touched
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric, got {value!r}") from None
    if a.ndim == 0 or a.shape[-1] != n:
        raise error(f"{name} must have {n} entries on its last axis, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        first = np.argwhere(bad)[0].tolist()
        raise error(f"{name} has non-finite value(s), the first at index {first}")
    return a


def _as_float(value, name: str, error: type[ValueError]) -> np.ndarray:
    """`value` as a float array, without a copy when it already is one."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric, got {value!r}") from None


def _step_inputs(y, r, batch: tuple[int, ...], error: type[ValueError]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A step's measurement ``y`` (batch x 6) and reference ``r`` (broadcast to batch x 4)
    for a controller engaged on `batch` vehicles, shapes checked.

    Not copied and not checked for finiteness: the step only reads them, and its result
    depends on every entry of both, so a non-finite input shows as a non-finite result;
    `_check_finite_inputs` then names it before any state is updated. This keeps the checks
    at the public boundary at a few attribute look-ups per call.
    """
    y, r = _as_float(y, "y", error), _as_float(r, "r", error)
    if y.shape != batch + (6,):
        if y.ndim == 0 or y.shape[-1] != 6:
            raise error(f"y must have 6 entries on its last axis, got shape {y.shape}")
        raise error(f"y must have shape {batch + (6,)} (as at reset), got {y.shape}")
    if r.shape != batch + (4,):
        if r.ndim == 0 or r.shape[-1] != 4:
            raise error(f"r must have 4 entries on its last axis, got shape {r.shape}")
        try:
            r = np.broadcast_to(r, batch + (4,))
        except ValueError:
            raise error(f"r of shape {r.shape} does not fit the batch {batch}") from None
    return y, r


def _check_finite_inputs(y, r, error: type[ValueError]) -> None:
    """Raise `error` naming the first non-finite entry of `y` or `r`; called only when a
    step's result is non-finite. With both finite it returns: the controller's own state
    has diverged, and the step goes on as it always did (non-finite sticks, which the
    caller sees)."""
    _signal(y, "y", 6, error)
    _signal(r, "r", 4, error)


def _plane(a, b, c, s):
    """``[c s; -s c] [a; b]``: a plane rotation as in eq. 3.1-3.3 (``c, s`` = cos, sin)."""
    return c * a + s * b, c * b - s * a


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

    def __init__(self, gains: PIDGains | None = None):
        self.gains = gains or PIDGains()
        self._b, self._a = pid_butterworth(self.gains)
        self._prev: np.ndarray | None = None
        self._z: np.ndarray | None = None

    @property
    def batch_shape(self) -> tuple[int, ...] | None:
        return None if self._prev is None else self._prev.shape[:-1]

    def reset(self, y0) -> None:
        """Start from measurement `y0` ``(..., 6)`` as if it had been constant: derivative
        and filter outputs are zero at the first `step` with the same measurement."""
        y0 = _signal(y0, "y0", 6)
        self._prev = y0
        self._z = np.zeros((2,) + y0.shape)

    def step(self, y) -> np.ndarray:
        """The 12-vector (order `PID_STATE_VECTOR`) for measurement `y` ``(..., 6)``."""
        if self._prev is None:
            raise PIDError("call reset(y0) before step()")
        y = _signal(y, "y", 6)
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
        d /= self.gains.T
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
        q0, q1 = _plane(out[..., 0], out[..., 1], cp, sp_)          # C_z(psi), eq. 3.3
        p2, p0 = _plane(out[..., 2], q0, ct_, st)                   # C_y(theta), eq. 3.2
        state = np.empty(y.shape[:-1] + (12,))
        state[..., :6] = y
        state[..., 6] = p0
        state[..., 7], state[..., 8] = _plane(q1, p2, cf, sf)       # C_x(phi), eq. 3.1
        w2 = out[..., 5]
        state[..., 9] = out[..., 3] - st * w2
        state[..., 10], state[..., 11] = _plane(out[..., 4], ct_ * w2, cf, sf)
        return state, z_new, cos, sin

    def _commit(self, y: np.ndarray, z: np.ndarray) -> None:
        self._prev = np.array(y, dtype=float)      # a copy: the caller may reuse its array
        self._z = z


# --- runtime controller ------------------------------------------------------------------

class PIDController:
    """The ch. 10 PID cascade as a runtime object: ``reset(y0)``, then ``step(y, r) -> u``.

    `y` = ``[x, y, z, phi, theta, psi]`` (Vicon, eq. 7.25, m and rad), `r` =
    ``[x_ref, y_ref, z_ref, psi_ref]``; returns ``[S_phi, S_theta, S_col, S_psi]`` in stick
    units, each saturated at ``+-gains.limit`` (Table 1.1). Integrators are forward Euler
    (``i[k+1] = i[k] + T e[k]``, the output uses ``i[k]``), reset to zero by `reset` as the
    "auto" reset of Fig. 10.4 does on engaging. There is no anti-windup (the report
    describes none). Deterministic; arguments are never modified; a leading batch shape
    ``(B, 6)`` / ``(B, 4)`` runs B independent vehicles (fixed at `reset`).

    Runtime: `step` runs `_pid_step_kernel` compiled with numba, or `_step_numpy` (with
    `PIDStateVector`) without numba; the two agree to rounding (tested) and each gives a
    vehicle the same bits whatever its batch. Inputs are checked for shape at every call and
    for finiteness through the result, before any state changes. The gains are read at
    construction.
    """

    def __init__(self, gains: PIDGains | None = None, params: Parameters | None = None):
        self.gains = gains or PIDGains()
        self.params = params or Parameters()
        self._sv = PIDStateVector(self.gains)
        g = self.gains
        # Per-channel gains of the x, y, z position PI and the yaw PI, in the order of r.
        self._kp = np.array([g.kp_x, g.kp_y, g.kp_z, g.kp_psi])
        self._ki = np.array([g.ki_x, g.ki_y, g.ki_z, g.ki_psi])
        self._ref_cols = [PID_MEASUREMENTS.index(n) for n in ("x", "y", "z", "psi")]
        # The compiled step's gains (`_pid_step_kernel`).
        self._kernel_gains = np.concatenate([self._kp, self._ki, [
            g.K, g.kp_phi, g.kp_theta, g.kp_vz, g.T, g.limit]])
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
        y0 = _signal(y0, "y0", 6)
        if u_hover is None:
            u_hover = forces.hover_stick(self.params)
        try:
            u_hover = np.array(u_hover, dtype=float)
        except (TypeError, ValueError):
            raise PIDError(f"u_hover must be numeric, got {u_hover!r}") from None
        if not np.all(np.isfinite(u_hover)):
            raise PIDError(f"u_hover must be finite, got {u_hover}")
        if np.any(np.abs(u_hover) > self.gains.limit):
            raise PIDError(f"u_hover must be within +-{self.gains.limit}, got {u_hover}")
        try:
            self._u_hover = np.broadcast_to(u_hover, y0.shape[:-1]).copy()
        except ValueError:
            raise PIDError(f"u_hover shape {u_hover.shape} does not fit the batch "
                           f"{y0.shape[:-1]}") from None
        self._sv.reset(y0)
        self._i = np.zeros(y0.shape[:-1] + (4,))
        self.last_state = None

    def step(self, y, r) -> np.ndarray:
        """Sticks ``[S_phi, S_theta, S_col, S_psi]`` for measurement `y` and reference `r`."""
        i = self._i
        if i is None:
            raise PIDError("controller not engaged: call reset(y0) first")
        batch = i.shape[:-1]
        y, r = _step_inputs(y, r, batch, PIDError)
        if _pid_step_compiled is None:
            return self._step_numpy(i, y, r)
        sv, flat = self._sv, (-1,)
        sticks, i_next = np.empty(batch + (4,)), np.empty(batch + (4,))
        state, z = np.empty(batch + (12,)), np.empty((2,) + batch + (6,))
        finite = _pid_step_compiled(
            np.ascontiguousarray(y).reshape(flat + (6,)),
            np.ascontiguousarray(r).reshape(flat + (4,)), sv._prev.reshape(flat + (6,)),
            sv._z.reshape((2, -1, 6)), np.ascontiguousarray(i).reshape(flat + (4,)),
            self._u_hover.reshape(flat), sv._b, sv._a, self._kernel_gains,
            sticks.reshape(flat + (4,)), state.reshape(flat + (12,)), z.reshape((2, -1, 6)),
            i_next.reshape(flat + (4,)))
        if not finite:
            _check_finite_inputs(y, r, PIDError)
        sv._commit(y, z)
        self.last_state, self._i = state, i_next
        return sticks

    def _step_numpy(self, i, y, r) -> np.ndarray:
        """`step` on numpy arrays (without numba): the same equations, vectorised."""
        g = self.gains
        s, z, cos, sin = self._sv._advance(y)
        v1, v2, v3 = s[..., 6], s[..., 7], s[..., 8]

        # Errors of x, y, z and the wrapped yaw error; PI outputs with the integrators i[k]:
        # the velocity references of eq. 10.3 (earth frame) and S_psi.
        e = r - y.take(self._ref_cols, -1)
        e[..., 3] = wrap_angle(r[..., 3] - y[..., 5])
        v = self._kp * e + self._ki * i
        # Into the body frame by the yaw rotation C_z(psi) (ch. 10.1, eq. 3.3); z unchanged.
        v1_ref, v2_ref = _plane(v[..., 0], v[..., 1], cos[..., 2], sin[..., 2])
        # Velocity P with the subtraction K (eq. 10.2). Pitch: v1_dot = -g theta (eq. 7.8),
        # so the pitch reference has the opposite sign; roll: v2_dot = +g phi (eq. 7.9).
        u = np.empty_like(v)
        u[..., 0] = g.kp_phi * (v2_ref - g.K * v2 - y[..., 3])             # eq. 10.1
        u[..., 1] = g.kp_theta * (-(v1_ref - g.K * v1) - y[..., 4])        # eq. 10.1, pitch
        # z down, larger S_col = less thrust = more downward F_z: S_col rises with v3_ref - v3.
        u[..., 2] = self._u_hover + g.kp_vz * (v[..., 2] - v3)
        u[..., 3] = v[..., 3]
        # u depends on every entry of y and r: a finite u means finite inputs.
        if not np.isfinite(u).all():
            _check_finite_inputs(y, r, PIDError)
        self._sv._commit(y, z)
        self.last_state = s
        self._i = i + g.T * e                           # forward Euler
        return np.minimum(np.maximum(u, -g.limit), g.limit)


# --- linearised analysis -----------------------------------------------------------------

def _check_same_T(gains: PIDGains, p: Parameters) -> None:
    if not math.isclose(gains.T, p.T, rel_tol=1e-12):
        raise PIDError(f"gains.T = {gains.T} s and params.T = {p.T} s differ; the linear "
                       "loop needs one sample time")


def pid_velocity_filter(gains: PIDGains | None = None) -> ct.TransferFunction:
    """Backward difference times Butterworth, position [m] -> filtered velocity [m/s]:
    ``H_bw(z) (z - 1) / (T z)`` (discrete, dt = T)."""
    gains = gains or PIDGains()
    b, a = pid_butterworth(gains)
    num = np.polymul(b, [1.0, -1.0]) / gains.T
    den = np.polymul(a, [1.0, 0.0])
    return ct.tf(num, den, dt=gains.T, inputs="p", outputs="v", name="velocity_filter")


def _pid_blocks(gains: PIDGains, p: Parameters, with_reference: bool) -> ct.StateSpace:
    g, T = gains, gains.T
    _check_same_T(gains, p)
    slope = float(forces.thrust_slope(forces.hover_stick(p), p))   # N per stick unit, < 0
    blocks = []
    for ax, vel in (("x", "v1"), ("y", "v2"), ("z", "v3")):
        blocks.append(ct.ss(pid_velocity_filter(g), inputs=ax, outputs=vel,
                            name=f"diff_butter_{ax}"))
    for ax in ("x", "y", "z", "psi"):
        ref = [f"{ax}_ref"] if with_reference else []
        blocks.append(ct.summing_junction(ref + [f"-{ax}"], f"e_{ax}", name=f"err_{ax}"))
        blocks.append(ct.ss(ct.tf([T], [1.0, -1.0], dt=T), inputs=f"e_{ax}",
                            outputs=f"i_{ax}", name=f"int_{ax}"))
    # The static part of the cascade at hover (psi = 0: C_z = I, bC_e = I, bH_e = I).
    inputs = ["e_x", "e_y", "e_z", "e_psi", "i_x", "i_y", "i_z", "i_psi",
              "v1", "v2", "v3", "phi", "theta"]
    col = {n: k for k, n in enumerate(inputs)}
    D = np.zeros((4, len(inputs)))
    D[0, col["e_y"]], D[0, col["i_y"]] = g.kp_phi * g.kp_y, g.kp_phi * g.ki_y
    D[0, col["v2"]], D[0, col["phi"]] = -g.kp_phi * g.K, -g.kp_phi
    D[1, col["e_x"]], D[1, col["i_x"]] = -g.kp_theta * g.kp_x, -g.kp_theta * g.ki_x
    D[1, col["v1"]], D[1, col["theta"]] = g.kp_theta * g.K, -g.kp_theta
    fz = -slope * g.kp_vz                     # dF_z / d(v3_ref - v3) [N per m/s], > 0
    D[2, col["e_z"]], D[2, col["i_z"]], D[2, col["v3"]] = fz * g.kp_z, fz * g.ki_z, -fz
    D[3, col["e_psi"]], D[3, col["i_psi"]] = g.kp_psi, g.ki_psi
    blocks.append(ct.ss([], [], [], D, dt=T, inputs=inputs, outputs=list(linear.INPUT_NAMES),
                        name="cascade"))
    inplist = list(PID_MEASUREMENTS) + (list(PID_REFERENCES) if with_reference else [])
    return ct.interconnect(blocks, inplist=inplist, outlist=list(linear.INPUT_NAMES),
                           inputs=inplist, outputs=list(linear.INPUT_NAMES), name="pid",
                           dt=T)


def pid_lti(gains: PIDGains | None = None, params: Parameters | None = None) -> ct.StateSpace:
    """`PIDController` linearised at hover (psi = 0) as a discrete state space (dt = T).

    Inputs ``[x, y, z, phi, theta, psi, x_ref, y_ref, z_ref, psi_ref]``, outputs
    ``[S_phi, S_theta, F_z, S_psi]`` — the collective as the force deviation ``F_z`` [N] of
    the linear plant, ``F_z = -thrust_slope(S_hover) (S_col - S_hover)``. 13 states: per
    position axis the backward difference and the two Butterworth states (3 x 3), and the
    x, y, z, psi integrators. The Euler-rate branch of the state-vector block is left out:
    with Kd = 0 it does not reach the output. Saturation is not modelled.
    """
    return _pid_blocks(gains or PIDGains(), params or Parameters(), with_reference=True)


def pid_closed_loop(gains: PIDGains | None = None, params: Parameters | None = None
                    ) -> ct.StateSpace:
    """Linear discrete closed loop ``linear.discrete(p)`` + `pid_lti`, from
    ``[x_ref, y_ref, z_ref, psi_ref]`` to ``[x, y, z, phi, theta, psi]`` (15 + 13 states)."""
    gains, p = gains or PIDGains(), params or Parameters()
    plant, ctrl = linear.discrete(p), pid_lti(gains, p)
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


def pid_broken_loop(inp: str, gains: PIDGains | None = None,
                    params: Parameters | None = None, reduce: bool = True) -> ct.StateSpace:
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
    gains, p = gains or PIDGains(), params or Parameters()
    if inp not in linear.INPUT_NAMES:
        raise PIDError(f"inp must be one of {linear.INPUT_NAMES}, got {inp!r}")
    plant = linear.discrete(p)
    names = [f"{n}_in" if n == inp else n for n in linear.INPUT_NAMES]
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, plant.dt, inputs=names,
                  outputs=list(linear.OUTPUT_NAMES), name="plant")
    ctrl = _pid_blocks(gains, p, with_reference=False)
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


def pid_loop_margins(gains: PIDGains | None = None, params: Parameters | None = None,
                     reduce: bool = True) -> dict[str, PIDLoopMargins]:
    """Loop-at-a-time margins at each plant input ``S_phi, S_theta, F_z, S_psi``
    (`pid_broken_loop`, `linear.margins`, and the gain margins both ways)."""
    out = {}
    for inp in linear.INPUT_NAMES:
        loop = pid_broken_loop(inp, gains, params, reduce=reduce)
        m = linear.margins(loop)
        out[inp] = PIDLoopMargins(inp, m.gain_margin, m.w_pc, m.lower_gain_margin,
                                  m.w_pc_lower, m.phase_margin, m.w_gc, m)
    return out


# --- LQ runtime controller (ch. 11) --------------------------------------------------------

LQ_MEASUREMENTS = PID_MEASUREMENTS
LQ_REFERENCES = PID_REFERENCES
LQ_STICKS = PID_STICKS
#: Columns of the earth-frame (x, y) pair in Ks (states), Kr (references), Ki (integrators).
_XY = (0, 1)


class LQControllerError(ValueError):
    """Designs, parameters or signals the LQ runtime controller cannot use."""




def _rowwise(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``M @ v`` for each vehicle of the batch ``v`` ``(..., n)``. ``einsum`` without BLAS:
    each vehicle's result is the same bits whatever the batch size (``v @ M.T`` goes
    through BLAS, whose rounding depends on the batch shape)."""
    return np.einsum("ij,...j->...i", M, v)


def rotate_xy(v, psi, columns: tuple[int, int] = _XY) -> np.ndarray:
    """Copy of `v` ``(..., n)`` with the pair at `columns` rotated by ``C_z(psi)`` (eq. 11.72,
    the upper-left 2x2 block): ``[a, b] -> [c a + s b, -s a + c b]``; `psi` ``(...)``.

    ``lq.yaw_scheduled(K, psi, columns) @ v == K @ rotate_xy(v, psi, columns)``: rotating
    the vector is the batched, cheaper form of rotating the gain's columns (tested).
    """
    v = np.array(v, dtype=float)
    psi = np.asarray(psi, dtype=float)
    c, s = np.cos(psi), np.sin(psi)
    i, j = columns
    a, b = v[..., i].copy(), v[..., j].copy()
    v[..., i] = c * a + s * b
    v[..., j] = -s * a + c * b
    return v


class LQController:
    """The ch. 11 LQ controller as a runtime object: ``reset(y0)``, then ``step(y, r) -> u``.

    `y` = ``[x, y, z, phi, theta, psi]`` (Vicon, eq. 7.25, m and rad), `r` =
    ``[x_ref, y_ref, z_ref, psi_ref]``; returns ``[S_phi, S_theta, S_col, S_psi]`` in stick
    units, each saturated at ``+-limit`` (Table 1.1). Per sample ``k`` (the loop of
    `quadmodel.closedloop`, eq. 11.26, 11.57 with forward Euler, 11.70):

        u(k)       = -Ks x_hat(k) - Kr r(k) - Ki x_i(k)
        x_hat(k+1) = Phi x_hat(k) + Gamma u_sat(k) + L (y(k) - H x_hat(k))
        x_i(k+1)   = x_i(k) + T (r(k) - y(k))        (x, y, z, psi only; ch. 11.5.1)

    ``u(k)`` uses the prediction ``x_hat(k)``, not ``y(k)``: the measurement enters through
    the observer update, exactly as in `closedloop.closed_loop` (which this reproduces at
    hover, tested against the nonlinear plant in ``tests/test_simulate.py``).

    Collective: the design's input is the downward body force ``F_z = F_rot + m g`` [N]
    (eq. 6.20-6.21); the vehicle takes the stick through eq. A.4 linearised at hover,
    ``F_z = -slope (S_col - S_hover)``, i.e. ``S_col = S_hover - F_z / slope``, with
    ``S_hover = forces.hover_stick(params)`` and ``slope = forces.thrust_slope(S_hover)``
    (< 0: more stick, less thrust, more downward force; the convention of `pid_lti`).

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
                 limit: float = 100.0, yaw_scheduling: bool = True):
        from quadmodel import lq   # lq does not import this module; keep the import local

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
        if isinstance(limit, bool) or not np.isfinite(limit) or limit <= 0:
            raise LQControllerError(f"limit must be a finite number > 0, got {limit!r}")
        self.limit = float(limit)
        self.yaw_scheduling = bool(yaw_scheduling)
        self.T = float(self.params.T)
        self.s_hover = float(forces.hover_stick(self.params))
        self.slope = float(forces.thrust_slope(self.s_hover, self.params))
        if not self.slope < 0:
            raise LQControllerError(f"thrust slope at hover must be negative, got {self.slope}")
        self._xhat: np.ndarray | None = None
        self._xi: np.ndarray | None = None
        self.last_unsaturated: np.ndarray | None = None
        # The compiled step's arguments (`_lq_step_kernel`).
        self._kernel_matrices = tuple(np.ascontiguousarray(M) for M in (
            self.Ks, self.Kr, self.Ki, self.Phi, self.Gamma, self.L, self.H))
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
        y0 = _signal(y0, "y0", 6, LQControllerError)
        if r0 is not None:
            r0 = _signal(r0, "r0", 4, LQControllerError)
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

    def step(self, y, r) -> np.ndarray:
        """Sticks ``[S_phi, S_theta, S_col, S_psi]`` for measurement `y` and reference `r`."""
        xhat, xi = self._xhat, self._xi
        if xhat is None:
            raise LQControllerError("controller not engaged: call reset(y0) first")
        batch = xhat.shape[:-1]
        y, r = _step_inputs(y, r, batch, LQControllerError)
        if _lq_step_compiled is None:
            return self._step_numpy(xhat, xi, y, r)
        n, k = self.Gamma.shape
        flat = (-1,)
        u, sticks = np.empty((2,) + batch + (k,))
        xhat_next, xi_next = np.empty(batch + (n,)), np.empty(batch + (4,))
        finite = _lq_step_compiled(
            np.ascontiguousarray(xhat).reshape(flat + (n,)),
            np.ascontiguousarray(xi).reshape(flat + (4,)),
            np.ascontiguousarray(y).reshape(flat + (6,)),
            np.ascontiguousarray(r).reshape(flat + (4,)), self._kernel_matrices,
            self._kernel_constants, u.reshape(flat + (k,)), sticks.reshape(flat + (k,)),
            xhat_next.reshape(flat + (n,)), xi_next.reshape(flat + (4,)))
        if not finite:
            _check_finite_inputs(y, r, LQControllerError)
        self._xhat, self._xi, self.last_unsaturated = xhat_next, xi_next, u
        return sticks

    def _step_numpy(self, xhat, xi, y, r) -> np.ndarray:
        """`step` on numpy arrays (without numba): the equations above product by product,
        the rotations with one cos and sin of the yaw."""
        # Yaw: measurement continuous with the estimate, reference within +-pi of it.
        yc, rc = y.copy(), np.array(r)
        yc[..., 5] = xhat[..., 5] + wrap_angle(y[..., 5] - xhat[..., 5])
        rc[..., 3] = yc[..., 5] + wrap_angle(r[..., 3] - yc[..., 5])
        if self.yaw_scheduling:
            # Heading frame: x_hat, y, r, x_i rotated by C_z(psi) (eq. 11.72).
            c, s = np.cos(yc[..., 5]), np.sin(yc[..., 5])
            z, yr, rr, xir = (_turn_xy(v, c, s) for v in (xhat, yc, rc, xi))
        else:
            z, yr, rr, xir = xhat, yc, rc, xi
        u = -(_rowwise(self.Ks, z) + _rowwise(self.Kr, rr) + _rowwise(self.Ki, xir))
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
            _check_finite_inputs(y, r, LQControllerError)
        if self.yaw_scheduling:
            znext = _turn_xy(znext, c, -s)                 # back: C_z(-psi)
        self._xhat, self._xi, self.last_unsaturated = znext, xi_next, u
        return sticks


def _turn_xy(v: np.ndarray, c, s) -> np.ndarray:
    """`rotate_xy` of `v` with ``c, s = cos psi, sin psi`` given (its operations exactly)."""
    out = v.copy()
    a, b = v[..., 0], v[..., 1]
    out[..., 0] = c * a + s * b
    out[..., 1] = -s * a + c * b
    return out


def _wrap(a: float) -> float:
    """`wrap_angle` of one float (the same expression: Python's ``%`` is ``np.mod``)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _lq_step_kernel(xhat, xi, y, r, matrices, constants, u, sticks, xhat_next, xi_next):
    """`LQController.step` for ``B`` vehicles, one at a time (compiled with numba).

    Inputs ``(B, .)`` C-contiguous: estimate, integrators, measurement, reference;
    `matrices` ``(Ks, Kr, Ki, Phi, Gamma, L, H)``, `constants` ``[T, limit, S_hover, slope,
    yaw_scheduling]``. Fills `u` (unsaturated), `sticks`, `xhat_next`, `xi_next`; returns
    False, leaving the outputs undefined, if any input is non-finite. Per vehicle the
    operations are those of `LQController._step_numpy` with each matrix-vector product a
    sum over the columns in order, so a vehicle's numbers do not depend on its batch.
    """
    Ks, Kr, Ki, Phi, Gamma, L, H = matrices
    T, limit, s_hover, slope = constants[0], constants[1], constants[2], constants[3]
    schedule = constants[4] != 0.0
    B, n = xhat.shape
    k, m, nr = Gamma.shape[1], H.shape[0], r.shape[1]
    z, zn, uo = np.empty(n), np.empty(n), np.empty(k)
    rr, xr, yr, innov = np.empty(nr), np.empty(nr), np.empty(m), np.empty(m)
    for b in range(B):
        for j in range(m):
            if not np.isfinite(y[b, j]):
                return False
        for j in range(nr):
            if not np.isfinite(r[b, j]):
                return False
        # Yaw: measurement continuous with the estimate, reference within +-pi of it.
        psi = xhat[b, 5] + _wrap(y[b, 5] - xhat[b, 5])
        psi_r = psi + _wrap(r[b, 3] - psi)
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
            ui = -(a1 + a2 + a3)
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
    _wrap = numba.njit(cache=True, inline="always")(_wrap)
    _lq_step_compiled = numba.njit(cache=True, nogil=True)(_lq_step_kernel)
else:
    _lq_step_compiled = None


def _pid_step_kernel(y, r, prev, z, i, u_hover, b, a, gains, sticks, state, z_next, i_next):
    """`PIDController.step` for ``B`` vehicles, one at a time (compiled with numba).

    Inputs C-contiguous: measurement ``(B, 6)``, reference ``(B, 4)``, the state-vector
    block's previous measurement ``(B, 6)`` and filter state ``(2, B, 6)``, integrators
    ``(B, 4)``, hover sticks ``(B,)``, Butterworth ``b, a``, `gains` ``[kp_x, kp_y, kp_z,
    kp_psi, ki_x, ki_y, ki_z, ki_psi, K, kp_phi, kp_theta, kp_vz, T, limit]``. Fills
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
                d = _wrap(d)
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
        e[3] = _wrap(r[v, 3] - y[v, 5])
        vx = gains[0] * e[0] + gains[4] * i[v, 0]
        vy = gains[1] * e[1] + gains[5] * i[v, 1]
        vz = gains[2] * e[2] + gains[6] * i[v, 2]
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
