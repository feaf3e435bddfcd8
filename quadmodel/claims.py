"""The computed side of every printed claim: one function per entry of ``data/published.toml``.

Each function takes the parameters and returns a `Computed`: the value the package computes
for the entry, and the tolerance that the computed side adds to the entry's stated one (the
rounding of the report's own printed inputs propagated into the result, or, on entries
flagged ``widened``, the uncertainty their ``tolerance_basis`` names). `COMPUTE` maps entry
ids to these functions; `quadmodel.scorecard` joins them with the printed values and gives
the verdicts. The claims the studies of ch. 14-16 answer are in `quadmodel.study_claims`
(`COMPUTE` includes them). Nothing here reads a printed result to compute with it.
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np
import pandas as pd
from scipy import stats
from scipy.optimize import linear_sum_assignment

from quadmodel.memo import memo
from quadmodel.model import calibration, forces, linear, spectrum
from quadmodel.control import closedloop, loop_metrics, lq
from quadmodel.identification import experiments, sysid
from quadmodel.model.parameters import Parameters
from quadmodel.published import DATA
from quadmodel import study_claims
from quadmodel.computed import Computed
from quadmodel.study_claims import LANDING_GOALS, LANDING_RESULTS, flight_entry_id

__all__ = ["Computed", "match_sets", "rounding_envelope", "SYNTHETIC", "ON_UNIT_CIRCLE",
           "YAW_SCHEDULED", "flight_entry_id", "LANDING_GOALS", "LANDING_RESULTS", "COMPUTE"]


# --- helpers ------------------------------------------------------------------------------

def match_sets(published, computed) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one pairing of two equal-length sets (complex allowed); returns the
    computed values reordered to the published order and the absolute differences."""
    pub = np.asarray(published, dtype=complex)
    com = np.asarray(computed, dtype=complex)
    cost = np.abs(pub[:, None] - com[None, :])
    rows, cols = linear_sum_assignment(cost)
    order = np.empty(len(pub), dtype=int)
    order[rows] = cols
    return com[order], cost[rows, cols][np.argsort(rows)]


def rounding_envelope(fn: Callable[[Parameters], np.ndarray], p: Parameters,
                      half_widths: dict[str, float]) -> np.ndarray:
    """Largest change of each output of `fn` over the corners of the box ``p ± half_widths``
    (the rounding of printed inputs); set-valued outputs are paired by `match_sets`."""
    nominal = np.asarray(fn(p))
    spread = np.zeros(nominal.shape)
    names = list(half_widths)
    for signs in itertools.product((-1.0, 1.0), repeat=len(names)):
        q = p.replace(**{n: getattr(p, n) + s * half_widths[n] for n, s in zip(names, signs)})
        paired, diff = match_sets(nominal, fn(q))
        spread = np.maximum(spread, diff)
    return spread


_TF_ROUNDING = {"phi": {"a1_phi": 0.005, "a0_phi": 0.05},
                "theta": {"a1_theta": 0.005, "a0_theta": 0.05},
                "psi": {"a1_psi": 0.005, "a0_psi": 0.05}}
#: Half a unit in the last digit of Table A.1's masses (printed to 0.1 g, in kg).
_TABLE_A1_ROUNDING = 0.00005
#: Half a unit in the last digit of Table A.2's force [N] and velocity [m/s] columns.
_TABLE_A2_ROUNDING = (0.00005, 0.005)


def _tf_poles(axis: str) -> Callable[[Parameters], np.ndarray]:
    return lambda q: spectrum.poles(linear.attitude_tf(axis, q))


def _real_if_close(values: np.ndarray) -> list:
    values = np.asarray(values)
    if np.all(np.abs(values.imag) < 1e-12):
        return values.real.tolist()
    return [complex(v) if abs(v.imag) > 1e-12 else float(v.real) for v in values]


# --- Appendix A.2, A.3 --------------------------------------------------------------------

def _delta_mass(p: Parameters) -> Computed:
    t = forces.load_table_a1()
    return Computed((t["initial_kg"] - t["scale_kg"]).round(10).tolist())


