"""The LQ design panel of notebook 11 (ch. 11.8): a design from a few weights, its responses,
stick commands, poles and time constants, one figure, and the matching ``--set`` arguments.

A design is five `Knobs`: the error weights ``q1e_xy`` (x and y together), ``q1e_z`` and
``q1e_psi`` (eq. 11.54), a common factor ``q2_scale`` on the input weights ``Q2`` and the
observer speed ``p_scale`` (Algorithm 2). `design` computes ``Ks, Kr`` as the report did
(Algorithm 1 with its stopping rule, `lq.algorithm_1_reference`), so at the report's knobs
the panel shows eq. 11.56's gains (``Ks[S_theta, x] = -66.77``), not the DARE solution
0.013 away. `evaluate` gives the closed loop of `quadmodel.control.closedloop` (observer,
forward-Euler integrators) responding to unit steps in x and z, the stick commands they
need (Table 1.1's +-100 limits), an input disturbance on the pitch stick (the observer
cancels from r to y, so only a disturbance shows its speed), the closed-loop poles and
their time constants ``tau = -T / ln|z|``. `draw` puts one evaluation on fixed axes over a
grey reference (the report's design); `panel` wires it to ipywidgets (needs a live kernel).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import control as ct
import numpy as np

from quadmodel.control import closedloop, lq
from quadmodel.control.pid import STICK_LIMIT  # Table 1.1's +-100, one definition
from quadmodel.errors import QuadmodelError
from quadmodel.model import forces, linear, spectrum
from quadmodel.model.parameters import Parameters, finite_number

__all__ = ["STICK_LIMIT", "DISTURBANCE", "HORIZON", "DesignPanelError", "Knobs", "report_knobs",
           "grid", "parameters", "design", "Evaluation", "evaluate", "time_constants",
           "set_arguments", "draw", "panel"]

#: Step disturbance added to the pitch stick [stick units]: a trim offset of 10 % of range.
DISTURBANCE = 10.0
#: Length of the simulated responses [s].
HORIZON = 8.0
#: Significant digits the panel's ``Q2`` keeps, so that ``--set`` reproduces it exactly.
Q2_DIGITS = 5


class DesignPanelError(QuadmodelError):
    """Knobs the design panel cannot use (non-finite or non-positive weights, ...)."""


@dataclass(frozen=True)
class Knobs:
    """The panel's design choices: error weights [1/m^2, 1/rad^2] (eq. 11.54), the factor on
    every input weight ``Q2`` [-] and the observer speed ``p_scale`` [-] (Algorithm 2)."""

    q1e_xy: float
    q1e_z: float
    q1e_psi: float
    q2_scale: float = 1.0
    p_scale: float = 4.0

    def __post_init__(self) -> None:
        for f in fields(self):      # stored as floats: "7" or True is no knob
            object.__setattr__(self, f.name, finite_number(
                getattr(self, f.name), f"knob {f.name}", DesignPanelError, positive=True))
        if self.p_scale <= 1:
            raise DesignPanelError(f"knob p_scale must be > 1 (observer faster than the "
                                   f"plant), got {self.p_scale!r}")


def report_knobs(base: Parameters | None = None) -> Knobs:
    """The knobs of the report's design (eq. 11.54, the inverse-LQ ``Q2``, Algorithm 2's
    four times faster observer) as stored in `base` (default parameters)."""
    p = base or Parameters()
    if p.q1e_x != p.q1e_y:
        raise DesignPanelError(f"the panel has one x-y weight; base has q1e_x = {p.q1e_x} and "
                               f"q1e_y = {p.q1e_y}")
    return Knobs(p.q1e_x, p.q1e_z, p.q1e_psi, 1.0, p.p_scale)


def grid(start: float, low: float, high: float, points: int = 31, *,
         log: bool = True) -> tuple[float, ...]:
    """Slider positions from `low` to `high` (geometric with `log`, else even), rounded to
    three significant digits, with `start` included exactly: a slider on this grid opens at
    `start` (a `FloatLogSlider` snaps 7.0 to 6.31)."""
    if not low <= start <= high or (log and low <= 0):
        raise DesignPanelError(f"start {start!r} must lie in [{low!r}, {high!r}]"
                               + (" with low > 0" if log else ""))
    raw = np.geomspace(low, high, points) if log else np.linspace(low, high, points)
    values = {float(f"{v:.3g}") for v in raw} | {float(start)}
    return tuple(sorted(values))


def _round(x: float, digits: int = Q2_DIGITS) -> float:
    return float(f"{x:.{digits}g}")


def parameters(knobs: Knobs, base: Parameters | None = None) -> Parameters:
    """`base` (default parameters) with the weights and observer speed of `knobs`; each
    ``Q2`` entry is ``base``'s times ``q2_scale``, kept to `Q2_DIGITS` significant digits."""
    p = base or Parameters()
    s = knobs.q2_scale
    return p.replace(q1e_x=knobs.q1e_xy, q1e_y=knobs.q1e_xy, q1e_z=knobs.q1e_z,
                     q1e_psi=knobs.q1e_psi, p_scale=knobs.p_scale,
                     q2_phi=_round(p.q2_phi * s), q2_theta=_round(p.q2_theta * s),
                     q2_z=_round(p.q2_z * s), q2_psi=_round(p.q2_psi * s))


