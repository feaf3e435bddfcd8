"""Descent control of ch. 16.1: feed-forward compensation of the collective for ground effect,
and the margins of the printed LQ's z loop at each height, with and without it.

**The vertical dynamics near the ground.** Ground effect multiplies the rotor thrust by
``k(h)`` (`quadmodel.model.ground_effect`, rotor clearance ``h`` [m] above the surface; all
four rotors over the same surface, so the collective factor is ``k``). The LQ controller
commands the downward body force ``F_cmd`` (eq. 6.20-6.21) and maps it to the stick with the
hover slope, ``S = S_hover - F_cmd / slope`` (`LQController.stick_from_force`, eq. A.4
linearised at hover). With the feed-forward the stick the rotors get is ``S_ff`` with
``T(S_ff) = T(S) / k_hat(h_m)`` (`feedforward_stick`; ``T`` the thrust polynomial of
eq. A.4, ``k_hat`` the model's multiplier at the measured height ``h_m``); without it
``S_ff = S`` (``k_hat = 1``). The thrust is ``k_p(h) T(S_ff)`` (``k_p`` the plant's model).

Linearised about hover at height ``h`` (equilibrium ``k_p T(S_ff0) = m g``; the integrator
supplies the stick offset), with ``delta h = -delta z`` (earth z down)::

    delta F_z = gain delta F_cmd - K_p delta z + K_hat delta z_m                    [N]
    gain  = (k_p / k_hat) T'(S_0) / slope,   T(S_0) = m g k_hat / k_p
    K_p   = -dk_p/dh T_0,   T_0 = T(S_ff0) = m g / k_p    (height stiffness, N/m, > 0)
    K_hat = -dk_hat/dh m g / k_hat                        (compensation, N/m)

Thrust grows as the height falls, so ``K_p > 0`` is a spring pushing the vehicle back up;
the thrust gain grows by ``k``. With ``k_hat = k_p`` the compensation makes ``gain = 1``
exactly and ``K_hat = K_p``: it cancels the gain change, and the stiffness only partly,
because ``K_p`` acts on the continuous height while ``K_hat`` acts on the sampled height
through the zero-order hold. ``dk/dh`` is a finite difference (`FD_STEP`, central; forward
where the central one straddles the cap `ground_effect.Z_OVER_R_MIN`, i.e. the steeper
side) of `ground_effect`'s functions, not a second copy of their formulas (tested against
the analytic derivative of Cheeseman-Bennett). Below the cap the model holds ``k``, so
``K_p = 0`` there.

**The z loop at each height** (`z_loop`): the continuous 15-state model
(`quadmodel.model.linear.continuous`) with ``-K_p / m`` added in the ``v3``-``z`` entry,
sampled with ``control.c2d`` (ZOH at ``p.T``); the controller is the printed LQ design's
(observer, ``Ks``, ``Ki`` and the integrator of `quadmodel.control.closedloop.Loop`'s
`Blocks`, so the observer keeps its out-of-ground-effect model) with the ground-effect gain
and ``K_hat`` on its collective output. Broken at the plant's ``F_z`` input with the other
three inputs closed, like `Loop.loop_at_input` (which it equals out of ground effect,
tested), and reduced with ``control.minreal`` to the z channel (5 states: z, v3, their
estimates and the z integrator). Margins (`descent_margins`) by
``control.stability_margins`` on that reduced loop, cross-checked in the tests against the
project's independent scan `quadmodel.model.linear.margins` (python-control's margins are
wrong on the unreduced 34-state loops, `/work/shared/notes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from quadmodel.memo import memo
from quadmodel.control.closedloop import Loop
from quadmodel.control.pid import STICK_LIMIT  # Table 1.1's +-100, also eq. A.4's stick range
from quadmodel.errors import QuadmodelError
from quadmodel.model import forces, ground_effect, linear
from quadmodel.model.parameters import Parameters, parameters_or_default

__all__ = ["DescentError", "DEFAULT_HEIGHTS", "FD_STEP", "STICK_LIMIT", "multiplier",
           "multiplier_slope", "VerticalLinearisation", "linearise", "z_loop",
           "descent_margins", "feedforward_stick"]

#: Rotor clearances [m] of `descent_margins`: 0.05 m (the cap, 0.5 R) to 1 m (10 R).
DEFAULT_HEIGHTS = (0.05, 0.06, 0.075, 0.1, 0.12, 0.15, 0.2, 0.3, 0.5, 1.0)
#: Step [m] of the finite difference dk/dh (k is smooth above the cap; ~1e-9 error).
FD_STEP = 1e-6
#: Newton steps of `feedforward_stick` after the table guess (the guess is within ~1e-6
#: stick of the root; two steps reach rounding, tested).
NEWTON_STEPS = 2
_TABLE_POINTS = 4001
_F_Z = linear.INPUT_NAMES.index("F_z")


class DescentError(QuadmodelError):
    """A height, stick, model or parameter set the descent compensation cannot use."""


def _params(p) -> Parameters:
    return parameters_or_default(p, "p", DescentError)


def _model(model) -> str:
    if model not in ground_effect.MODELS:
        raise DescentError(f"model must be one of {', '.join(ground_effect.MODELS)}, got "
                           f"{model!r}")
    return model


def _heights(h) -> np.ndarray:
    try:
        h = np.asarray(h, dtype=float)
    except (TypeError, ValueError):
        raise DescentError(f"height h must be numbers [m], got {h!r}") from None
    if not np.all(np.isfinite(h)):
        raise DescentError(f"height h must be finite [m], got {h!r}")
    if np.any(h <= 0):
        raise DescentError(f"height h must be > 0 [m] (rotor clearance above the pad), got "
                           f"min {h.min():g}: a rotor at the surface is contact, detect it "
                           "first")
    return h


@memo(32)
def _geometry(p: Parameters) -> ground_effect.RotorGeometry:
    return ground_effect.rotor_geometry(p)


def _k(h: np.ndarray, p: Parameters, model: str) -> np.ndarray:
    g = _geometry(p)
    if model == "cheeseman_bennett":
        return ground_effect.cheeseman_bennett(h, g.R)
    return ground_effect.sanchez_cuevas(h, g.R, g.d, g.b, g.K_b)


def multiplier(h, p: Parameters | None = None, model: str = "cheeseman_bennett"):
    """``k(h) = T_IGE / T_OGE`` [-] at rotor clearance `h` [m] (scalar or array) by
    `ground_effect`'s `model`, held below the cap ``Z_OVER_R_MIN R``."""
    return _k(_heights(h), _params(p), _model(model))