def _thrust_coefficient(k: int) -> Callable[[Parameters], Computed]:
    """Coefficient `k` of the eq. A.3 cubic; the fit is linear in the masses, so the
    rounding of Table A.1 propagates as ``sum |pinv(V)[k]| * 0.00005 kg * g``."""
    def compute(p: Parameters) -> Computed:
        t = forces.load_table_a1()
        stick = t.loc[t["measurement"] == 2, "rc_input"].to_numpy(dtype=float)
        sensitivity = np.abs(np.linalg.pinv(np.vander(stick, 4))).sum(axis=1)
        return Computed(float(forces.thrust_fit_from_table(2, p.g)[k]),
                        float(sensitivity[k] * _TABLE_A1_ROUNDING * p.g))
    return compute


def _ratio_rounding(t: pd.DataFrame, ratio: np.ndarray) -> np.ndarray:
    df, dv = _TABLE_A2_ROUNDING
    return np.abs(ratio) * (df / t["force_N"].abs() + dv / t["velocity_mps"].abs())


def _inflow_ratios(p: Parameters) -> Computed:
    t = forces.load_table_a2()
    ratio = forces.inflow_ratios(t)
    return Computed(ratio.tolist(), _ratio_rounding(t, ratio).tolist())


def _inflow_coefficient(p: Parameters) -> Computed:
    t = forces.load_table_a2()
    ratio = forces.inflow_ratios(t)
    return Computed(forces.inflow_coefficient(t), float(np.mean(_ratio_rounding(t, ratio))))


def _force_change(p: Parameters) -> Computed:
    t = forces.load_table_a2()
    slope = -float(forces.thrust_slope(forces.hover_stick(p), p))
    return Computed((t["step"] * slope).tolist())


def _if_in_model(p: Parameters) -> Computed:
    return Computed(calibration.infer_mass(p.T, margin_discrete=True).If)


# --- ch. 7, 8 -------------------------------------------------------------------------------

def _tf_rows(p: Parameters) -> tuple[np.ndarray, np.ndarray, Callable[[str], int]]:
    sys = linear.continuous(p)
    i = linear.STATE_NAMES.index
    return sys.A, sys.B, i


def _a_coefficients(p: Parameters) -> Computed:
    A, _, i = _tf_rows(p)
    return Computed([A[i(f"wd_{a}"), i(f"{s}_{a}")] for a in linear.AXES for s in ("w", "wd")])


def _b_coefficients(p: Parameters) -> Computed:
    _, B, i = _tf_rows(p)
    return Computed([B[i(f"wd_{a}"), linear.INPUT_NAMES.index(f"S_{a}")] for a in linear.AXES])


def _matrix_rows(p: Parameters) -> Computed:
    A, B, _ = _tf_rows(p)
    return Computed([A.shape[0], B.shape[0]])


def _tf_poles_entry(axis: str) -> Callable[[Parameters], Computed]:
    def compute(p: Parameters) -> Computed:
        poles = _tf_poles(axis)(p)
        env = rounding_envelope(_tf_poles(axis), p, _TF_ROUNDING[axis])
        return Computed(_real_if_close(poles), env.tolist())
    return compute


def _yaw_phase_10hz(p: Parameters) -> Computed:
    return Computed(linear.phase_at(linear.attitude_tf("psi", p), 2 * np.pi * 10.0))


def _discrete_poles(p: Parameters) -> np.ndarray:
    return spectrum.eigenvalues(linear.discrete(p).A)


def _discrete_poles_entry(p: Parameters) -> Computed:
    rounding = {k: v for box in _TF_ROUNDING.values() for k, v in box.items()}
    env = rounding_envelope(_discrete_poles, p, rounding)
    return Computed(_real_if_close(_discrete_poles(p)), env.tolist())


#: A pole counts as on the unit circle within this distance of |z| = 1. The integrator
#: chains (x <- v1 <- theta <- w_theta, ...) are Jordan blocks at z = 1, whose computed
#: eigenvalues may scatter by ~eps^(1/3); the nearest pole off the circle, the v3 pole
#: 0.9964 (eq. 11.30), is 36 times farther.
ON_UNIT_CIRCLE = 1e-4


