"""Every physical and design constant of the model, each with its source in the report.

`Parameters` is a frozen dataclass: derive a variant with `Parameters().replace(m=0.62)` or
`with_overrides({"m": "0.62"})`; the original is never modified. Units are SI and radians;
stick inputs are in the report's +-100 units (Table 1.1). Design constants are parameters
too — the PID gains of Table 10.1 (``pid_*``), the LQ weights and integral gains of ch. 11 —
and `T` is the one sample time of everything (model, controllers, simulator, platform path).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from quadmodel.errors import QuadmodelError

__all__ = ["ParameterError", "check_finite_numbers", "finite_number", "PID_ZERO_TERMS",
           "Range", "Parameters", "VICON_PRECISION_VARIANCE", "names", "describe",
           "valid_range", "changed", "with_overrides", "parse_assignments",
           "parameters_or_default"]


class ParameterError(QuadmodelError):
    """An unknown parameter name or a value the model cannot use."""


def check_finite_numbers(obj, error: type[ValueError], label: str) -> None:
    """Raise `error` naming the first field of dataclass `obj` that is not a finite number."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise error(f"{label} {f.name!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise error(f"{label} {f.name!r} must be finite, got {value!r}")


def finite_number(value, name: str, error: type[ValueError], *, positive: bool = False,
                  nonnegative: bool = False) -> float:
    """`value` as a float, or `error` naming `name` if it is not a finite number (booleans
    are not numbers here), or not > 0 / >= 0 when `positive` / `nonnegative`."""
    if isinstance(value, bool):
        raise error(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise error(f"{name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise error(f"{name} must be > 0, got {value!r}")
    if nonnegative and v < 0:
        raise error(f"{name} must be >= 0, got {value!r}")
    return v


#: The entries of Table 10.1 that are 0 and have no term in the cascade of Fig. 10.1 (so no
#: field): Kd on every row, Ki on roll, pitch and velocity z.
PID_ZERO_TERMS = tuple([f"pid_kd_{s}" for s in ("x", "y", "z", "phi", "theta", "vz", "psi")]
                       + [f"pid_ki_{s}" for s in ("phi", "theta", "vz")])


@dataclass(frozen=True)
class Range:
    """The physical range of one parameter, ``lo <= value <= hi`` (``<`` at an open end),
    and `why` the model needs it (one sentence)."""

    lo: float = -math.inf
    hi: float = math.inf
    why: str = ""
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def __str__(self) -> str:
        lo_op, hi_op = (">" if self.lo_open else ">="), ("<" if self.hi_open else "<=")
        if math.isinf(self.hi):
            return "any finite value" if math.isinf(self.lo) else f"{lo_op} {self.lo:g}"
        if math.isinf(self.lo):
            return f"{hi_op} {self.hi:g}"
        return (f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                f"{')' if self.hi_open else ']'}")


def _p(default: float, unit: str, source: str, valid: Range) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "range": valid})


# Ranges shared by several fields (see `Range.why` for the reasons).
_B0 = Range(0.1, 1e4, "b0 > 0 is the stick sign of Table 1.1 (positive stick, positive "
            "rate) and near 0 the axis is uncontrollable: below 0.1 a full stick turns the "
            "vehicle by under 0.05 rad/s (with eq. 4.4-4.6's a0); 1e4 is 700 times eq. 4.4")
_A1 = Range(0.0, 1e3, "a1 is minus the sum of the two attitude poles: > 0 because the "
            "vehicle's own rate loop is damped (eq. 4.4-4.6), <= 1000 1/s keeps the poles a "
            "third below the Nyquist frequency of the fastest sample time (T = 0.001 s)",
            lo_open=True)
_A0 = Range(0.0, 1e6, "a0 is the product of the two attitude poles: > 0 for a stable rate "
            "loop (eq. 4.4-4.6), <= 1e6 1/s^2 keeps its natural frequency under 1000 rad/s "
            "(see a1)", lo_open=True)
_PID = Range(0.0, why="a gain of Table 10.1 has the sign the cascade of Fig. 10.1 needs; a "
             "negative one turns its loop into positive feedback (how large a gain may be is "
             "the design check's business: the loop must stay stable)")
_Q1E = Range(0.0, why="x, y, z and psi are integrators of the plant: with a weight of 0 "
             "the LQ design (eq. 11.54) does not see that mode and the Riccati equation has "
             "no stabilising solution", lo_open=True)
_Q2 = Range(0.0, why="eq. 11.15 inverts Q2 + Gamma' S Gamma; an input weight of 0 asks for "
            "infinite gains", lo_open=True)
_KI = Range(0.0, why="eq. 11.71 sets the signs of the integral gains; a negative one is "
            "positive feedback on the error (the design check bounds the size)")
# Plant additions (quadmodel.simulation.disturbances).
_SIGF = Range(0.0, 10.0, "a standard deviation is >= 0; 10 N is 2.5 times the vehicle's "
              "weight (m g = 4.0 N): beyond it no controller could hold hover")
_SIGT = Range(0.0, 100.0, "a standard deviation is >= 0; 100 stick units is the whole "
              "stick range (Table 1.1)")
_TAU = Range(0.0, 1e3, "a correlation time is > 0 (0 would be white noise of infinite "
             "power); beyond 1000 s (longer than any flight) the process is a constant bias",
             lo_open=True)


@dataclass(frozen=True)
class Parameters:
    """Constants of the X-3D-BL model (ch. 3-7) with their report sources.

    The attitude transfer functions (eq. 4.4-4.6) are ``b0 / (s^2 + a1 s + a0)`` from stick
    to body rate [rad/s per stick unit]. The thrust polynomial is eq. A.4 (upward thrust in N
    from ``S_col``); eq. 3.26 is the same polynomial with the body-z sign.
    """

    # Attitude transfer functions, eq. 4.4-4.6 (= eq. 7.11-7.13).
    b0_phi: float = _p(14.56, "rad/s^3", "eq. 4.4", _B0)
    a1_phi: float = _p(67.08, "1/s", "eq. 4.4", _A1)
    a0_phi: float = _p(870.6, "1/s^2", "eq. 4.4", _A0)
    b0_theta: float = _p(10.67, "rad/s^3", "eq. 4.5", _B0)
    a1_theta: float = _p(49.55, "1/s", "eq. 4.5", _A1)
    a0_theta: float = _p(613.8, "1/s^2", "eq. 4.5", _A0)
    b0_psi: float = _p(6.353, "rad/s^3", "eq. 4.6", _B0)
    a1_psi: float = _p(27.42, "1/s", "eq. 4.6", _A1)
    a0_psi: float = _p(187.9, "1/s^2", "eq. 4.6", _A0)

    # Rigid body and forces.
    g: float = _p(9.82, "m/s^2", "Appendix A.2: the g that reproduces eq. A.4 from Table A.1 "
                  "(measurement 2); see notebook A",
                  Range(9.75, 9.85, "the vehicle flies on Earth: surface gravity is 9.780 "
                        "m/s^2 at the equator and 9.832 at the poles, a little less at "
                        "altitude"))
    m: float = _p(0.407, "kg", "not printed; joint fit to eq. 11.30 (v3 pole), Fig. 8.8 "
                  "(12.8 deg, ZOH model) and the z row of eq. 11.56 "
                  "(quadmodel.model.calibration.infer_mass; notebook 07)",
                  Range(0.05, 2.0, "an indoor quadrotor of the X-3D-BL's class (about 0.4 "
                        "kg): 50 g to 2 kg; eq. A.4's thrust must also hold it in hover "
                        "(checked with the thrust polynomial)"))
    If: float = _p(-0.148, "N s/m", "the inflow term the report's linear model used, from the "
                   "same fit (I_f/m = -0.364 1/s). Appendix A.3 prints I_f = -0.3559 N s/m, "
                   "which with any m consistent with Fig. 8.8 and eq. 11.56 contradicts the "
                   "v3 pole of eq. 11.30; see notebook 07",
                   Range(-5.0, 0.0, "rotor inflow damps the vertical velocity (eq. 7.10: "
                         "the v3 pole exp(T I_f/m) of eq. 11.30 is below 1), so I_f <= 0; "
                         "-5 N s/m is 14 times Appendix A.3's -0.3559"))

    # Thrust polynomial, eq. A.4 (upward thrust, N) = -(eq. 3.26).
    # Each term is bounded so that at full stick (|S_col| = 100) it is at most 50 N, five
    # times what the X-3D-BL's rotors lift (10 N); c0 and c1 carry the signs of eq. A.4.
    c3: float = _p(0.0000018, "N", "eq. A.4 / 3.26, per stick unit^3",
                   Range(-5e-5, 5e-5, "at most 50 N at full stick (100^3 c3)"))
    c2: float = _p(-0.000055, "N", "eq. A.4 / 3.26, per stick unit^2",
                   Range(-5e-3, 5e-3, "at most 50 N at full stick (100^2 c2)"))
    c1: float = _p(-0.064, "N", "eq. A.4 / 3.26, per stick unit",
                   Range(-0.5, 0.0, "< 0: thrust rises as S_col falls (100 is minimum "
                         "collective, Table 1.1); at most 50 N at full stick", hi_open=True))
    c0: float = _p(6.075, "N", "eq. A.4 / 3.26",
                   Range(0.0, 50.0, "the thrust at centre stick is upward (> 0) and at most "
                         "50 N", lo_open=True))

    # Battery discharge offset on S_col, eq. 5.1 (Table A.3 to more digits).
    # Each term stays within the whole stick range (100 units) over the 450-s hover of
    # Appendix A.5 that eq. 5.1 was fitted to; their signs are whatever the battery gives.
    d3: float = _p(-0.0000003883, "1/s^3", "eq. 5.1",
                   Range(-1.1e-6, 1.1e-6, "at most 100 stick units after 450 s (450^3 d3)"))
    d2: float = _p(0.0003061, "1/s^2", "eq. 5.1",
                   Range(-4.9e-4, 4.9e-4, "at most 100 stick units after 450 s (450^2 d2)"))
    d1: float = _p(-0.09536, "1/s", "eq. 5.1",
                   Range(-0.22, 0.22, "at most 100 stick units after 450 s (450 d1)"))

    # Measurement noise, ch. 5.2: Gaussian, mean 0, variance 0.002 on positions and angles.
    vicon_variance: float = _p(0.002, "m^2 or rad^2", "ch. 5.2",
                               Range(0.0, 1.0, "a variance is >= 0; above 1 (sigma 1 m, "
                                     "57 deg) the measurement says nothing about a flight "
                                     "in a room a few metres wide"))

    # PID cascade of ch. 10 (Fig. 10.1, eq. 10.1-10.3): the non-zero gains of Table 10.1.
    # Its other entries (Kd everywhere; Ki on roll, pitch and velocity z) are 0, and the
    # cascade has no such terms (`PID_ZERO_TERMS`). The position PI gives a velocity
    # reference; the horizontal velocity P an angle reference, rad per m/s (eq. 10.2).
    pid_kp_x: float = _p(0.2, "1/s", "Table 10.1, Position X", _PID)
    pid_ki_x: float = _p(0.03, "1/s^2", "Table 10.1, Position X", _PID)
    pid_kp_y: float = _p(0.2, "1/s", "Table 10.1, Position Y", _PID)
    pid_ki_y: float = _p(0.03, "1/s^2", "Table 10.1, Position Y", _PID)
    pid_kp_z: float = _p(0.45, "1/s", "Table 10.1, Position Z", _PID)
    pid_ki_z: float = _p(0.15, "1/s^2", "Table 10.1, Position Z", _PID)
    pid_kp_phi: float = _p(200.0, "stick/rad", "Table 10.1, Roll", _PID)
    pid_kp_theta: float = _p(200.0, "stick/rad", "Table 10.1, Pitch", _PID)
    pid_kp_vz: float = _p(30.0, "stick/(m/s)", "Table 10.1, velocity Z", _PID)
    pid_kp_psi: float = _p(50.0, "stick/rad", "Table 10.1, Yaw", _PID)
    pid_ki_psi: float = _p(5.0, "stick/(rad s)", "Table 10.1, Yaw", _PID)
    pid_K: float = _p(0.2, "-", "ch. 10.2: the subtraction of horizontal velocities of "
                      "Fig. 10.1 / eq. 10.2", _PID)
    pid_cutoff_hz: float = _p(25.0, "Hz", "ch. 10.2 / Fig. 10.3: both second-order "
                              "Butterworth filters of the state-vector block; below the "
                              "Nyquist frequency 1/(2 T)",
                              Range(0.0, why="a filter cut-off is a frequency; it must also "
                                    "lie below the Nyquist frequency 1/(2 T) (checked with T)",
                                    lo_open=True))

    # LQ design of ch. 11. Q1e (eq. 11.54) weights the x, y, z, psi errors (phi, theta: 0).
    q1e_x: float = _p(7.0, "1/m^2", "eq. 11.54", _Q1E)
    q1e_y: float = _p(7.0, "1/m^2", "eq. 11.54", _Q1E)
    q1e_z: float = _p(1.0, "1/m^2", "eq. 11.54", _Q1E)
    q1e_psi: float = _p(5.0, "1/rad^2", "eq. 11.54", _Q1E)
    # Q2 is not printed: the minimiser of the inverse-LQ objective over the 19 printed gains
    # of eq. 11.55-11.56 (quadmodel.control.lq.fit_input_weights; notebook 11, "The
    # unpublished input weight Q2"), stored to 5 significant digits. The ranges are the
    # weights that keep every printed gain within its tolerance (the others at the fit).
    q2_phi: float = _p(0.0015000, "1/stick^2", "inverse LQ on eq. 11.55-11.56 (notebook 11): "
                       "0.0015000, every gain within tolerance for 0.0014998-0.0015002",
                       _Q2)
    q2_theta: float = _p(0.0015000, "1/stick^2", "inverse LQ on eq. 11.55-11.56 (notebook "
                         "11): 0.0015000, every gain within tolerance for 0.0014998-0.0015002",
                         _Q2)
    q2_z: float = _p(0.055134, "1/N^2", "inverse LQ on eq. 11.55-11.56 (notebook 11) with "
                     "m = 0.407: 0.055134, every gain within tolerance for 0.05500-0.05525",
                     _Q2)
    q2_psi: float = _p(0.00049999, "1/stick^2", "inverse LQ on eq. 11.55-11.56 (notebook 11): "
                       "0.00049999, every gain within tolerance for 0.00049994-0.00050004",
                       _Q2)
    # Hand-tuned integral gains, eq. 11.71 (with Q1i = 0, ch. 11.5.1).
    ki_xy: float = _p(1.5, "stick/(m s)", "eq. 11.71", _KI)
    ki_z: float = _p(2.0, "N/(m s)", "eq. 11.71", _KI)
    ki_psi: float = _p(0.6, "stick/(rad s)", "eq. 11.71", _KI)
    # Observer speed of Algorithm 2: poles p_scale times faster than the fastest plant pole.
    p_scale: float = _p(4.0, "-", "Algorithm 2",
                        Range(1.0, why="Algorithm 2 places the observer poles p_scale times "
                              "faster than the fastest plant pole; below 1 the observer is "
                              "slower than the plant it estimates"))

    # Sample time: not printed; 100 Hz Vicon (ch. 1.3) and eq. 11.30 = exp(p T) give 0.01 s.
    # The one sample time of the model: discretisation, both controllers, the simulator and
    # the platform path all read it from here.
    T: float = _p(0.01, "s", "ch. 1.3 (Vicon 100 Hz); checked against eq. 11.30 in notebook 07",
                  Range(0.001, 0.1, "1 kHz to 10 Hz: faster than 1 kHz the ZOH model is "
                        "numerically the identity and the Riccati equation ill-posed (and "
                        "no Vicon or radio link runs faster); slower than 10 Hz the "
                        "sampling (63 rad/s) is no faster than the attitude poles (14-50 "
                        "rad/s, eq. 4.4-4.6): the PID loop of ch. 10 is unstable at 0.2 s, "
                        "the LQ loop of ch. 13 at 0.5 s"))

    # ---- Plant additions (quadmodel.simulation.disturbances; equations there). ----------
    # None is printed in the report: each is an assumption, off at its default (0), to be
    # estimated from the Table 14.1 hover statistics. The correlation times default to 1 s
    # and matter only when their intensity is set.
    # Coloured disturbances: stationary standard deviation sigma and correlation time tau of
    # a first-order Gauss-Markov process per channel. x, y, z: earth-frame force [N];
    # phi, theta, psi: torque as the equivalent stick input [stick units] of eq. 4.4-4.6.
    dist_sigma_x: float = _p(0.0, "N", "assumption (issue 11): fitted to Table 14.1", _SIGF)
    dist_sigma_y: float = _p(0.0, "N", "assumption (issue 11): fitted to Table 14.1", _SIGF)
    dist_sigma_z: float = _p(0.0, "N", "assumption (issue 11): fitted to Table 14.1", _SIGF)
    dist_sigma_phi: float = _p(0.0, "stick", "assumption (issue 11): fitted to Table 14.1",
                               _SIGT)
    dist_sigma_theta: float = _p(0.0, "stick", "assumption (issue 11): fitted to Table 14.1",
                                 _SIGT)
    dist_sigma_psi: float = _p(0.0, "stick", "assumption (issue 11): fitted to Table 14.1",
                               _SIGT)
    dist_tau_x: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    dist_tau_y: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    dist_tau_z: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    dist_tau_phi: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    dist_tau_theta: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    dist_tau_psi: float = _p(1.0, "s", "assumption (issue 11): fitted to Table 14.1", _TAU)
    # Latency from stick command to rotor thrust: whole samples of pure delay (radio link,
    # onboard loop), then the motor's first-order spin-up lag on the collective.
    delay_samples: float = _p(0.0, "samples of T", "assumption (issue 11): not printed",
                              Range(0.0, 100.0, "a delay is >= 0 whole samples (a fraction "
                                    "is refused by the simulator); a radio link, a 100-Hz "
                                    "onboard loop and motor spin-up are each a few samples, "
                                    "so 100 (1 s at T = 0.01 s) is no longer latency"))
    motor_tau: float = _p(0.0, "s", "assumption (issue 11): not printed (eq. A.4 is static)",
                          Range(0.0, 1.0, "0 is no lag; a time constant is >= 0, and above "
                                "1 s the thrust could not follow the 2-3-s rises the "
                                "flights of Table 14.2 show"))
    # Drag in the rotor plane, on the air speed (still air).
    drag_lin: float = _p(0.0, "N s/m", "assumption (issue 11): not printed",
                         Range(0.0, 5.0, "drag opposes the air speed (>= 0); 5 N s/m is 14 "
                               "times Appendix A.3's vertical |I_f| = 0.356"))
    drag_quad: float = _p(0.0, "N s^2/m^2", "assumption (issue 11): not printed",
                          Range(0.0, 5.0, "drag opposes the air speed (>= 0); at 5 N s^2/m^2 "
                                "1 m/s costs 5 N, more than the vehicle's weight"))
    # In-flight collective-to-thrust gain: the slope of thrust over S_col about hover, as a
    # fraction of eq. A.4's. Eq. A.4 is a static bench fit (Table A.1, rotors on a scale at
    # full battery); in flight the slope may differ (battery sag lowers the rotor speed per
    # stick unit, inflow and the bench's ground effect change the thrust per rotor speed).
    # 1 is the report's model; the plant additions of data/calibrated/ may fit another.
    thrust_gain: float = _p(1.0, "-", "assumption (issue 18): not printed; eq. A.4 is a "
                            "bench fit (Table A.1)",
                            Range(0.1, 3.0, "a gain > 0 keeps the collective's sign; wide "
                                  "on purpose (a tenth to three times the bench slope) so "
                                  "that a fit to the flights, not the bound, decides"))
    # Vicon dropouts (ch. 8.1.3, Fig. 8.4: the orientation reads 0 for a moment). The report
    # shows two in Fig. 8.4 and gives no rate; 0 is off.
    dropout_rate: float = _p(0.0, "1/s", "ch. 8.1.3 / Fig. 8.4 (no rate printed)",
                             Range(0.0, 10.0, "a rate is >= 0; the report shows two "
                                   "dropouts in a whole test (Fig. 8.4), ten per second "
                                   "would be no tracking at all"))
    dropout_duration: float = _p(0.03, "s", "ch. 8.1.3 / Fig. 8.4 (a short period: "
                                 "assumption, the Dropouts default)",
                                 Range(0.0, 10.0, "a duration is > 0; a loss of 10 s is a "
                                       "lost vehicle, not a dropout", lo_open=True))

    # ---- Noise model of the ch. 16.3 Kalman filter (quadmodel.control.lq.noise_model). ----
    # Design constants, not plant properties: they change nothing unless a design asks for
    # ``observer="kalman"``. The report has no noise model (ch. 16.3 asks for one). Its
    # process noise is the plant additions above (dist_sigma_*, dist_tau_*; calibrated to
    # Table 14.1 by issue 11, torques fixed at 0 there) plus a white disturbance on each plant
    # input, held over a sample, with these standard deviations. Without the input term the
    # angles' integrator modes (eigenvalue 1) would get no process noise and the filter's
    # Riccati equation no stabilising solution.
    kf_sigma_stick: float = _p(1.0, "stick", "assumption (ch. 16.3, notebook 16): 1 % of "
                               "the +-100 stick range of Table 1.1 per sample on S_phi, "
                               "S_theta and S_psi, the size of a radio trim step",
                               Range(0.0, 100.0, "the filter needs process noise on every "
                                     "stick (> 0, see above); 100 stick units is the whole "
                                     "stick range", lo_open=True))
    kf_sigma_fz: float = _p(0.05, "N", "assumption (ch. 16.3, notebook 16): per sample on "
                            "F_z, about the calibrated vertical disturbance (dist_sigma_z "
                            "0.054 N, data/calibrated/) and 1.2 % of m g",
                            Range(0.0, 10.0, "the filter needs process noise on the "
                                  "collective (> 0); 10 N is 2.5 times the vehicle's weight",
                                  lo_open=True))

    # ---- Ground effect geometry (quadmodel.model.ground_effect; ch. 16.1, issue 12). ----
    # They change nothing until a simulation asks for ground effect. The report prints none
    # of the X-3D-BL's dimensions (l is a symbol of eq. 3.31-3.32 only) and nothing of the
    # iRobot Create but its speed: each value below is a source or a stated assumption.
    rotor_radius: float = _p(0.10, "m", "assumption: not printed; an 8-inch propeller, the "
                             "size of the X-3D-BL's class (its successor, the AscTec "
                             "Hummingbird, flies 8-inch propellers); no data sheet checked",
                             Range(0.02, 0.3, "a rotor of an indoor quadrotor of 0.05-2 kg "
                                   "(see m) is 2-30 cm in radius; every ground-effect height "
                                   "is measured in rotor radii (z/R)"))
    arm_length: float = _p(0.17, "m", "assumption: l of eq. 3.31-3.32 is not printed; 0.17 m "
                           "is the arm commonly modelled for the AscTec Hummingbird, the "
                           "X-3D-BL's successor on a frame of the same class",
                           Range(0.05, 0.5, "l > 0 is the lever of the roll and pitch "
                                 "torques (eq. 3.31-3.32); above 0.5 m the frame would not "
                                 "fit the 2 x 2 m arena of Test 8 with margin (the rotors "
                                 "must also not overlap: checked by ground_effect)"))
    ge_kb: float = _p(2.0, "-", "Sanchez-Cuevas, Heredia & Ollero (2017) eq. 4: the body "
                      "coefficient K_b fitted to their quadrotor; value through a secondary "
                      "transcription of the paper, not checked against its text",
                      Range(0.0, 10.0, "K_b >= 0: the body's fountain flow can only add "
                            "lift (0 is the rotors-only image model, their eq. 3); at 10 "
                            "the body term alone exceeds the rotor's own image term at "
                            "every height"))
    platform_diameter: float = _p(0.34, "m", "issue 12: the iRobot Create of Test 8 "
                                  "(ch. 14.4, App. A.4.2) is a disc of 0.34 m",
                                  Range(0.1, 2.0, "the platform is a disc a quadrotor can "
                                        "land on (>= 0.1 m) inside the 2 x 2 m arena"))
    platform_height: float = _p(0.09, "m", "assumption: not printed; the landing surface "
                                "above the floor, about a Roomba-class chassis (the "
                                "Create's base) with a flat top",
                                Range(0.0, 1.0, "the landing surface is at or above the "
                                      "floor (>= 0) and below the 0.8-1 m hover height of "
                                      "the tracking tests (ch. 14.4)"))
    pad_diameter: float = _p(0.34, "m", "assumption: not printed; the landing pad is the "
                             "Create's whole top disc (Fig. 1.1 shows the vehicle on top of "
                             "the platform, no larger plate)",
                             Range(0.05, 2.0, "a pad wider than the vehicle's skids "
                                   "(>= 5 cm) and inside the 2 x 2 m arena"))
    skid_drop: float = _p(0.10, "m", "assumption: not printed; the skids' contact points "
                          "below the rotor plane (the body origin, ch. 2.1.1), about the "
                          "landing-gear height of a quadrotor of the X-3D-BL's class",
                          Range(0.0, 0.5, "the skids are at or below the rotor plane (>= 0) "
                                "and shorter than the 0.8-1 m hover height of ch. 14.4"))
    inertia_xy: float = _p(7.5e-3, "kg m^2", "assumption: not printed (the identified "
                           "attitude transfer functions eq. 4.4-4.6 lump the inertia with "
                           "the onboard rate loop); Bouabdallah's OS4 (EPFL thesis 2007), a "
                           "quadrotor of similar mass and size, has I_xx = I_yy = 7.5e-3 "
                           "kg m^2. Only converts the ground effect's roll and pitch moments "
                           "into stick units",
                           Range(1e-4, 0.1, "a rigid indoor quadrotor of 0.05-2 kg with "
                                 "0.05-0.5 m arms (see m, arm_length): m l^2 / 2 spans "
                                 "about this range"))
    ge_turbulence: float = _p(1.0, "-", "assumption: near the surface the rotors' wash "
                              "recirculates and the disturbances grow; no measurement in the "
                              "report (ch. 16.1 blames the turbulence of the downward thrust "
                              "near the ground). The disturbance intensities (dist_sigma_*) "
                              "are scaled by 1 + ge_turbulence (k - 1) / (k_R - 1), with k "
                              "the vehicle's mean ground-effect thrust ratio and k_R its "
                              "value at one rotor radius of clearance: 1 doubles them there, "
                              "0 switches the growth off",
                              Range(0.0, 10.0, "the recirculation can only add turbulence "
                                    "(>= 0); above 10 the disturbances at the pad would be "
                                    "ten times the calibrated hover's"))

    def __post_init__(self) -> None:
        check_finite_numbers(self, ParameterError, "parameter")
        for f in dataclasses.fields(self):
            value, valid = getattr(self, f.name), f.metadata["range"]
            if not valid.contains(value):
                raise ParameterError(
                    f"parameter {f.name!r} must be {valid} {f.metadata['unit']}, got "
                    f"{value!r} (default {f.default!r}): {valid.why}")
        lo, hi = _thrust_range(self)
        if not lo < self.hover_force < hi:
            raise ParameterError(
                f"parameters 'm' = {self.m!r} kg and 'g' = {self.g!r} m/s^2 ask for a hover "
                f"thrust m g = {self.hover_force:.4g} N outside the {lo:.4g}-{hi:.4g} N that "
                f"the thrust polynomial (c0-c3, eq. A.4) gives for S_col in [-100, 100]: the "
                f"vehicle could not hover; set m below {hi / self.g:.4g} kg or a stronger "
                f"polynomial")
        nyquist = 0.5 / self.T
        if not self.pid_cutoff_hz < nyquist:
            raise ParameterError(
                f"parameter 'pid_cutoff_hz' ({self.pid_cutoff_hz:g} Hz) must be below the "
                f"Nyquist frequency 1/(2 T) = {nyquist:g} Hz of T = {self.T:g} s: set a lower "
                f"pid_cutoff_hz with T (the 25 Hz of ch. 10.2 is half the Nyquist frequency "
                f"of the 100-Hz Vicon)")

    def replace(self, **changes: float) -> "Parameters":
        """A copy with some values changed; unknown names raise `ParameterError`."""
        unknown = sorted(set(changes) - set(names()))
        zero = [n for n in unknown if n in PID_ZERO_TERMS]
        if zero:
            raise ParameterError(
                f"PID gain(s) {', '.join(zero)} cannot be set: Table 10.1 has 0 there and "
                "the cascade of Fig. 10.1 has no such term")
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(names())}")
        return dataclasses.replace(self, **{k: float(v) for k, v in changes.items()})

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    def transfer_function(self, axis: str) -> tuple[float, float, float]:
        """``(b0, a1, a0)`` of the stick-to-body-rate model of `axis` (phi, theta or psi)."""
        if axis not in ("phi", "theta", "psi"):
            raise ParameterError(f"axis must be 'phi', 'theta' or 'psi', got {axis!r}")
        return (getattr(self, f"b0_{axis}"), getattr(self, f"a1_{axis}"),
                getattr(self, f"a0_{axis}"))

    @property
    def hover_force(self) -> float:
        """Upward rotor force that balances gravity, ``m g`` [N]."""
        return self.m * self.g


