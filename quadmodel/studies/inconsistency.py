"""Printed flight cells that no plant can reach, demonstrated (ch. 14 against ch. 10 and
Table 14.1).

A held-out cell that a plant misses may be the plant's fault or the cell's. These are the
cells whose printed value contradicts other printed numbers, each with a computation that
shows it for the plant and controller gains given:

- **The 2 % settling band** (Tables 14.2, 14.3: 2 cm for the 1-m x/y steps, 1 cm for the
  0.5-m z step of Tests 3-5). After settling at ``t_s`` a response stays in the band to the
  window's end (15 s after the step), so the flown cell needs ``15 - t_s`` seconds inside
  the band. After the step the vehicle wanders as it hovers, and Table 14.1 says how much:
  `settling_band` flies the Test 1 hover of the plant (4 seeded 450-s hovers per controller,
  the plant that the scorecard holds to Table 14.1) and finds its longest stretch inside
  the band. When that stretch is shorter than the flown cell needs, a vehicle that hovers
  as flown cannot settle as printed. The band of a report that read settling off a plot,
  or off smoothed data, was wider: `settling_times` scores the cells with other bands.
- **The PID z overshoot** (Table 14.2: 13 % and 20 %). The position loop of Table 10.1 is
  ``v_ref = Kp e + Ki int e``; with a perfect vertical velocity loop (``v = v_ref``) the
  closed loop is ``(Kp s + Ki) / (s^2 + Kp s + Ki)``, whose overshoot depends on Kp and Ki
  alone (25.7 % for the printed 0.45 and 0.15). A velocity loop with a lag
  ``1 / (tau s + 1)`` or a delay only adds overshoot (`z_overshoot_floor` computes the least
  over a family of both), so no plant flown with the printed gains overshoots less.

`unreachable` names, for one cell key of `validation.held_out`, the reason the printed
value cannot be reached, or "" where no demonstration holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import pandas as pd

from quadmodel.memo import memo
from quadmodel import published
from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import Parameters
from quadmodel.studies import calibrate
from quadmodel.studies.campaign import CONTROLLERS, step_table

__all__ = ["InconsistencyError", "SETTLING_BAND", "STEP_WINDOW", "STEP_SIZES", "LAG_TAUS",
           "LAG_DELAYS", "OvershootFloor", "z_overshoot_floor", "settling_band",
           "settling_times", "unreachable"]

#: The settling band of Tables 14.2 and 14.3: a fraction of the step (campaign.step_table).
SETTLING_BAND = 0.02
#: Each step of Tests 3-5 is measured until the next event, 15 s later [s].
STEP_WINDOW = 15.0
#: Step sizes of Tests 3-5 [m] (App. A.4: 1 m in x and y, 0.5 m in z).
STEP_SIZES = {"x": 1.0, "y": 1.0, "z": 0.5}
#: The velocity-loop lags [s] and delays [s] `z_overshoot_floor` searches.
LAG_TAUS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
LAG_DELAYS = (0.0, 0.04, 0.08, 0.12, 0.2, 0.3)


class InconsistencyError(QuadmodelError):
    """A demonstration asked of gains or a plant it cannot use."""


@dataclass(frozen=True)
class OvershootFloor:
    """The PID z step overshoot [%] with a perfect velocity loop (`perfect`) and the least
    over the lags and delays searched (`least`, at `tau` [s] and `delay` [s])."""

    perfect: float
    least: float
    tau: float
    delay: float


def _overshoot(kp: float, ki: float, tau: float, delay: float) -> float:
    position = ct.tf([kp, ki], [1.0, 0.0])
    velocity = ct.tf([1.0], [tau, 1.0]) if tau > 0 else ct.tf([1.0], [1.0])
    if delay > 0:
        velocity = velocity * ct.tf(*ct.pade(delay, 5))
    closed = ct.feedback(position * velocity * ct.tf([1.0], [1.0, 0.0]), 1)
    if not np.all(np.real(ct.poles(closed)) < 0):
        return float("inf")
    # 20-ms samples: the peaks of this family come before 8 s, sampled to 0.001 % of
    # overshoot (measured against 5 ms); the 120-s horizon holds the slowest member's tail.
    return float(ct.step_info(closed, T=np.linspace(0.0, 120.0, 6001))["Overshoot"])


def z_overshoot_floor(p: Parameters | None = None, taus=LAG_TAUS, delays=LAG_DELAYS
                      ) -> OvershootFloor:
    """The overshoot floor of the PID z step (module docstring) for the position gains
    ``pid_kp_z`` [(m/s)/m] and ``pid_ki_z`` [(m/s)/(m s)] of `p` (Table 10.1)."""
    p = p or Parameters()
    kp, ki = float(p.pid_kp_z), float(p.pid_ki_z)
    if not (kp > 0 and ki > 0):
        raise InconsistencyError(f"the z position loop needs pid_kp_z > 0 and pid_ki_z > 0 "
                                 f"(Table 10.1: 0.45, 0.15), got {kp:g}, {ki:g}")
    return _floor(kp, ki, tuple(taus), tuple(delays))


@memo(16)
def _floor(kp, ki, taus, delays) -> OvershootFloor:
    grid = [(_overshoot(kp, ki, t, d), t, d) for t in taus for d in delays]
    least, tau, delay = min(grid)
    return OvershootFloor(_overshoot(kp, ki, 0.0, 0.0), least, tau, delay)


def _longest_run(inside: np.ndarray) -> int:
    """The longest run of True in a boolean array, in samples."""
    padded = np.concatenate([[False], inside, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return int(np.max(edges[1::2] - edges[::2])) if edges.size else 0


def settling_band(p: Parameters, seeds=calibrate.SEEDS) -> pd.DataFrame:
    """The Test 1 hover of plant `p` against the 2 % settling band, one row per
    (controller, axis): ``band`` [m], ``hover_mean`` [m] (simulated mean |error|),
    ``flown_mean`` [m] (Table 14.1), ``outside`` (share of the hover outside the band) and
    ``longest`` [s] (the longest stretch inside it over the `seeds`' hovers)."""
    t, errors = calibrate.hover_errors([p] * (len(seeds) * len(CONTROLLERS)),
                                       calibrate.run_ids(seeds),
                                       [c for _ in seeds for c in CONTROLLERS])
    dt = float(t[1] - t[0])
    controllers = np.array([c for _ in seeds for c in CONTROLLERS])
    rows = []
    for c in CONTROLLERS:
        err = errors[controllers == c]
        for j, a in enumerate(calibrate.AXES):
            band = SETTLING_BAND * STEP_SIZES[a]
            inside = np.abs(err[:, :, j]) <= band
            rows.append(dict(controller=c, axis=a, band=band,
                             hover_mean=float(np.mean(np.abs(err[:, :, j]))),
                             flown_mean=published.flight_value("14.1", c, a, "mean_abs"),
                             outside=float(1.0 - inside.mean()),
                             longest=max(_longest_run(row) for row in inside) * dt))
    return pd.DataFrame(rows)


@memo(4, copy=True)
def _settling_band(p: Parameters) -> pd.DataFrame:
    return settling_band(p).set_index(["controller", "axis"])


def settling_times(p: Parameters, bands=(0.02, 0.05, 0.10), seeds=(0, 1, 2, 3),
                   smooth: float = 0.0) -> pd.DataFrame:
    """Settling times [s] of the Tests 3-5 steps of plant `p` for each band of `bands`
    (fractions of the step), median over `seeds` (inf when most never settle), after a
    centred moving average of `smooth` seconds (0: none): one row per (controller, axis,
    direction), a column per band, and the flown value."""
    from quadmodel.studies import validation

    rows = []
    for s, campaign in zip(seeds, validation.fly(p, seeds, tests=(3, 4, 5))):
        for band in bands:
            steps = step_table(campaign, settling=band, smooth=smooth)
            rows.append(steps.assign(band=band, seed=s, settling=steps["settling_time"]
                                     .where(steps["settled"], np.inf)))
    table = (pd.concat(rows).groupby(["controller", "axis", "direction", "band"])
             ["settling"].median().unstack("band"))
    table["flown"] = [published.flight_value("14.2" if c == "PID" else "14.3", c, a,
                                             "settling_time", d)
                      for c, a, d in table.index]
    return table


def unreachable(key: tuple, p: Parameters) -> str:
    """Why the printed value of the held-out cell `key` (table, controller, axis,
    direction, metric) cannot be reached by plant `p` with its gains, or "" when no
    demonstration of the module docstring holds."""
    table, controller, axis, direction, metric = key
    if metric == "settling_time" and table in ("14.2", "14.3"):
        flown = published.flight_value(table, controller, axis, metric, direction)
        row = _settling_band(p).loc[(controller, axis)]
        needed = STEP_WINDOW - flown
        if row["longest"] < needed:
            return (f"settling at {flown:g} s needs {needed:g} s inside the "
                    f"{100 * row['band']:.0f}-cm band, but a hover as flown (Table 14.1 mean "
                    f"|error| {100 * row['flown_mean']:.1f} cm; this plant's "
                    f"{100 * row['hover_mean']:.1f} cm) stays inside it at most "
                    f"{row['longest']:.1f} s and is outside {100 * row['outside']:.0f} % of "
                    "the time")
    if (table, controller, axis, metric) == ("14.2", "PID", "z", "overshoot"):
        flown = published.flight_value(table, controller, axis, metric, direction)
        tol = published.flight_tolerance(*key)
        floor = z_overshoot_floor(p)
        if floor.least > flown + tol:
            return (f"the printed z gains (Kp {p.pid_kp_z:g}, Ki {p.pid_ki_z:g}) overshoot "
                    f"{floor.perfect:.1f} % with a perfect velocity loop and at least "
                    f"{floor.least:.1f} % with any lag or delay searched, above the flown "
                    f"{flown:g} % + {tol:g}")
    return ""