def _unit_circle(p: Parameters) -> Computed:
    """Poles of Phi strictly inside the unit circle and on it (ch. 8.2.1)."""
    radius = np.abs(_discrete_poles(p))
    on = np.abs(radius - 1.0) <= ON_UNIT_CIRCLE
    return Computed([int(np.sum((radius < 1.0) & ~on)), int(np.sum(on))])


def _rank(which: int) -> Callable[[Parameters], Computed]:
    return lambda p: Computed(linear.ranks(linear.discrete(p))[which])


def _integrator_phase(p: Parameters) -> Computed:
    d = linear.discrete(p)
    w = 1.0
    angle = linear.phase_at(linear.subsystem(d, "S_phi", "phi"), w)
    rate = linear.phase_at(linear.attitude_tf("phi", p), w)
    return Computed(angle - rate)


def _pitch_phase(p: Parameters) -> Computed:
    d = linear.discrete(p)
    w = 1.0
    return Computed(linear.phase_at(linear.subsystem(d, "S_theta", "x"), w)
                    - linear.phase_at(linear.subsystem(d, "S_phi", "y"), w))


def _phase_margin(p: Parameters) -> Computed:
    return Computed(linear.margins(linear.subsystem(linear.discrete(p), "F_z", "z"))
                    .phase_margin)


# --- ch. 11 -------------------------------------------------------------------------------



@memo(8)
def _printed_gains(p: Parameters) -> tuple[tuple[lq.PrintedGain, ...], np.ndarray, np.ndarray]:
    """The 19 printed gains of eq. 11.55-11.56, ``[Ks Kr]`` by Algorithm 1 as the report ran
    it, and each gain's propagated rounding of the printed eq. 4.4-4.6 coefficients (the
    tolerance rule's input rounding)."""
    Q1e, Q2, _ = lq.weights(p)
    ref = lq.algorithm_1_reference(linear.discrete(p), Q2, Q1e)
    gains = lq.printed_gains()
    return gains, np.hstack([ref.Ks, ref.Kr]), lq.gain_input_rounding(p, np.diag(Q2), gains)


def _gain_entry(entry_id: str) -> Callable[[Parameters], Computed]:
    def compute(p: Parameters) -> Computed:
        gains, K, rounding = _printed_gains(p)
        mine = [k for k, g in enumerate(gains) if g.entry_id == entry_id]
        return Computed([float(K[gains[k].row, gains[k].column]) for k in mine],
                        [float(rounding[k]) for k in mine])
    return compute


def _observer_poles(p: Parameters) -> Computed:
    disc = linear.discrete(p)
    L = lq.design(p).L
    return Computed(_real_if_close(spectrum.eigenvalues(disc.A - L @ disc.C)))


def _observer_speed(p: Parameters) -> Computed:
    """How much faster the observer is than the fastest open-loop pole, in the s-domain:
    ``ln|z_observer| / ln|z_fastest|`` (``s = ln(z) / T``; T cancels), slowest and fastest
    observer pole. Algorithm 2 divides the z-plane pole by four, which is not the same."""
    disc = linear.discrete(p)
    observer = np.linalg.eigvals(disc.A - lq.design(p).L @ disc.C)
    fastest = np.max(-np.log(np.abs(_discrete_poles(p))))
    ratio = -np.log(np.abs(observer)) / fastest
    return Computed([float(ratio.min()), float(ratio.max())])


def _printed_L_poles(p: Parameters) -> Computed:
    L = pd.read_csv(DATA / "printed" / "eq_11_32_L.csv", header=None, comment="#").to_numpy()
    disc = linear.discrete(p)
    return Computed(_real_if_close(spectrum.eigenvalues(disc.A - L @ disc.C)))


# --- ch. 13 -------------------------------------------------------------------------------

def _cl_margin(axis: str, kind: str) -> Callable[[Parameters], Computed]:
    """The report's 'margins': of the closed loop r -> y itself, integrator as printed."""
    def compute(p: Parameters) -> Computed:
        m = closedloop.Loop(p, integrator="printed").margins(axis, "closed-loop")
        return Computed(m.phase_margin if kind == "pm" else loop_metrics.db(m.gain_margin))
    return compute