def multiplier_slope(h, p: Parameters | None = None, model: str = "cheeseman_bennett"):
    """``dk/dh`` [1/m] (<= 0) at `h` [m]: central difference of step `FD_STEP` of
    `multiplier`, forward (the steep side) where the central one straddles the cap; 0 below
    the cap, where the model holds ``k``."""
    p, model, h = _params(p), _model(model), _heights(h)
    cap = ground_effect.Z_OVER_R_MIN * _geometry(p).R
    d = FD_STEP
    lo = np.where(h - d < cap, h, h - d)       # forward difference next to the cap
    return (_k(h + d, p, model) - _k(lo, p, model)) / (h + d - lo)


@dataclass(frozen=True)
class VerticalLinearisation:
    """The linearised collective at rotor clearance `h` [m] (module docstring): plant
    multiplier `k` and its model's `dk_dh` [1/m], compensation multiplier `k_hat` (1 without
    compensation), force `gain` [-] from commanded to actual ``F_z``, plant `stiffness`
    ``K_p`` [N/m], compensation stiffness `stiffness_hat` ``K_hat`` [N/m], the controller's
    equilibrium stick `S_0` and the rotors' `S_ff0` [stick units]."""

    h: float
    k: float
    dk_dh: float
    k_hat: float
    gain: float
    stiffness: float
    stiffness_hat: float
    S_0: float
    S_ff0: float


def linearise(h: float, p: Parameters | None = None, model: str = "cheeseman_bennett",
              compensated: bool = False, plant_model: str | None = None
              ) -> VerticalLinearisation:
    """`VerticalLinearisation` at one clearance `h` [m]: the plant flies `plant_model`
    (default `model`), the feed-forward (with `compensated`) divides by `model`'s
    multiplier at the measured height."""
    p, model = _params(p), _model(model)
    plant_model = model if plant_model is None else _model(plant_model)
    h_arr = _heights(h)
    if h_arr.ndim:
        raise DescentError(f"linearise takes one height, got shape {h_arr.shape}")
    h = float(h_arr)
    k_p = float(multiplier(h, p, plant_model))
    dk_p = float(multiplier_slope(h, p, plant_model))
    if compensated:
        k_hat = float(multiplier(h, p, model))
        dk_hat = float(multiplier_slope(h, p, model))
    else:
        k_hat, dk_hat = 1.0, 0.0
    mg = p.hover_force
    try:
        S_ff0 = forces.stick_for_thrust(mg / k_p, p)
        S_0 = forces.stick_for_thrust(mg * k_hat / k_p, p)
    except ValueError as e:
        raise DescentError(f"no hover stick at h = {h:g} m: {e}") from None
    slope = float(forces.thrust_slope(forces.hover_stick(p), p))
    gain = (k_p / k_hat) * float(forces.thrust_slope(S_0, p)) / slope
    return VerticalLinearisation(h=h, k=k_p, dk_dh=dk_p, k_hat=k_hat, gain=gain,
                                 stiffness=-dk_p * mg / k_p, stiffness_hat=-dk_hat * mg / k_hat,
                                 S_0=S_0, S_ff0=S_ff0)


