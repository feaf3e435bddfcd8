"""How the ch. 16 landing system leads the vehicle (notebook 16.6): the platform filter and
the reference's lead (`predictor_for`), how long the platform keeps its straight motion
(`straight_window`), and what the controller assumes of the plant (`assumed_drag`,
`assumed_thrust_gain`: what the flights identified, the default plant of `twin.load_twin`,
whatever plant is flown). `landing_campaign.fly_landings` flies them.

Units: metres, seconds; the platform's territory is ``+-AREA/2`` about the origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadmodel.memo import memo
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import estimators
from quadmodel.simulation.platform import AREA
from quadmodel.studies.campaign import FLIGHT_VICON_VARIANCE
from quadmodel.studies.twin import load_twin

__all__ = ["predictor_for", "assumed_drag", "assumed_thrust_gain", "straight_window"]


@dataclass(frozen=True)
class _Predictor:
    """The online platform filter of a supervised landing: per-axis steady-state gain `M`
    (n, 1), transition `Phi`, the lead transition `F`, the position sigma [m]."""

    M: np.ndarray
    Phi: np.ndarray
    F: np.ndarray
    sigma: float
    r: float


def predictor_for(p: Parameters, controller: str, speed: float, feedforward: bool = False,
                  arena: float = AREA) -> tuple[_Predictor, float]:
    """The constant-velocity platform filter for platform `speed` in the square `arena` [m]
    (its intensity measured on `estimators.platform_statistics` paths at that speed and in
    that arena) and its lead [s]: the phase delay
    of the printed `controller`'s tracking loop (with the velocity `feedforward` or without)
    at the platform's median velocity frequency (`estimators.loop_lag`, as notebook 16.2
    measures it). Memoised."""
    return _predictor(p, controller, float(speed), bool(feedforward), float(arena))


@memo(16)
def _predictor(p: Parameters, controller: str, speed: float, feedforward: bool,
               arena: float) -> tuple[_Predictor, float]:
    from quadmodel.control import pid
    from quadmodel.control.closedloop import Loop

    model, gain, omega = _platform_filter(p.T, speed, arena)
    loop = (Loop(p).tracking("x", feedforward) if controller == "LQ"
            else pid.pid_closed_loop(p, feedforward)[0, 0])
    # With the feed-forward the loop may lead its reference by a few ms (PID x: -0.04 s):
    # the predictor then shows the platform where it is, no lead.
    lead = max(estimators.loop_lag(loop, omega), 0.0)
    return (_Predictor(np.asarray(gain.M)[:, 0], np.asarray(model.Phi),
                       model.transition(lead), math.sqrt(gain.Pf[0, 0]), model.r), lead)


@memo(8)      # the same for every plant of one sample time (an ensemble's plants)
def _platform_filter(T: float, speed: float, arena: float):
    """The constant-velocity model of the platform at `speed` in `arena`, its steady-state
    gain and the platform's median velocity frequency [rad/s], measured on one set of the
    seeded statistics paths (the same paths for both measures)."""
    # The default arena's paths are drawn as before (no `area` argument): the same bits.
    paths = (estimators.statistics_paths(T=T, speed=speed) if arena == AREA
             else estimators.statistics_paths(T=T, speed=speed, area=arena))
    stats = estimators.platform_statistics(T=T, paths=paths)
    model = stats.models(T, FLIGHT_VICON_VARIANCE)["CV"]
    return (model, estimators.steady_state_gain(model),
            estimators.platform_frequency(T=T, paths=paths))


def assumed_drag(speed: float) -> float:
    """[N s/m] The horizontal drag the feed-forward holds the platform's velocity against:
    the default plant's (`twin.load_twin`: what the flights identified), its quadratic
    term as the secant at the platform's `speed`. The same whatever plant is flown, so a
    plant whose drag the flights did not pin down meets a controller that assumes the
    identified one."""
    twin = load_twin()
    return float(twin.drag_lin + twin.drag_quad * speed)


def assumed_thrust_gain() -> float:
    """The collective-to-thrust gain the landing controller assumes: the default plant's
    `Parameters.thrust_gain` (what the flights identified), whatever plant is flown."""
    return float(load_twin().thrust_gain)


def straight_window(position, velocity, speed: float, arena: float = AREA) -> np.ndarray:
    """[s] How long each platform keeps its present straight motion, from its estimated
    `position` and `velocity` ``(B, 2)``: the time to reach the territory's boundary
    (``+-arena/2`` about the origin, App. A.4.2), where the random platform stops and turns
    (`platform.random_path`); 0 while it is estimated slower than half its `speed` (it is
    stopped or turning, and will leave in an unknown direction)."""
    half = 0.5 * arena
    with np.errstate(divide="ignore", invalid="ignore"):
        to_wall = np.where(velocity > 0, (half - position) / velocity,
                           np.where(velocity < 0, (-half - position) / velocity, np.inf))
    window = np.maximum(to_wall.min(axis=1), 0.0)
    return np.where(np.hypot(velocity[:, 0], velocity[:, 1]) < 0.5 * speed, 0.0, window)