def _cutoff(p: Parameters) -> Computed:
    return Computed([loop_metrics.bandwidth(closedloop.Loop(p, integrator="printed").tracking(a))
                     for a in ("x", "y", "z")])


def _initial_phase(p: Parameters) -> Computed:
    loop = closedloop.Loop(p, integrator="printed").tracking("x")
    return Computed(float(np.degrees(np.angle(
        linear.frequency_response(loop, np.array([1e-3]))[0]))))


def _poles_outside(p: Parameters) -> Computed:
    poles = closedloop.Loop(p, integrator="printed").closed_loop().poles()
    return Computed(int(np.sum(np.abs(poles) >= 1)))


def _zeros_outside(axes: tuple[str, ...]) -> Callable[[Parameters], Computed]:
    """Zeros outside the unit circle of the SISO channels ``r_a -> a`` for `axes`."""
    def compute(p: Parameters) -> Computed:
        zeros = np.concatenate([closedloop.Loop(p, integrator="printed").channel_zeros(a)
                                for a in axes])
        return Computed(loop_metrics.count_zeros(zeros).outside_unit_circle)
    return compute


def _mimo_zeros_outside(p: Parameters) -> Computed:
    zeros = closedloop.Loop(p, integrator="printed").mimo_zeros()
    return Computed(loop_metrics.count_zeros(zeros).outside_unit_circle)


def _far_zero(p: Parameters) -> Computed:
    return Computed(float(loop_metrics.count_zeros(
        closedloop.Loop(p, integrator="printed").mimo_zeros()).farthest.real))


# --- ch. 4, Appendix A.3 and A.5 from the synthetic logs (data/synthetic/README.md) ----------
# The logs were flown with the default parameters; these entries do not change with --set.

SYNTHETIC = DATA / "synthetic"
#: Appendix A.1 order of the identification flight: pitch, roll, yaw, 60 s each.
_ID_WINDOWS = {"roll": (60.0, 120.0), "pitch": (0.0, 60.0), "yaw": (120.0, 180.0)}


def _identified_tf(log_name: str) -> Callable[[Parameters], Computed]:
    """eq. 4.4-4.6 re-identified from a synthetic flight; the input tolerance is each
    estimate's 95 % interval half-width, so "match" means the printed value lies inside it."""
    def compute(p: Parameters) -> Computed:
        log = pd.read_csv(SYNTHETIC / log_name)
        values, half = [], []
        for axis, (start, stop) in _ID_WINDOWS.items():
            fit = sysid.identify(log, axis, start, stop)
            for k in ("b0", "a1", "a0"):
                lo, hi = fit.ci95[k]
                values.append(fit.params[k])
                half.append((hi - lo) / 2)
        return Computed(values, half)
    return compute


@memo(1, copy=True)
def _battery_fit() -> pd.Series:
    return experiments.battery_curve(pd.read_csv(SYNTHETIC / "battery_hover.csv.gz"))


def _battery_curve(columns: tuple[str, ...]) -> Callable[[Parameters], Computed]:
    """The Appendix A.5 cubic re-fitted from the synthetic 450-s hover, `columns` of it."""
    def compute(p: Parameters) -> Computed:
        curve = _battery_fit()
        return Computed([float(curve[k]) for k in columns])
    return compute


def _inflow_synthetic(column: str) -> Callable[[Parameters], Computed]:
    """Mean force/velocity of the synthetic Table A.2 steps; the input tolerance is the 95 %
    t interval of the mean of the five ratios (their spread, as in the report, is what the
    table's own scatter shows)."""
    def compute(p: Parameters) -> Computed:
        log = pd.read_csv(SYNTHETIC / "inflow_steps.csv")
        segments = list(pd.read_csv(SYNTHETIC / "inflow_segments.csv").itertuples())
        ratios = experiments.inflow_table(log, segments).loc[:, column].to_numpy()
        half = stats.t.ppf(0.975, len(ratios) - 1) * ratios.std(ddof=1) / np.sqrt(len(ratios))
        return Computed(float(ratios.mean()), float(half))
    return compute