def _controller(loop: Loop, lin: VerticalLinearisation) -> ct.StateSpace:
    """The LQ controller of `loop` (observer ``x_hat``, integrators ``x_i``; r = 0) from the
    measurements to what the plant gets: the collective scaled by `gain`, plus ``K_hat z_m``
    (eq. 11.26, 11.57 with ``u = -Ks x_hat - Ki x_i``)."""
    b = loop.blocks
    n, ni = b.Phi.shape[0], b.H_i.shape[0]
    A = np.block([[b.Phi - b.L @ b.H - b.Gamma @ b.Ks, -b.Gamma @ b.Ki],
                  [np.zeros((ni, n)), b.a * np.eye(ni)]])
    B = np.vstack([b.L, -b.g * b.H_i])
    scale = np.eye(b.Gamma.shape[1])
    scale[_F_Z, _F_Z] = lin.gain
    D = np.zeros((b.Gamma.shape[1], b.H.shape[0]))
    D[_F_Z, linear.OUTPUT_NAMES.index("z")] = lin.stiffness_hat
    return ct.ss(A, B, scale @ np.hstack([-b.Ks, -b.Ki]), D, b.T)


def _plant(p: Parameters, lin: VerticalLinearisation) -> ct.StateSpace:
    cont = linear.continuous(p)
    A = np.array(cont.A, dtype=float)
    i = linear.STATE_NAMES.index
    A[i("v3"), i("z")] -= lin.stiffness / p.m      # the spring acts continuously
    return ct.c2d(ct.ss(A, cont.B, cont.C, 0), p.T, method="zoh")


def z_loop(h: float, p: Parameters | None = None, design=None,
           model: str = "cheeseman_bennett", compensated: bool = False,
           plant_model: str | None = None, reduce: bool = True) -> ct.StateSpace:
    """The loop ``L = -(F_z returned / F_z injected)`` at the plant's ``F_z`` input at rotor
    clearance `h` [m], the other three inputs closed (negative-feedback convention, as
    `Loop.loop_at_input`), for LQ `design` (default ``lq.design(p)``); `reduce` gives the
    minimal z channel (``control.minreal``, tol 1e-10), else the 34-state loop."""
    p = _params(p)
    lin = linearise(h, p, model, compensated, plant_model)
    loop = Loop(p, design)
    plant = _plant(p, lin)
    returned = ct.series(plant, _controller(loop, lin))          # u_plant -> u_returned
    others = np.eye(len(linear.INPUT_NAMES))
    others[_F_Z, _F_Z] = 0.0
    # Closing the other inputs: u = v + E u_returned, i.e. negative feedback of -returned.
    closed = ct.feedback(-returned, ct.ss([], [], [], others, p.T))
    L = ct.ss(closed.A, closed.B[:, [_F_Z]], closed.C[[_F_Z], :], closed.D[_F_Z, _F_Z], p.T,
              inputs=["F_z_plant"], outputs=["F_z_returned"], name="L_F_z_descent")
    return ct.minreal(L, tol=1e-10, verbose=False) if reduce else L


def _db(x: float) -> float:
    return float(20 * np.log10(x)) if 0 < x < np.inf else (np.inf if x == np.inf else -np.inf)


def _damping(poles: np.ndarray, T: float) -> np.ndarray:
    s = np.log(poles.astype(complex)) / T
    return -s.real / np.abs(s)