def _thrust_range(p: Parameters) -> tuple[float, float]:
    """Least and most upward thrust [N] of eq. A.4 over ``S_col`` in [-100, 100]: at the ends
    or at a turning point of the cubic inside."""
    S = [-100.0, 100.0]
    if p.c3 or p.c2:
        turning = np.roots([3 * p.c3, 2 * p.c2, p.c1])
        S += [float(r.real) for r in turning if abs(r.imag) < 1e-12 and -100 < r.real < 100]
    F = [((p.c3 * x + p.c2) * x + p.c1) * x + p.c0 for x in S]
    return min(F), max(F)


#: Vicon precision with the motors on, ch. 1.3: "approximately +-1 mm", read as a 3-sigma
#: band [m^2, used for the angles too, rad^2]. The ch. 5.2 variance (0.002, the default
#: `Parameters.vicon_variance`, sigma 4.5 cm and 2.6 deg) drives the simulated loops into
#: stick saturation and drowns the differentiated angles of ch. 4 (notebooks 04, 14), which
#: no figure or flight of the report shows; closed-loop campaigns and the precise synthetic
#: logs use this value instead.
VICON_PRECISION_VARIANCE = (1e-3 / 3) ** 2


def parameters_or_default(p, name: str, error: type[Exception], hint: str = "") -> Parameters:
    """`p`, or the report's values (``Parameters()``) when it is ``None``; anything else
    raises `error` naming the argument `name`, what it got, and (`hint`) how to make one."""
    if p is None:
        return Parameters()
    if not isinstance(p, Parameters):
        raise error(f"{name} must be a Parameters (or None for the report's values){hint}, "
                    f"got {type(p).__name__}")
    return p