# --- ch. 11.7 and ch. 12: simulations of the nonlinear plant ------------------------------
# Simulation against simulation: the report's numbers come from its own nonlinear model with
# the same design. Our metrics are read on the controller's samples, so a time is known to
# one sample time, p.T.

@memo(4)
def _isolated_steps(p: Parameters):
    from quadmodel.simulation import scenarios

    return scenarios.isolated_steps(p).set_index("axis")


def _step_entry(column: str, axes=("x", "y", "z")) -> Callable[[Parameters], Computed]:
    def compute(p: Parameters) -> Computed:
        table = _isolated_steps(p)
        extra = 0.0 if column == "overshoot" else p.T
        return Computed([float(table.loc[a, column]) for a in axes], extra)
    return compute


def _printed_integrator_steps(column: str) -> Callable[[Parameters], Computed]:
    """The same steps on the linear discrete closed loop (state feedback, eq. 13.1-13.12)
    with the integral update as printed in eq. 13.3, ``x_i(k+1) = r - y``."""
    def compute(p: Parameters) -> Computed:
        import control as ct

        key = {"rise_time": "RiseTime", "overshoot": "Overshoot",
               "settling_time": "SettlingTime"}[column]
        values = []
        for axis in ("x", "y", "z"):
            t = np.arange(0.0, 20.0, p.T)
            response = ct.step_response(closedloop.Loop(p, integrator="printed").tracking(axis), t)
            info = ct.step_info(response.outputs, t, SettlingTimeThreshold=0.02, yfinal=1.0)
            values.append(float(info[key]))
        return Computed(values, 0.0 if column == "overshoot" else p.T)
    return compute


def _yaw_step(p: Parameters) -> Computed:
    table = _isolated_steps(p)
    return Computed([float(table.loc["psi", "rise_time"]),
                     float(table.loc["psi", "settling_time"])], p.T)


#: The heading of ch. 11.7.2 (Fig. 11.11): psi = 1 rad.
YAW_SCHEDULED = 1.0


@memo(4)
def _yaw_invariance(p: Parameters, duration: float = 20.0) -> tuple[float, ...]:
    """Largest change [m] of the position (any of x, y, z, over `duration` s) of the 1-m x,
    y and z steps (z upwards) when flown at psi = 1 rad instead of 0. Each run starts in
    hover at (0, 0, -1) m with the heading already at its value (so no yaw transient is
    compared), reference heading the same, no noise, no battery; both headings in one batch."""
    from quadmodel.simulation import scenarios

    steps = ((0, 1.0), (1, 1.0), (2, scenarios.HOVER[2] - 1.0))
    jobs, x0 = [], []
    for psi in (0.0, YAW_SCHEDULED):
        for i, value in steps:
            r = [*scenarios.HOVER, psi]
            r[i] = value
            jobs.append(("LQ", scenarios.ConstantReference(tuple(r)), len(jobs)))
            state = np.zeros(len(linear.STATE_NAMES))
            state[:3] = scenarios.HOVER
            state[linear.STATE_NAMES.index("psi")] = psi
            x0.append(state)
    res = scenarios.run_batch(jobs, duration, scenarios.make_controllers(p), params=p,
                              x0=np.array(x0), noise=False, battery=False)
    position = res.x[:, :, :3]
    change = np.abs(position[len(steps):] - position[:len(steps)])
    return tuple(float(c) for c in change.max(axis=(1, 2)))


def _yaw_invariance_entry(p: Parameters) -> Computed:
    return Computed(list(_yaw_invariance(p)))


def _pitch_actuation(p: Parameters) -> Computed:
    from quadmodel.simulation import scenarios

    return Computed(list(scenarios.pitch_actuation(scenarios.ch11_simulations(p))))


def _best_lambda(p: Parameters) -> Computed:
    from quadmodel.simulation import scenarios

    best = scenarios.best_lambda(scenarios.lambda_sweep(params=p)).set_index("controller")
    return Computed([float(best.loc[c, "lam_parabola"]) for c in ("PID", "LQ")])


def _phase_lag(p: Parameters) -> Computed:
    return Computed([closedloop.phase_lag(closedloop.Loop(p, integrator="intended").tracking(a))
                     for a in ("x", "y", "z")])