def design(p: Parameters) -> lq.Design:
    """The ch. 11 design for `p` with ``Ks, Kr`` from Algorithm 1 as the report computed
    them (`lq.algorithm_1_reference`); ``Ki`` (eq. 11.71) and the observer (Algorithm 2,
    ``p.p_scale``) as `lq.design`."""
    disc = linear.discrete(p)
    Q1e, Q2, Ki = lq.weights(p)
    ref = lq.algorithm_1_reference(disc, Q2, Q1e)
    poles = lq.observer_poles(disc, p.p_scale)
    L = lq.observer_gain(disc, poles)
    return lq.Design(Q1e, Q2, ref.Ks, ref.Kr, Ki, L, poles, ref.closed_loop_poles)


def time_constants(poles, T: float) -> np.ndarray:
    """``tau = -T / ln|z|`` [s] of discrete poles `poles` (sample time `T` [s]), sorted
    slowest first; a pole on or outside the unit circle gives ``inf``."""
    r = np.abs(np.asarray(poles, dtype=complex))
    with np.errstate(divide="ignore"):
        tau = np.where(r < 1, -T / np.log(np.where(r < 1, r, 0.5)), np.inf)
    return np.sort(tau)[::-1]


@dataclass(frozen=True)
class Evaluation:
    """One design and its responses on the time grid `t` [s]:

    * ``x``, ``z`` [m]: unit steps r_x -> x and r_z -> z;
    * ``S_theta`` (during the x step) and ``S_col`` (during the z step, the collective stick
      ``S_hover - F_z / slope`` of `LQController`) [stick units], against `STICK_LIMIT`;
    * ``x_disturbed`` [m]: x after a `DISTURBANCE` step on the pitch stick at t = 0;
    * ``regulator_poles`` (plant with true-state feedback and integrators),
      ``observer_poles`` (eig of Phi - L H) and their time constants [s];
    * ``stick_noise`` [stick units]: the stationary RMS of ``S_phi, S_theta, S_col, S_psi``
      that white Vicon noise of variance ``p.vicon_variance`` on all six measurements (ch.
      5.2) causes: a faster observer (larger ``L``) passes more of it to the sticks."""

    knobs: Knobs
    p: Parameters
    design: lq.Design
    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    S_theta: np.ndarray
    S_col: np.ndarray
    x_disturbed: np.ndarray
    regulator_poles: np.ndarray
    observer_poles: np.ndarray
    stick_noise: np.ndarray

    @property
    def tau_regulator(self) -> np.ndarray:
        return time_constants(self.regulator_poles, self.p.T)

    @property
    def tau_observer(self) -> np.ndarray:
        return time_constants(self.observer_poles, self.p.T)

    def summary(self) -> dict[str, float]:
        """Gains and time constants for a one-line readout."""
        K = self.design.Ks
        return {"Ks[S_theta, x]": K[1, 0], "Ks[F_z, z]": K[2, 2],
                "slowest regulator tau [s]": self.tau_regulator[0],
                "slowest observer tau [s]": self.tau_observer[0],
                "peak |S_theta| [stick]": np.abs(self.S_theta).max(),
                "peak |S_col| [stick]": np.abs(self.S_col).max(),
                "S_theta noise RMS [stick]": self.stick_noise[1]}


def evaluate(knobs: Knobs, base: Parameters | None = None, horizon: float = HORIZON
             ) -> Evaluation:
    """Design from `knobs` on `base` and simulate its closed loop (linear, observer and
    forward-Euler integrators, ``closedloop.Loop(..., "intended")``) for `horizon` s."""
    finite_number(horizon, "horizon [s]", DesignPanelError, positive=True)
    p = parameters(knobs, base)
    d = design(p)
    loop = closedloop.Loop(p, d, "intended")
    cl = loop.closed_loop(disturbance=True)
    t = np.arange(0.0, horizon, p.T)
    u = np.zeros((len(cl.input_labels), len(t)))
    out = {}
    for name, column in (("x", "r_x"), ("z", "r_z"), ("d", "d_S_theta")):
        u[:] = 0.0
        u[cl.input_labels.index(column)] = DISTURBANCE if name == "d" else 1.0
        out[name] = ct.forced_response(cl, t, u).outputs
    row = cl.output_labels.index
    s_hover = forces.hover_stick(p)
    slope = forces.thrust_slope(s_hover, p)
    noise = _stick_noise(cl, loop.blocks, p.vicon_variance)
    noise[2] /= abs(slope)
    b = loop.blocks
    return Evaluation(knobs, p, d, t, *(np.asarray(v, dtype=float) for v in (
        out["x"][row("x")], out["z"][row("z")], out["x"][row("S_theta")],
        s_hover - out["z"][row("F_z")] / slope, out["d"][row("x")])),
        spectrum.eigenvalues(closedloop.regulator_matrix(b)),
        spectrum.eigenvalues(b.Phi - b.L @ b.H), noise)


