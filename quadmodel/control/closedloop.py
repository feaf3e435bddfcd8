"""Chapter 13: the closed loop of plant, observer, reference gain and integral action, its
loop transfer functions, margins, zeros and the checks an engineer would make today.

The loop (eq. 13.1-13.12, Fig. 13.1) with ``u = -Ks x_hat - Kr r - Ki x_i`` (eq. 11.70,
eq. 13.6 with the same signs), references ``r = [x, y, z, psi]`` and ``T = p.T``:

    x(k+1)     = Phi x + Gamma (u + d)                            eq. 13.1 (d: optional
    x_hat(k+1) = Phi x_hat + Gamma u + L (y - H x_hat)            eq. 11.26   input disturbance)
    x_i(k+1)   = a x_i + g H_i (H_r r - y)                        eq. 11.57 / eq. 13.3
    y          = H x                                              eq. 13.4

The observer keeps ``Gamma u`` as eq. 11.26 and eq. 13.8-13.9 do (the first line, eq. 13.2,
drops it; eq. 13.11 keeps it). Eq. 13.11's input matrix prints ``-H Kr`` in the plant and
observer rows and ``1`` in the integrator row; the dimensions only fit ``-Gamma Kr`` and
``H_r``, which is what is built here.

Two integrators (``integrator=``):

* ``"intended"``: eq. 11.57 implemented "using forward Euler" (ch. 11.5.1):
  ``a = 1``, ``g = T`` — the integral of the error in m s (the units of ``Ki``,
  ``stick/(m s)``). Simulink's Discrete-Time Integrator block (forward Euler) computes
  ``y(k) = y(k-1) + K T u(k-1)``: it includes the sample time, so this is most likely what
  flew. ``euler_gain=1`` reproduces eq. 11.57 literally (``x_i(k+1) = x_i(k) + e(k)``);
  with eq. 11.71's gains that loop is unstable (tested), a second reason to read ``g = T``.
* ``"printed"``: eq. 13.3 / 13.10 / 13.11: ``x_i(k+1) = r(k) - y(k)``: ``a = 0`` (the
  zero in the x_i-x_i position of eq. 13.11), ``g = 1``. ``x_i`` is then the error one sample
  ago, not its integral.

Integral states (``integral=``): eq. 11.60 (bottom row ``[-H_s  H_r  I]``), eq. 13.10
(``-H x + r``) and the 4x6 shape of ``Ki`` (eq. 11.71) give one integrator per *output*
(``"outputs"``, six states). ``Ki``'s phi and theta columns are zero, so those two
integrators feed nothing: they are unobservable modes at ``z = a`` (for the intended
variant two eigenvalues exactly at ``z = 1``, so the state matrix is only marginally
stable) and change no input-output map. The default ``"references"`` keeps the four that
act (ch. 11.5.1: "augmented with four integral states"): ``H_i`` selects x, y, z, psi and
``Ki`` is restricted to those columns. The tests check that both give the same responses.

Loop transfer functions (``definition=``), all SISO with the negative-feedback convention
``closed loop = L / (1 + L)``:

* ``"closed-loop"``: the closed-loop transfer function ``r_x -> x`` itself, treated as if
  it were a loop gain — what MATLAB's ``margin(T)`` on the closed loop returns.
* ``"plant-input"``: loop-at-a-time broken at the plant input that moves the axis
  (``S_theta`` for x, ``S_phi`` for y, ``F_z`` for z, ``S_psi`` for psi), the other three
  inputs closed. The observer sees the commanded input (the actuator is where the model
  error sits).
* ``"plant-output"``: broken at the measurement of the axis (x, y, z or psi), the other
  five measurements closed.

Margins are computed with `quadmodel.model.linear.margins` (dense scan, refined crossings), never
with ``control.stability_margins``, which is wrong on this loop (notebook 13, "Margins (eq.
13.13-13.18): which loop did the report use?": on the 34-state loop it returns wrong x and y
margins). The generic measures (disk margins, |S| and |T| peaks, bandwidth, zero counts)
are in `quadmodel.control.loop_metrics`.

One plant, design and variant is a `Loop`: ``Loop(p, design, "printed")`` checks them once,
holds the `Blocks`, and its methods give the closed loop, the tracking channels, the loops
broken at a plant input or a measurement, margins and tables, e.g.
``Loop(p).margins("x")`` or ``Loop(p, integrator="printed").tracking("z")``.

What reproduces the report (notebook 13): eq. 13.13-13.17 (x and y margins) are the margins
of the *closed-loop* transfer functions r_x -> x, r_y -> y with the *printed* integrator;
eq. 13.15 and 13.18 (z) need in addition the inflow coefficient I_f = -0.3559 N s/m of
Appendix A.3 divided by m (``p.replace(If=-0.3559)``), not the I_f/m of eq. 11.30 that the
default parameters carry. Fig. 13.3's four zeros outside the unit circle are the ZOH
sampling zeros of the x and y channels (two each, both variants); no zero near -135000
exists in any channel or in the MIMO loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np
from scipy.optimize import linear_sum_assignment

from quadmodel import published
from quadmodel.control import lq
from quadmodel.control.loop_metrics import (DiskMargin, bandwidth, count_zeros, db,
                                            default_omega, disk_margin_and_peaks, evaluator)
from quadmodel.errors import QuadmodelError
from quadmodel.model import linear, spectrum
from quadmodel.model.parameters import Parameters, parameters_or_default

__all__ = ["REFERENCE_NAMES", "REFERENCED", "INTEGRATORS", "INTEGRAL_STATES",
           "LOOP_DEFINITIONS", "AXIS_INPUT", "SINE_FREQUENCY", "LOOP_POINTS",
           "ClosedLoopError", "Blocks", "integrator_update", "Loop", "Separation",
           "regulator_matrix", "margin_table", "zeros_table", "phase_lag"]

REFERENCE_NAMES = ("r_x", "r_y", "r_z", "r_psi")
#: The outputs the references drive (eq. 11.53), in reference order.
REFERENCED = ("x", "y", "z", "psi")
INTEGRATORS = ("intended", "printed")
INTEGRAL_STATES = ("references", "outputs")
LOOP_DEFINITIONS = ("closed-loop", "plant-input", "plant-output")
#: The plant input that moves each referenced output (the non-zero entries of eq. 11.55).
AXIS_INPUT = {"x": "S_theta", "y": "S_phi", "z": "F_z", "psi": "S_psi"}

#: The frequency [rad/s] of the sinusoidal references of ch. 14.3 (Test 6). The printed
#: margins (eq. 13.13-13.18) and flight lags are read from `quadmodel.published`.
SINE_FREQUENCY = np.pi / 4

#: Grid of `quadmodel.model.linear.margins` for the 34-state loops (its default 20000 points take
#: ~1 s per loop here); the tests check the results against dense independent scans.
LOOP_POINTS = 2500


class ClosedLoopError(QuadmodelError):
    """Arguments the closed-loop analysis cannot use (unknown variant, axis, loop, ...)."""


# --- building the loop ----------------------------------------------------------------------

@dataclass(frozen=True)
class Blocks:
    """The matrices the loop is assembled from (see the module docstring)."""

    Phi: np.ndarray
    Gamma: np.ndarray
    H: np.ndarray
    Ks: np.ndarray
    Kr: np.ndarray
    Ki: np.ndarray      # restricted to the integral states kept (4x4 or 4x6)
    L: np.ndarray
    H_r: np.ndarray
    H_i: np.ndarray     # selects the integrated errors from the 6 output errors
    a: float            # x_i(k+1) = a x_i(k) + g e(k)
    g: float
    T: float


def integrator_update(integrator: str, T: float, euler_gain: float | None = None
                      ) -> tuple[float, float]:
    """``(a, g)`` of ``x_i(k+1) = a x_i(k) + g e(k)``: ``(1, T)`` intended (forward Euler),
    ``(0, 1)`` printed (eq. 13.3); `euler_gain` replaces ``g``."""
    if integrator not in INTEGRATORS:
        raise ClosedLoopError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    a, g = (1.0, T) if integrator == "intended" else (0.0, 1.0)
    if euler_gain is not None:
        if isinstance(euler_gain, bool) or not np.isfinite(euler_gain) or euler_gain <= 0:
            raise ClosedLoopError(f"euler_gain must be a finite number > 0, got {euler_gain!r}")
        g = float(euler_gain)
    return a, g


def _blocks(p: Parameters, design: lq.Design, integrator: str, euler_gain: float | None,
            integral: str) -> Blocks:
    """Plant ``Phi, Gamma, H`` of `p`, gains of `design` (shapes and finiteness checked)
    and the integrator of the chosen variant."""
    a, g = integrator_update(integrator, p.T, euler_gain)
    if integral not in INTEGRAL_STATES:
        raise ClosedLoopError(f"integral must be one of {INTEGRAL_STATES}, got {integral!r}")
    disc = linear.discrete(p)
    n, k = disc.B.shape
    m = disc.C.shape[0]
    expected = {"Ks": (k, n), "Kr": (k, lq.H_R.shape[1]), "Ki": (k, m), "L": (n, m)}
    for name, shape in expected.items():
        M = np.asarray(getattr(design, name), dtype=float)
        if M.shape != shape:
            raise ClosedLoopError(f"design.{name} has shape {M.shape}, expected {shape}")
        if not np.all(np.isfinite(M)):
            raise ClosedLoopError(f"design.{name} has non-finite entries")
    rows = ([linear.OUTPUT_NAMES.index(o) for o in REFERENCED] if integral == "references"
            else list(range(m)))
    H_i = np.eye(m)[rows]
    return Blocks(disc.A, disc.B, disc.C, np.asarray(design.Ks, float),
                  np.asarray(design.Kr, float), np.asarray(design.Ki, float)[:, rows],
                  np.asarray(design.L, float), lq.H_R, H_i, a, g, p.T)


def _assemble(b: Blocks, observer: bool, disturbance: bool) -> ct.StateSpace:
    n, k = b.Gamma.shape
    m, ni, nr = b.H.shape[0], b.H_i.shape[0], b.H_r.shape[1]
    G, H = b.Gamma, b.H
    if observer:
        A = np.block([
            [b.Phi, -G @ b.Ks, -G @ b.Ki],
            [b.L @ H, b.Phi - b.L @ H - G @ b.Ks, -G @ b.Ki],
            [-b.g * b.H_i @ H, np.zeros((ni, n)), b.a * np.eye(ni)]])
        Br = np.vstack([-G @ b.Kr, -G @ b.Kr, b.g * b.H_i @ b.H_r])
        Bd = np.vstack([G, np.zeros((n, k)), np.zeros((ni, k))])
        Cy = np.hstack([H, np.zeros((m, n + ni))])
        Cu = np.hstack([np.zeros((k, n)), -b.Ks, -b.Ki])
        states = (list(linear.STATE_NAMES) + [f"xh_{s}" for s in linear.STATE_NAMES])
    else:
        A = np.block([[b.Phi - G @ b.Ks, -G @ b.Ki],
                      [-b.g * b.H_i @ H, b.a * np.eye(ni)]])
        Br = np.vstack([-G @ b.Kr, b.g * b.H_i @ b.H_r])
        Bd = np.vstack([G, np.zeros((ni, k))])
        Cy = np.hstack([H, np.zeros((m, ni))])
        Cu = np.hstack([-b.Ks, -b.Ki])
        states = list(linear.STATE_NAMES)
    states += [f"xi_{linear.OUTPUT_NAMES[int(np.flatnonzero(r)[0])]}" for r in b.H_i]
    B = np.hstack([Br, Bd]) if disturbance else Br
    inputs = list(REFERENCE_NAMES) + ([f"d_{u}" for u in linear.INPUT_NAMES]
                                      if disturbance else [])
    C = np.vstack([Cy, Cu])
    D = np.zeros((m + k, B.shape[1]))
    D[m:, :nr] = -b.Kr
    return ct.ss(A, B, C, D, b.T, states=states, inputs=inputs,
                 outputs=list(linear.OUTPUT_NAMES) + list(linear.INPUT_NAMES),
                 name=f"closed_loop_{'observer' if observer else 'state_feedback'}")


def _axis(axis: str) -> str:
    if axis not in REFERENCED:
        raise ClosedLoopError(f"axis must be one of {REFERENCED}, got {axis!r}")
    return axis


@dataclass(frozen=True)
class Separation:
    """Closed-loop eigenvalues against regulator ∪ observer poles (eq. 11.37)."""

    closed_loop: np.ndarray
    regulator: np.ndarray
    observer: np.ndarray
    max_error: float


def regulator_matrix(b: Blocks) -> np.ndarray:
    """``[[Phi - Gamma Ks, -Gamma Ki], [-g H_i H, a I]]``: the loop with true-state feedback
    and the integrator (the ``Phi - Gamma K`` of eq. 11.37 for the augmented state)."""
    ni = b.H_i.shape[0]
    return np.block([[b.Phi - b.Gamma @ b.Ks, -b.Gamma @ b.Ki],
                     [-b.g * b.H_i @ b.H, b.a * np.eye(ni)]])


def _controller_pieces(b: Blocks):
    """State-space pieces of the loop opened between controller and plant (r = 0):
    state ``(x, x_hat, x_i)``; ``A0`` with nothing connected, plus the maps the plant input
    and the measurement enter through."""
    n, k = b.Gamma.shape
    ni = b.H_i.shape[0]
    m = b.H.shape[0]
    Z = np.zeros
    # Controller output u_c = Cu s; plant input u_p enters Bu; measurement y_m enters By.
    Cu = np.hstack([Z((k, n)), -b.Ks, -b.Ki])
    Cy = np.hstack([b.H, Z((m, n + ni))])
    A0 = np.block([[b.Phi, Z((n, n)), Z((n, ni))],
                   [Z((n, n)), b.Phi - b.L @ b.H, Z((n, ni))],
                   [Z((ni, n)), Z((ni, n)), b.a * np.eye(ni)]])
    # The observer's Gamma u uses the commanded input u_c (internal to the controller).
    A0 = A0 + np.vstack([Z((n, n + n + ni)), b.Gamma @ Cu[:, :], Z((ni, n + n + ni))])
    Bu = np.vstack([b.Gamma, Z((n, k)), Z((ni, k))])
    By = np.vstack([Z((n, m)), b.L, -b.g * b.H_i])
    return A0, Bu, By, Cu, Cy


def _break_at(names: tuple[str, ...], channel: str) -> tuple[np.ndarray, np.ndarray]:
    """Selector ``e`` of `channel` among `names` and the projection closing all the others."""
    if channel not in names:
        raise ClosedLoopError(f"channel must be one of {names}, got {channel!r}")
    e = np.zeros((len(names), 1))
    e[names.index(channel)] = 1.0
    return e, np.eye(len(names)) - e @ e.T


def phase_lag(sys: ct.LTI, omega: float = SINE_FREQUENCY) -> float:
    """Lag [deg] of the output behind a sinusoidal reference at `omega`: minus the phase,
    unwrapped from low frequency."""
    return -linear.phase_at(sys, omega)


# --- one loop: plant, design and integrator variant -----------------------------------------

@dataclass(frozen=True, eq=False)
class Loop:
    """The loop of eq. 13.1-13.12 for plant `p` (default ``Parameters()``), LQ `design`
    (default ``lq.design(p)``) and `integrator` variant (``"intended"`` or ``"printed"``;
    `euler_gain` and `integral` as in the module docstring).

    Everything is checked when the loop is built (`ClosedLoopError` names the argument);
    `blocks` holds its matrices. The methods are its transfer functions and analyses; each
    call builds what it returns afresh (nothing is cached but the `Blocks`).
    """

    p: Parameters | None = None
    design: lq.Design | None = None
    integrator: str = "intended"
    euler_gain: float | None = field(default=None, kw_only=True)
    integral: str = field(default="references", kw_only=True)
    blocks: Blocks = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = parameters_or_default(self.p, "p", ClosedLoopError)
        design = lq.design(p) if self.design is None else self.design
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "design", design)
        object.__setattr__(self, "blocks", _blocks(p, design, self.integrator,
                                                   self.euler_gain, self.integral))

    # --- systems ------------------------------------------------------------------------

    def closed_loop(self, observer: bool = True, *, disturbance: bool = False
                    ) -> ct.StateSpace:
        """The discrete closed loop of eq. 13.1-13.12 (dt = ``p.T``).

        Inputs ``r_x, r_y, r_z, r_psi`` (plus ``d_S_phi ... d_S_psi``, disturbances added to
        the plant input, with `disturbance`); outputs ``x, y, z, phi, theta, psi`` and the
        commanded inputs ``S_phi, S_theta, F_z, S_psi``. States: plant, observer ``xh_*``
        (with `observer`; ``observer=False`` feeds back the true state) and integrators
        ``xi_*``."""
        return _assemble(self.blocks, bool(observer), bool(disturbance))

    def tracking(self, axis: str = "x", feedforward: bool = False) -> ct.StateSpace:
        """The minimal SISO closed loop ``r_axis -> axis`` (Fig. 13.2).

        Built from the state-feedback loop: the estimation error is uncontrollable from
        ``r`` (plant and observer receive the same ``Gamma u``), so every map from ``r`` is
        the same with and without the observer (tested), and the reduction (``minreal``,
        tolerance 1e-10) does not have to find 15 cancelling observer modes. Orders: x, y
        6; z 3; psi 4.

        `feedforward` (x, y, z; not in the report): the reference's velocity, its backward
        difference ``(z - 1) / (T z)``, enters as the `LQController`'s velocity
        feed-forward ``Kff v_ref`` (`lq.velocity_feedforward` without drag, as the model).
        """
        axis = _axis(axis)
        sys = self.closed_loop(observer=False)
        i, out = REFERENCED.index(axis), linear.OUTPUT_NAMES.index(axis)
        loop = sys[out, i]
        if feedforward:
            if axis == "psi":
                raise ClosedLoopError("the velocity feed-forward acts on x, y and z; psi has "
                                      "none")
            b = self.blocks
            Kff = lq.velocity_feedforward(self.p, self.design)[:, [i]]
            Bv = np.vstack([b.Gamma @ Kff, np.zeros((b.H_i.shape[0], 1))])
            velocity = ct.ss(sys.A, Bv, sys.C[[out]], np.zeros((1, 1)), b.T)
            loop = ct.parallel(loop, velocity * ct.tf([1.0, -1.0], [b.T, 0.0], b.T))
        return ct.minreal(loop, tol=1e-10, verbose=False)

    def separation(self) -> Separation:
        """Separation structure (eq. 11.37): in the coordinates ``(x, x - x_hat, x_i)`` the
        loop is block triangular, so its eigenvalues are those of `regulator_matrix` and of
        ``Phi - L H``. `max_error` is the largest distance after optimal pairing.

        (Eq. 11.34-11.37 print ``Phi + Gamma K``: with ``u = -K x`` of eq. 11.3 it is
        ``Phi - Gamma K``.)"""
        b = self.blocks
        cl = spectrum.eigenvalues(_assemble(b, True, False).A)
        reg = spectrum.eigenvalues(regulator_matrix(b))
        obs = spectrum.eigenvalues(b.Phi - b.L @ b.H)
        union = np.concatenate([reg, obs])
        cost = np.abs(cl[:, None] - union[None, :])
        rows, cols = linear_sum_assignment(cost)
        return Separation(cl, reg, obs, float(cost[rows, cols].max()))

    def loop_at_input(self, channel: str = "S_theta") -> ct.StateSpace:
        """Loop-at-a-time ``L_j`` broken at plant input `channel`, the other inputs closed:
        ``L_j = -(u_c,j / u_p,j)`` (negative feedback convention)."""
        e, closed = _break_at(linear.INPUT_NAMES, channel)
        A0, Bu, By, Cu, Cy = _controller_pieces(self.blocks)
        A = A0 + By @ Cy + Bu @ closed @ Cu      # all measurements connected
        return ct.ss(A, Bu @ e, -e.T @ Cu, 0, self.blocks.T, inputs=[f"{channel}_plant"],
                     outputs=[f"{channel}_controller"], name=f"L_{channel}")

    def loop_at_output(self, channel: str = "x") -> ct.StateSpace:
        """Loop-at-a-time broken at the measurement `channel`, the other measurements
        closed: ``L_i = -(y_i / y_m,i)``."""
        e, closed = _break_at(linear.OUTPUT_NAMES, channel)
        A0, Bu, By, Cu, Cy = _controller_pieces(self.blocks)
        A = A0 + Bu @ Cu + By @ closed @ Cy      # all plant inputs connected
        return ct.ss(A, By @ e, -e.T @ Cy, 0, self.blocks.T, inputs=[f"{channel}_measured"],
                     outputs=[channel], name=f"L_{channel}_out")

    def input_loop_matrix(self) -> ct.StateSpace:
        """The 4x4 loop gain at the plant input, all loops open: ``u_c = -L u_p``."""
        A0, Bu, By, Cu, Cy = _controller_pieces(self.blocks)
        return ct.ss(A0 + By @ Cy, Bu, -Cu, 0, self.blocks.T,
                     inputs=[f"{u}_plant" for u in linear.INPUT_NAMES],
                     outputs=[f"{u}_controller" for u in linear.INPUT_NAMES], name="L_input")

    def loop(self, axis: str = "x", definition: str = "closed-loop") -> ct.StateSpace:
        """The SISO 'loop' of `axis` under `definition` (see the module docstring)."""
        axis = _axis(axis)
        if definition == "closed-loop":
            return self.tracking(axis)
        if definition == "plant-input":
            return self.loop_at_input(AXIS_INPUT[axis])
        if definition == "plant-output":
            return self.loop_at_output(axis)
        raise ClosedLoopError(f"definition must be one of {LOOP_DEFINITIONS}, got "
                              f"{definition!r}")

    # --- analyses -----------------------------------------------------------------------

    def margins(self, axis: str = "x", definition: str = "closed-loop") -> linear.Margins:
        """`quadmodel.model.linear.margins` of `loop` (gain margins as ratios; see
        `loop_metrics.db`): the upper gain margin, and for a conditionally stable loop also
        the lower one."""
        return linear.margins(self.loop(axis, definition), points=LOOP_POINTS)

    def robustness_table(self, where: str = "plant-input"):
        """Per loop (broken at each plant input, or at each referenced measurement with
        ``where="plant-output"``), the other loops closed: classical margins
        (`quadmodel.model.linear.margins`: upper gain margin ``gm_db``, lower ``gm_low_db``
        of a conditionally stable loop, ``-inf`` if none), balanced disk margin, |S| and |T|
        peaks (`quadmodel.control.loop_metrics`)."""
        import pandas as pd

        if where == "plant-input":
            channels, make = linear.INPUT_NAMES, self.loop_at_input
        elif where == "plant-output":
            channels, make = REFERENCED, self.loop_at_output
        else:
            raise ClosedLoopError(f"where must be 'plant-input' or 'plant-output', got "
                                  f"{where!r}")
        rows = []
        omega = default_omega(self.p.T)
        for ch in channels:
            L = make(ch)
            m = linear.margins(L, points=LOOP_POINTS)
            dm, pk = disk_margin_and_peaks(L, omega)
            rows.append(dict(loop=ch, gm_db=db(m.gain_margin), w_pc=m.w_pc,
                             gm_low_db=db(m.lower_gain_margin), w_pc_low=m.w_pc_lower,
                             pm_deg=m.phase_margin, w_gc=m.w_gc,
                             disk_alpha=dm.alpha, disk_gm_db=dm.gain_margin_db,
                             disk_pm_deg=dm.phase_margin, w_disk=dm.frequency,
                             s_peak_db=pk.s_db, w_s_peak=pk.w_s, t_peak_db=pk.t_db,
                             w_t_peak=pk.w_t))
        return pd.DataFrame(rows)

    def mimo_input_disk_margin(self, omega: np.ndarray | None = None) -> DiskMargin:
        """Balanced disk margin for simultaneous, independent perturbations of all four
        plant inputs (``control.disk_margins`` on `input_loop_matrix`: an upper bound of mu
        by slycot's AB13MD, so `alpha` is a lower bound)."""
        L = self.input_loop_matrix()
        omega = default_omega(self.p.T, 600) if omega is None else np.asarray(omega, float)
        DM = ct.disk_margins(L, omega, skew=0.0, returnall=True)[0]
        k = int(np.argmin(DM))
        return DiskMargin.from_alpha(float(DM[k]), float(omega[k]))

    def tracking_table(self):
        """Per referenced axis: DC gain, -3 dB bandwidth, resonance peak, phase lag at pi/4
        rad/s and the lags flown in ch. 14.3 (`quadmodel.published.flight_lags`)."""
        import pandas as pd

        flown = {c: published.flight_lags(c) for c in ("LQ", "PID")}
        rows = []
        for axis in REFERENCED:
            sys = self.tracking(axis)
            w = default_omega(sys.dt)
            f = evaluator(sys)
            mag = np.abs(f(w))
            rows.append(dict(axis=axis, dc_gain=float(abs(f(np.array([0.0]))[0])),
                             bandwidth=bandwidth(sys), peak_db=db(mag.max()),
                             w_peak=float(w[int(np.argmax(mag))]),
                             lag_pi_4=phase_lag(sys),
                             lag_flight_lq=flown["LQ"].get(axis, np.nan),
                             lag_flight_pid=flown["PID"].get(axis, np.nan)))
        return pd.DataFrame(rows)

    def channel_zeros(self, axis: str = "x") -> np.ndarray:
        """Zeros of the minimal SISO channel ``r_axis -> axis`` (`tracking`)."""
        return spectrum.zeros(self.tracking(axis))

    def mimo_zeros(self, outputs=REFERENCED) -> np.ndarray:
        """Transmission zeros of ``r -> outputs`` (four outputs, a square system): invariant
        zeros of the minimal realisation of the state-feedback loop (the observer modes are
        uncontrollable from ``r`` and would otherwise appear as decoupling zeros).
        ``outputs=("x", "y", "z", "phi")`` is eq. 13.12 read literally (its C picks the
        first four states)."""
        if len(outputs) != len(REFERENCE_NAMES) or any(o not in linear.OUTPUT_NAMES
                                                       for o in outputs):
            raise ClosedLoopError(f"outputs must be four of {linear.OUTPUT_NAMES}, got "
                                  f"{outputs}")
        sys = self.closed_loop(observer=False)
        rows = [linear.OUTPUT_NAMES.index(o) for o in outputs]
        sub = ct.minreal(sys[rows, :], tol=1e-10, verbose=False)
        z = spectrum.zeros(sub)
        return z[np.isfinite(z)]


# --- tables over the variants ---------------------------------------------------------------

def margin_table(p: Parameters | None = None, design: lq.Design | None = None,
                 integrators=INTEGRATORS, definitions=LOOP_DEFINITIONS, axes=("x", "y", "z")):
    """Computed margins for each variant × loop definition × axis next to eq. 13.13-13.18.

    Columns: integrator, definition, axis, gm_db (upper), gm_low_db (lower gain margin of a
    conditionally stable loop, ``-inf`` if none), pm_deg, w_pc, w_gc [rad/s], published
    values (`quadmodel.published.printed_margins`), errors and ``reproduced`` (both within
    their printed tolerance)."""
    import pandas as pd

    p = p if p is not None else Parameters()
    design = design if design is not None else lq.design(p)
    rows = []
    for integ in integrators:
        loop = Loop(p, design, integ)
        for definition in definitions:
            for axis in axes:
                m = loop.margins(axis, definition)
                (gm_pub, gm_tol), (pm_pub, pm_tol) = published.printed_margins(axis)
                gm = db(m.gain_margin)
                rows.append(dict(integrator=integ, definition=definition, axis=axis,
                                 gm_db=gm, gm_low_db=db(m.lower_gain_margin),
                                 pm_deg=m.phase_margin, w_pc=m.w_pc, w_gc=m.w_gc,
                                 gm_published=gm_pub, pm_published=pm_pub,
                                 gm_error=gm - gm_pub, pm_error=m.phase_margin - pm_pub,
                                 reproduced=bool(abs(gm - gm_pub) <= gm_tol
                                                 and abs(m.phase_margin - pm_pub) <= pm_tol)))
    return pd.DataFrame(rows)


def zeros_table(p: Parameters | None = None, design: lq.Design | None = None,
                integrators=INTEGRATORS):
    """Fig. 13.3's claim ("four zeros in the right half plane, one near -135000") checked
    for each variant on: the SISO channels x, y, z (Fig. 13.2), x, y, z, psi, and the MIMO
    system r -> (x, y, z, psi) and r -> (x, y, z, phi) (eq. 13.12 literally)."""
    import pandas as pd

    p = p if p is not None else Parameters()
    design = design if design is not None else lq.design(p)
    rows = []
    for integ in integrators:
        loop = Loop(p, design, integ)
        siso = {a: loop.channel_zeros(a) for a in REFERENCED}
        sets = {"SISO x, y, z": np.concatenate([siso[a] for a in ("x", "y", "z")]),
                "SISO x, y, z, psi": np.concatenate([siso[a] for a in REFERENCED]),
                "MIMO r -> x, y, z, psi": loop.mimo_zeros(),
                "MIMO r -> x, y, z, phi (eq. 13.12)": loop.mimo_zeros(("x", "y", "z", "phi"))}
        for name, z in sets.items():
            c = count_zeros(z)
            rows.append(dict(integrator=integ, system=name, zeros=len(z),
                             outside_unit_circle=c.outside_unit_circle,
                             positive_real_part=c.positive_real_part,
                             farthest=c.farthest.real if abs(c.farthest.imag) < 1e-12
                             else c.farthest))
    return pd.DataFrame(rows)