def descent_margins(p: Parameters | None = None, heights=DEFAULT_HEIGHTS,
                    model: str = "cheeseman_bennett", compensated: bool = False, *,
                    design=None, plant_model: str | None = None):
    """Per rotor clearance in `heights` [m], the z loop of `z_loop` at the plant's ``F_z``
    input, as a ``pandas.DataFrame``: ``h`` [m], ``h_over_R`` [-], ``k`` and ``k_hat`` [-],
    ``gain`` [-], ``stiffness`` ``K_p`` [N/m], ``gm_db`` (upper gain margin, the smallest
    destabilising factor > 1), ``gm_low_db`` (lower: the loop is conditionally stable, the
    largest destabilising factor < 1), ``pm_deg`` (at the crossover ``w_gc`` [rad/s]),
    ``w_pc`` [rad/s], ``worst_damping`` [-] of the z channel's closed-loop poles (``s = ln(z)
    / T``) and ``stable``. Margins by ``control.stability_margins`` on the reduced loop."""
    import pandas as pd

    p, model = _params(p), _model(model)
    h_all = _heights(heights)
    if h_all.ndim != 1 or h_all.size == 0:
        raise DescentError(f"heights must be a non-empty 1-D sequence [m], got shape "
                           f"{h_all.shape}")
    R = _geometry(p).R
    rows = []
    for h in h_all:
        lin = linearise(float(h), p, model, compensated, plant_model)
        L = z_loop(float(h), p, design, model, compensated, plant_model)
        gm, pm, _, wpc, wgc, _ = ct.stability_margins(L, returnall=True, method="frd")
        gm, pm, wpc, wgc = (np.asarray(a, dtype=float) for a in (gm, pm, wpc, wgc))
        up, low = gm > 1, (gm < 1) & (gm > 0)
        j = int(np.argmin(np.abs(pm))) if pm.size else None
        poles = ct.poles(ct.feedback(L, 1))
        zeta = _damping(poles, p.T)
        rows.append(dict(
            h=float(h), h_over_R=float(h) / R, k=lin.k, k_hat=lin.k_hat, gain=lin.gain,
            stiffness=lin.stiffness,
            gm_db=_db(gm[up].min()) if up.any() else np.inf,
            w_pc=float(wpc[up][np.argmin(gm[up])]) if up.any() else np.nan,
            gm_low_db=_db(gm[low].max()) if low.any() else -np.inf,
            pm_deg=float(pm[j]) if j is not None else np.inf,
            w_gc=float(wgc[j]) if j is not None else np.nan,
            worst_damping=float(zeta.min()), stable=bool(np.all(np.abs(poles) < 1))))
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class _StickTable:
    S: np.ndarray       # increasing thrust order (stick decreasing)
    thrust: np.ndarray
    S_low: float        # the monotone branch is [S_low, STICK_LIMIT]


@memo(32)
def _stick_table(p: Parameters) -> _StickTable:
    """Eq. A.4 on its monotone branch: thrust falls with the stick from the maximum-thrust
    stick (a stationary point just above -100 for the default polynomial) to +100."""
    stationary = np.roots([3 * p.c3, 2 * p.c2, p.c1])
    stationary = stationary[np.isreal(stationary)].real
    inside = stationary[(stationary > -STICK_LIMIT) & (stationary < STICK_LIMIT)]
    low = float(inside.max()) if inside.size else -STICK_LIMIT
    S = np.linspace(STICK_LIMIT, low, _TABLE_POINTS)
    thrust = forces.thrust(S, p)
    if np.any(np.diff(thrust) <= 0):
        raise DescentError("the thrust polynomial (c0-c3) is not monotone on the stick "
                           "range; the feed-forward cannot invert it")
    return _StickTable(S, thrust, low)


def feedforward_stick(S_col, h, p: Parameters | None = None,
                      model: str = "cheeseman_bennett") -> np.ndarray:
    """The collective stick whose thrust is ``T(S_col) / k(h)`` [stick units]: `S_col` the
    controller's stick (clipped to +-`STICK_LIMIT`), `h` the measured rotor clearance [m]
    (clipped at the model's cap by `multiplier`), ``T`` eq. A.4. Broadcasts `S_col` and `h`
    (numpy, no Python loop: a table guess and `NEWTON_STEPS` Newton steps). Where
    ``T(S_col)/k`` is below the thrust at +100 the result is clipped to +100."""
    p, model = _params(p), _model(model)
    h = _heights(h)
    S = np.asarray(S_col, dtype=float)
    if not np.all(np.isfinite(S)):
        raise DescentError(f"S_col must be finite stick values, got {S_col!r}")
    S = np.clip(S, -STICK_LIMIT, STICK_LIMIT)
    table = _stick_table(p)
    target = forces.thrust(S, p) / _k(h, p, model)
    target = np.clip(target, table.thrust[0], table.thrust[-1])
    s = np.interp(target, table.thrust, table.S)
    for _ in range(NEWTON_STEPS):
        slope = forces.thrust_slope(s, p)
        step = np.divide(forces.thrust(s, p) - target, slope, out=np.zeros_like(s),
                         where=slope < -1e-12)
        s = np.clip(s - step, table.S_low, STICK_LIMIT)
    return s