def _stick_noise(cl: ct.StateSpace, b: closedloop.Blocks, variance: float) -> np.ndarray:
    """Stationary RMS of the commanded inputs (``F_z`` in N) for white noise of `variance`
    on every measurement: it enters the observer through ``L`` and the integrators through
    ``-g H_i`` (`closedloop`'s state order: plant, observer, integrators)."""
    n, m = b.Phi.shape[0], b.H.shape[0]
    Bn = np.vstack([np.zeros((n, m)), b.L, -b.g * b.H_i])
    # The two integrators' slowest modes are nearly at z = 1: the noise variance of the
    # sticks is finite (they see the integrator through -Ki only), dlyap solves it directly.
    Q = variance * Bn @ Bn.T
    P = ct.dlyap(cl.A, (Q + Q.T) / 2)
    Cu = cl.C[m:]
    return np.sqrt(np.clip(np.diag(Cu @ P @ Cu.T), 0, None))


def set_arguments(knobs: Knobs, base: Parameters | None = None) -> list[str]:
    """``["--set", "q1e_x=7.0", ...]``: the command-line overrides that give the panel's
    parameters (every weight and the observer speed, exact: ``repr`` of each float), for
    ``python -m quadmodel scorecard|export|land``."""
    p = parameters(knobs, base)
    names = ("q1e_x", "q1e_y", "q1e_z", "q1e_psi", "q2_phi", "q2_theta", "q2_z", "q2_psi",
             "p_scale")
    out: list[str] = []
    for n in names:
        out += ["--set", f"{n}={getattr(p, n)!r}"]
    return out


# --- drawing -----------------------------------------------------------------------------

def _limits(values: np.ndarray, pad: float = 0.35) -> tuple[float, float]:
    lo, hi = float(np.min(values)), float(np.max(values))
    span = hi - lo or 1.0
    return lo - pad * span, hi + pad * span


def draw(ev: Evaluation, reference: Evaluation | None = None, fig=None):
    """The panel's figure: steps in x and z, the stick commands with +-`STICK_LIMIT`, the
    pitch-stick disturbance, the closed-loop poles in the z-plane and their time constants.
    `reference` (default: `ev` itself) is drawn in grey and fixes every axis, so the axes
    do not move when the design changes."""
    import matplotlib.pyplot as plt

    ref = reference or ev
    fig = fig or plt.figure(figsize=(9.0, 6.2))
    ax = fig.subplots(2, 3).ravel()
    grey = dict(color="0.6", lw=2.4, alpha=0.8)
    panels = ((ax[0], "x", "x step: x [m]"), (ax[1], "z", "z step: z [m]"),
              (ax[3], "x_disturbed", f"x after {DISTURBANCE:g} on S_theta [m]"))
    for a, name, label in panels:
        a.plot(ref.t, getattr(ref, name), **grey, label="report")
        a.plot(ev.t, getattr(ev, name), color="C0", label="panel")
        a.set_ylim(*_limits(getattr(ref, name)))
        a.set_xlim(0, ref.t[-1])
        a.set_ylabel(label)
    ax[0].legend(loc="lower right")
    ax[3].text(0.98, 0.95, f"S_theta noise RMS {ev.stick_noise[1]:.0f}\n"
               f"(report {ref.stick_noise[1]:.0f})", transform=ax[3].transAxes, ha="right",
               va="top", fontsize=8)
    a = ax[2]
    for name, c in (("S_theta", "C1"), ("S_col", "C2")):
        a.plot(ref.t, getattr(ref, name), **grey)
        a.plot(ev.t, getattr(ev, name), color=c, label=name)
    for s in (-STICK_LIMIT, STICK_LIMIT):
        a.axhline(s, color="tab:red", ls="--", lw=1)
    a.set_ylim(-1.3 * STICK_LIMIT, 1.3 * STICK_LIMIT)
    a.set_xlim(0, 2.0)
    a.set_ylabel("stick [-]")
    a.legend(loc="lower right", ncol=2)
    for a in (ax[0], ax[1], ax[2], ax[3]):
        a.set_xlabel("time [s]")
    a = ax[4]
    theta = np.linspace(0, 2 * np.pi, 200)
    a.plot(np.cos(theta), np.sin(theta), color="k", lw=0.8)
    # The reference in grey without legend entries, then the design in colour.
    for e, (c_reg, c_obs), labelled in ((ref, ("0.6", "0.6"), False), (ev, ("C0", "C3"), True)):
        a.plot(e.regulator_poles.real, e.regulator_poles.imag, "x", ms=7, color=c_reg,
               label="regulator" if labelled else None)
        a.plot(e.observer_poles.real, e.observer_poles.imag, "o", mfc="none", ms=6,
               color=c_obs, label="observer" if labelled else None)
    a.set_xlim(-1.1, 1.1)
    a.set_ylim(-1.1, 1.1)
    a.set_aspect("equal")
    a.set_xlabel("Re z")
    a.set_ylabel("Im z")
    a.legend(loc="lower left", fontsize=8)
    a = ax[5]
    for k, (e, (c_reg, c_obs)) in enumerate(((ref, ("0.6", "0.6")), (ev, ("C0", "C3")))):
        a.plot(e.tau_regulator, np.full(e.tau_regulator.size, 1 + 0.15 * (k - 0.5)), "x",
               color=c_reg)
        a.plot(e.tau_observer, np.full(e.tau_observer.size, 0 + 0.15 * (k - 0.5)), "o",
               mfc="none", color=c_obs)
    a.set_xscale("log")
    a.set_xlim(1e-3, 1e2)
    a.set_ylim(-0.6, 1.6)
    a.set_yticks([0, 1], ["observer", "regulator"])
    a.set_xlabel("time constant τ [s]")
    # Fixed spacing: tight_layout would measure every label again on each update.
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.97, wspace=0.42,
                        hspace=0.32)
    return fig