COMPUTE: dict[str, Callable[[Parameters], Computed]] = {
    **study_claims.ENTRIES,
    "table-A.1-delta-mass": _delta_mass,
    "eq-A.4-a3": _thrust_coefficient(0),
    "eq-A.4-a2": _thrust_coefficient(1),
    "eq-A.4-a1": _thrust_coefficient(2),
    "eq-A.4-a0": _thrust_coefficient(3),
    "table-A.2-ratios": _inflow_ratios,
    "A.3-If": _inflow_coefficient,
    "table-A.2-force-change": _force_change,
    "A.3-If-in-model": _if_in_model,
    "eq-7.23-coefficients": _a_coefficients,
    "eq-7.24-coefficients": _b_coefficients,
    "eq-7.23-rows": _matrix_rows,
    "table-8.1-phi": _tf_poles_entry("phi"),
    "table-8.1-theta": _tf_poles_entry("theta"),
    "table-8.1-psi": _tf_poles_entry("psi"),
    "fig-8.3-yaw-phase-10Hz": _yaw_phase_10hz,
    "eq-8.1-poles": _discrete_poles_entry,
    "ch-8.2.1-unit-circle": _unit_circle,
    "eq-11.30-poles": _discrete_poles_entry,
    "eq-11.24-rank": _rank(0),
    "eq-11.29-rank": _rank(1),
    "fig-8.6-integrator-phase": _integrator_phase,
    "fig-8.7-pitch-phase": _pitch_phase,
    "fig-8.8-phase-margin": _phase_margin,
    **{entry_id: _gain_entry(entry_id) for entry_id in (*lq.KS_ENTRIES, lq.KR_ENTRY)},
    "eq-11.31-observer-poles": _observer_poles,
    "ch-11.3.2-observer-speed": _observer_speed,
    "eq-11.32-L": _printed_L_poles,
    "eq-13.13-pm-x": _cl_margin("x", "pm"),
    "eq-13.14-pm-y": _cl_margin("y", "pm"),
    "eq-13.15-pm-z": _cl_margin("z", "pm"),
    "eq-13.16-gm-x": _cl_margin("x", "gm"),
    "eq-13.17-gm-y": _cl_margin("y", "gm"),
    "eq-13.18-gm-z": _cl_margin("z", "gm"),
    "fig-13.2-cutoff": _cutoff,
    "fig-13.2-initial-phase": _initial_phase,
    "fig-13.3-poles-outside": _poles_outside,
    "fig-13.3-zeros-outside": _zeros_outside(("x", "y", "z")),
    "fig-13.3-zeros-outside-with-psi": _zeros_outside(("x", "y", "z", "psi")),
    "fig-13.3-zeros-outside-mimo": _mimo_zeros_outside,
    "fig-13.3-far-zero": _far_zero,
    "ch-14.3-lq-phase-lag": _phase_lag,
    "eq-4.4-4.6-tf": _identified_tf("identification_flight.csv.gz"),
    "eq-4.4-4.6-tf-precise": _identified_tf("identification_flight_precise.csv.gz"),
    "table-A.3-battery": _battery_curve(("a3", "a2", "a1", "a0")),
    "eq-5.1-battery": _battery_curve(("a3", "a2", "a1")),
    "A.3-If-synthetic-fit": _inflow_synthetic("ratio_fit"),
    "A.3-If-synthetic-terminal": _inflow_synthetic("ratio_terminal"),
    "table-11.1-rise": _step_entry("rise_time"),
    "table-11.1-overshoot": _step_entry("overshoot"),
    "table-11.1-settling": _step_entry("settling_time"),
    "table-11.1-overshoot-printed-integrator": _printed_integrator_steps("overshoot"),
    "table-11.1-settling-printed-integrator": _printed_integrator_steps("settling_time"),
    "ch-11.7-pitch-actuation": _pitch_actuation,
    "ch-11.7-yaw-step": _yaw_step,
    "ch-11.7.2-yaw-invariance": _yaw_invariance_entry,
    "ch-12.1-lambda": _best_lambda,
}