def names() -> list[str]:
    """Names of all parameters, in declaration order."""
    return [f.name for f in dataclasses.fields(Parameters)]


def describe() -> list[dict[str, Any]]:
    """One row per parameter: name, default, unit, source, the physical range (as text,
    e.g. ``"in [0.001, 0.1]"``) and why the model needs it."""
    default = Parameters()
    return [{"name": f.name, "value": getattr(default, f.name), "unit": f.metadata["unit"],
             "source": f.metadata["source"], "range": str(f.metadata["range"]),
             "why": f.metadata["range"].why} for f in dataclasses.fields(Parameters)]


def valid_range(name: str) -> Range:
    """The physical `Range` of parameter `name` (with its reason)."""
    for f in dataclasses.fields(Parameters):
        if f.name == name:
            return f.metadata["range"]
    raise ParameterError(f"unknown parameter {name!r}; known: {', '.join(names())}")


def changed(p: Parameters, among=None) -> list[str]:
    """Names of the fields of `p` (of `among`, if given) that differ from the defaults, in
    declaration order: the usual suspects when a design made from `p` fails."""
    default = Parameters()
    among = names() if among is None else set(among)
    return [n for n in names() if n in among and getattr(p, n) != getattr(default, n)]


def with_overrides(overrides: Mapping[str, str | float], base: Parameters | None = None
                   ) -> Parameters:
    """`base` (default parameters) with ``NAME=VALUE`` overrides parsed from strings.

    Raises `ParameterError` naming the parameter for an unknown name or a value that is not a
    finite number (or not positive where the model needs it).
    """
    parsed: dict[str, float] = {}
    for name, raw in overrides.items():
        try:
            parsed[name] = float(raw)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {name!r}: {raw!r} is not a number") from None
    return (base or Parameters()).replace(**parsed)


def parse_assignments(items: list[str]) -> dict[str, str]:
    """Parse ``["m=0.62", "If=-0.3"]`` into a dict; malformed items raise `ParameterError`."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ParameterError(f"--set expects NAME=VALUE, got {item!r}")
        out[name.strip()] = value.strip()
    return out