# --- the live panel ----------------------------------------------------------------------

def panel(base: Parameters | None = None):
    """The interactive panel (ipywidgets): sliders on grids that hold the report's knobs
    exactly, updating on release; buttons "reset to report", "margins" (the loop-at-a-time
    robustness table at the plant input, on demand: about 1-2 s) and "export" (prints the
    ``--set`` arguments). One update takes about 0.4 s (``benchmarks/bench_design_panel.py``).
    Returns the widget to display."""
    import ipywidgets as widgets
    import matplotlib.pyplot as plt
    from IPython.display import display

    start = report_knobs(base)
    reference = evaluate(start, base)
    specs = {"q1e_xy": ("Q1e x, y", grid(start.q1e_xy, 0.1, 100.0)),
             "q1e_z": ("Q1e z", grid(start.q1e_z, 0.1, 100.0)),
             "q1e_psi": ("Q1e ψ", grid(start.q1e_psi, 0.1, 100.0)),
             "q2_scale": ("Q2 ×", grid(start.q2_scale, 0.01, 100.0, 41)),
             "p_scale": ("p_scale", grid(start.p_scale, 1.5, 8.0, 27, log=False))}
    sliders = {k: widgets.SelectionSlider(options=v, value=getattr(start, k), description=d,
                                          continuous_update=False)
               for k, (d, v) in specs.items()}
    buttons = {k: widgets.Button(description=k) for k in ("reset to report", "margins",
                                                           "export")}
    plot, text = widgets.Output(), widgets.Output()
    state = {"ev": reference}

    def knobs() -> Knobs:
        return Knobs(**{k: s.value for k, s in sliders.items()})

    def update(_=None) -> None:
        ev = evaluate(knobs(), base)
        state["ev"] = ev
        with plot:
            plot.clear_output(wait=True)
            fig = draw(ev, reference)
            display(fig)
            plt.close(fig)
        with text:
            text.clear_output()
            s = "   ".join(f"{k} = {v:.4g}" for k, v in ev.summary().items())
            print(s)

    def reset(_) -> None:
        for k, s in sliders.items():
            s.unobserve(update, "value")
            s.value = getattr(start, k)
            s.observe(update, "value")
        update()

    def margins(_) -> None:
        ev = state["ev"]
        table = closedloop.Loop(ev.p, ev.design).robustness_table()
        with text:
            display(table[["loop", "gm_db", "gm_low_db", "pm_deg", "disk_alpha"]].round(2))

    def export(_) -> None:
        with text:
            print("python -m quadmodel scorecard " + " ".join(set_arguments(knobs(), base)))

    for s in sliders.values():
        s.observe(update, "value")
    for name, f in (("reset to report", reset), ("margins", margins), ("export", export)):
        buttons[name].on_click(f)
    update()
    return widgets.VBox([widgets.HBox(list(sliders.values())[:3]),
                         widgets.HBox(list(sliders.values())[3:] + list(buttons.values())),
                         plot, text])

