"""Chapter 16 flown: seeded landings on (and take-offs from) the moving platform, judged by
the touchdown criteria, with the ch. 15 descent without landing logic as the baseline.

Ch. 15 could not land "due to the rather large deviations from the reference when the quad
rotor is lowered to the height where ground effect is present". `fly_landings` flies B
landings at once on the flight twin (`twin.load_twin`: the calibrated plant's coloured
disturbances with the drag, thrust gain, latency and motor lag fitted to all ch. 14 cells)
with, per run ``r`` of a call seeded ``seed``:

* the vehicle's Vicon noise (ch. 1.3 precision) and dropouts (`simulate.Dropouts`'
  illustrative rate, two in 40 s as Fig. 8.4 shows two in one test), seeded as `simulate`
  seeds them (``spawn_key=(r,)`` and ``(r, 1)``), the disturbances as
  `disturbances.DisturbedPlant` (``(r, 2)``);
* a mass drawn uniformly within ``+-mass_spread`` (default 10 %) of ``m``, a platform path
  `platform.random_path` at the setup's speed from a start drawn inside the arena, and
  the vehicle's start offset from the platform, all from ``SeedSequence(seed,
  spawn_key=(r, 5))``; the platform's Vicon noise from ``(r, 4)``.

So a run's numbers depend on ``(seed, r)`` and the setup only, not on its batch.

The plant is `simulate`'s nonlinear plant with its additions, plus the surface below
(`disturbances.GroundLoad`, per sample): each rotor's thrust ratio from its own clearance
above the pad or the floor (`quadmodel.model.ground_effect`), the moments of partial
coverage at the pad's edge, and disturbances that grow near the surface
(`Parameters.ge_turbulence`). Contact is geometric: the skids' centre lies
``Parameters.skid_drop`` below the body origin along ``z_b``; it touches down when it
reaches the pad's top over the pad, and touching the floor (or a rotor hub reaching the
pad's top height beside its edge) is a crash. The first contact ends a run's flight (the
pad holds the vehicle; no bounce model): the touchdown state is judged there by
`landing.judge_touchdown`. A run ends at a crash, `landing.TOUCHDOWN_SETTLE` after a
touchdown (motors off), when a take-off is airborne, or at the horizon; then it is frozen
(state, supervisor, trace) while its batch flies on, so its row is the same in any batch.

Two ways to land (`LandingSetup.supervised`):

* **supervised** (ch. 16.1-16.2, new): the supervisor of `landing` (`landing.step_batch`)
  decides when to descend from the tracking error to the platform estimate and its
  covariance; the reference leads the platform by the loop's lag with the steady-state
  Kalman predictor of `estimators` (constant-velocity model), run online on the platform's
  noisy Vicon positions; the collective is compensated for the modelled ground effect
  (`quadmodel.control.descent.feedforward_stick`) when ``compensate``. Two additions
  (new, both on by default) design the controller on what the flights identified, the
  default plant of `twin.load_twin`, whatever plant is flown:

  - ``feedforward``: the platform's estimated velocity reaches the controller as its
    velocity feed-forward (`LQController.step`'s and `PIDController.step`'s ``v_ref``),
    held against the identified drag (`assumed_drag`), and the lead shrinks to the lag
    left with it (`Loop.tracking`, `pid.pid_closed_loop` with feed-forward). Without it
    the vehicle trails the platform by the tilt its position error must command against
    the drag (13 cm at 0.3 m/s on the default plant). The descent's rate is not fed
    forward: with it the height loop overshoots the final-descent ramp (0.54 m/s at
    contact against the 0.5 m/s limit, measured on a 110-ms-delay ensemble plant).
  - ``thrust_compensation``: the collective assumes the identified collective-to-thrust
    gain (`assumed_thrust_gain`, about a third of eq. A.4's slope), so the height loop
    commands the force it was designed for.
* **unsupervised** (ch. 15's attempt, the baseline): Test 8's reference (eq. 12.1 with the
  exact platform path, lambda = 1) and, from the landing command on, a height reference
  that descends at `landing.FINAL_DESCENT_RATE` onto the pad; no compensation.

Units: metres, seconds, radians; earth z down (height is ``-z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
import pandas as pd

from quadmodel.control import descent
from quadmodel.errors import QuadmodelError
from quadmodel.model import ground_effect
from quadmodel.model.parameters import ParameterError, Parameters, finite_number
from quadmodel.simulation import disturbances, estimators, landing
from quadmodel.simulation.platform import AREA, random_path
from quadmodel.simulation.scenarios import make_controllers
from quadmodel.simulation.simulate import NOISE_CHUNK, Dropouts, StackedParameters
from quadmodel.simulation.surface import (LIFT_OFF, Surface, body_axes, earth_velocity,
                                          rest_on_pad)
from quadmodel.studies.campaign import FLIGHT_VICON_VARIANCE
from quadmodel.studies.landing_guidance import (assumed_drag, assumed_thrust_gain,
                                                predictor_for, straight_window)
from quadmodel.studies.twin import load_twin

__all__ = ["LandingCampaignError", "min_speed", "MIN_SPEED", "ARENA_RANGE", "MAX_SPEED",
           "TASKS", "CONTROLLERS", "START_OFFSET", "MASS_SPREAD", "TAKE_OFF_TIMEOUT",
           "LandingSetup", "LandingRuns", "FIXED_SENSING", "flight_parameters",
           "with_latency", "fly_landings", "CHUNK", "run_landings", "SPEEDS", "sweep",
           "summary", "figure_landing", "worker_pool"]

#: What a run flies: a landing from tracking flight, or a take-off from the pad.
TASKS = ("land", "take-off")
CONTROLLERS = ("LQ", "PID")
#: [m] The vehicle starts within this horizontal distance of the platform (a landing
#: command given while tracking: Test 8's mean tracking error is of this order, Table 14.4).
START_OFFSET = 0.3
#: Relative mass spread of the Monte Carlo (issue 12: mass +-10 %).
MASS_SPREAD = 0.10
#: [s] A take-off must reach the tracking height within this time.
TAKE_OFF_TIMEOUT = 10.0
def min_speed(arena: float = AREA) -> float:
    """[m/s] The slowest platform the predictor can be tuned for in the square `arena` [m]:
    its statistics (`estimators.platform_statistics`) need each path, which starts at the
    arena's centre, to reach a wall within its duration, and the farthest wall point, a
    corner, lies ``arena / sqrt(2)`` away. Rounded up to 0.1 mm/s."""
    return math.ceil(arena / math.sqrt(2) / estimators.STATISTICS_DURATION * 1e4) / 1e4


#: [m/s] `min_speed` of the report's 2 m arena.
MIN_SPEED = min_speed()
#: [m] The arenas the study flies: from the report's 2 m (the Vicon volume) to 10 m.
ARENA_RANGE = (1.0, 10.0)
#: [m/s] The fastest platform of the study (the Create's top speed is 0.5 m/s).
MAX_SPEED = 1.0
#: Samples the platform path extends beyond the flight (the predictor's lead).
_PATH_MARGIN = 5.0


class LandingCampaignError(QuadmodelError):
    """A landing setup or run count the Monte Carlo cannot fly."""


@dataclass(frozen=True)
class LandingSetup:
    """One landing system on one platform: platform `speed` [m/s]; `controller` ("LQ" or
    "PID", the printed designs); `supervised` (the ch. 16.1 supervisor, else the ch. 15
    plain descent); `compensate` (ground-effect feed-forward); ground-effect `model`
    (`ground_effect.MODELS` or "none"); `task` ("land" or "take-off"); `duration` [s]
    (the touchdown deadline after the landing command, `landing.TIMEOUT`); `mass_spread`;
    `arena` [m] (the side of the square the platform drives in, App. A.4.2's 2 m);
    `feedforward` and `thrust_compensation` (supervised only: the platform's estimated
    velocity fed forward against the identified drag; the collective scaled by the
    identified thrust gain; module docstring)."""

    speed: float = 0.3
    controller: str = "LQ"
    supervised: bool = True
    compensate: bool = True
    model: str = "cheeseman_bennett"
    task: str = "land"
    duration: float = landing.TIMEOUT
    mass_spread: float = MASS_SPREAD
    feedforward: bool = True
    thrust_compensation: bool = True
    arena: float = AREA

    def __post_init__(self):
        finite_number(self.arena, "arena", LandingCampaignError, positive=True)
        if not ARENA_RANGE[0] <= self.arena <= ARENA_RANGE[1]:
            raise LandingCampaignError(f"arena must be in [{ARENA_RANGE[0]:g}, "
                                       f"{ARENA_RANGE[1]:g}] m (the report's is {AREA:g} m), "
                                       f"got {self.arena}")
        finite_number(self.speed, "speed", LandingCampaignError, nonnegative=True)
        low = min_speed(self.arena)
        if not low <= self.speed <= MAX_SPEED:
            raise LandingCampaignError(
                f"speed must be in [{low:g}, {MAX_SPEED:g}] m/s (the platform of Test 8 "
                f"drives 0.3 m/s; slower than {low:g} m/s no path of the predictor's "
                f"statistics reaches a wall of the {self.arena:g} m arena), got {self.speed}")
        if self.controller not in CONTROLLERS:
            raise LandingCampaignError(f"controller must be one of {CONTROLLERS}, got "
                                       f"{self.controller!r}")
        if self.model not in ground_effect.MODELS + ("none",):
            raise LandingCampaignError(f"model must be one of {ground_effect.MODELS} or "
                                       f"'none', got {self.model!r}")
        if self.task not in TASKS:
            raise LandingCampaignError(f"task must be one of {TASKS}, got {self.task!r}")
        finite_number(self.duration, "duration", LandingCampaignError, positive=True)
        finite_number(self.mass_spread, "mass_spread", LandingCampaignError,
                      nonnegative=True)
        for name in ("supervised", "compensate", "feedforward", "thrust_compensation"):
            if not isinstance(getattr(self, name), bool):
                raise LandingCampaignError(f"{name} must be True or False, got "
                                           f"{getattr(self, name)!r}")
        if self.mass_spread >= 0.5:
            raise LandingCampaignError(f"mass_spread must be below 0.5, got "
                                       f"{self.mass_spread}")


@dataclass(frozen=True)
class LandingRuns:
    """The outcome of `fly_landings`: one row per run in `table` (run, mass, success,
    failure, time [s] of touchdown after the command or NaN, offset_x/offset_y [m] skid
    centre minus pad centre at contact, v_rel_x/y/z [m/s], roll/pitch [rad] at contact,
    aborts, floor_contact, final phase) and, for the runs asked for with ``record=``, the
    traces in `traces` (t, vehicle x/y/z, platform x/y, skid height above the pad, phase
    code per sample; phases `landing.PHASES`)."""

    setup: LandingSetup
    seed: int
    table: pd.DataFrame
    traces: dict = field(default_factory=dict)

    @property
    def rate(self) -> landing.SuccessRate:
        return landing.success_rate(int(self.table["success"].sum()), len(self.table))


#: Sensing the landings fix: the flights' Vicon precision (ch. 1.3) and the dropout model of
#: `simulate.Dropouts` (its illustrative default rate and length), whatever the parameters
#: say; `flight_parameters` refuses parameters that set these fields otherwise, rather than
#: fly something else than asked.
FIXED_SENSING = ("vicon_variance", "dropout_rate", "dropout_duration")


def flight_parameters(params: Parameters | None = None) -> Parameters:
    """The plant the landings fly: `params` (default: the flight twin of
    `twin.load_twin`) at the flights' Vicon variance. Parameters whose
    `FIXED_SENSING` fields differ from ``Parameters()`` (other than the flights' variance
    itself) are refused: the landings would ignore them."""
    p = load_twin() if params is None else params
    if not isinstance(p, Parameters):
        raise LandingCampaignError(f"params must be Parameters, got {type(p).__name__}")
    defaults = Parameters()
    changed = [k for k in FIXED_SENSING if getattr(p, k) != getattr(defaults, k)
               and not (k == "vicon_variance" and p.vicon_variance == FLIGHT_VICON_VARIANCE)]
    if changed:
        raise LandingCampaignError(
            f"{', '.join(changed)}: the landings fly ch. 1.3's Vicon precision (variance "
            f"{FLIGHT_VICON_VARIANCE:.3g}) and their own dropouts ({Dropouts.rate:g}/s of "
            f"{1000 * Dropouts.mean_duration:g} ms), not these fields; other sensing is not "
            "modelled in the landing study yet: drop the --set")
    return p.replace(vicon_variance=FLIGHT_VICON_VARIANCE)


def with_latency(p: Parameters, seconds: float) -> Parameters:
    """`p` with `seconds` [s] of stick-to-thrust latency added to its pure delay
    (`Parameters.delay_samples`); the simulator delays by whole samples, so `seconds` must
    be a whole number of samples of ``p.T``."""
    seconds = finite_number(seconds, "latency", LandingCampaignError, nonnegative=True)
    samples = round(seconds / p.T)
    if abs(samples * p.T - seconds) > 1e-9:
        raise LandingCampaignError(f"latency must be whole samples of T = {p.T:g} s (e.g. "
                                   f"{samples * p.T:g}), got {seconds:g} s")
    try:
        return p.replace(delay_samples=p.delay_samples + samples)
    except ParameterError as exc:
        raise LandingCampaignError(f"latency {seconds:g} s: {exc}") from None


def _run_ids(runs) -> np.ndarray:
    if isinstance(runs, (int, np.integer)) and not isinstance(runs, bool):
        if runs < 1:
            raise LandingCampaignError(f"runs must be >= 1, got {runs}")
        return np.arange(int(runs))
    ids = np.asarray(runs)
    if ids.ndim != 1 or ids.size == 0 or ids.dtype.kind not in "iu" or np.any(ids < 0):
        raise LandingCampaignError(f"runs must be a count >= 1 or run indices >= 0, got "
                                   f"{runs!r}")
    return ids.astype(np.int64)


def _draws(run: int, seed: int, setup: LandingSetup, T: float, duration: float):
    """Mass factor, platform path, vehicle start offset of one run (module docstring)."""
    g = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(run), 5)))
    mass = 1.0 + setup.mass_spread * (2.0 * g.random() - 1.0)
    inner = 0.5 * setup.arena - 0.3
    start = g.uniform(-inner, inner, size=2)
    path_seed = int(g.integers(0, 2**31 - 1))
    angle, radius = g.uniform(-math.pi, math.pi), START_OFFSET * math.sqrt(g.random())
    path = random_path(duration, path_seed, T, setup.speed, start=start, area=setup.arena)
    offset = radius * np.array([math.cos(angle), math.sin(angle)])
    return mass, path, offset


class _Noise:
    """Per-run standard normal streams ``(B, 6)`` per sample, drawn in `NOISE_CHUNK` blocks
    (the same stream `simulate` draws for ``spawn_key``)."""

    def __init__(self, run_ids, seed: int, key: tuple, width: int):
        self.gens = [np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(r),)
                                                                  + key)) for r in run_ids]
        self.buf = np.empty((len(run_ids), NOISE_CHUNK, width))
        self.block = self.buf.transpose(1, 0, 2)

    def at(self, k: int) -> np.ndarray:
        if k % NOISE_CHUNK == 0:
            for g, b in zip(self.gens, self.buf):
                g.standard_normal(out=b)
        return self.block[k % NOISE_CHUNK]


def _with_mass(p: Parameters, factor: float) -> Parameters:
    try:
        return p.replace(m=p.m * factor)
    except ParameterError as exc:
        raise LandingCampaignError(f"a run's mass {p.m * factor:.3g} kg (m = {p.m:g} kg "
                                   f"times {factor:.3f}) is not a vehicle these parameters "
                                   f"describe ({exc}); lower mass_spread or m") from None


def _check_record(record, ids) -> list[int]:
    rec = [int(r) for r in record]
    missing = sorted(set(rec) - set(ids.tolist()))
    if missing:
        raise LandingCampaignError(f"record asks for runs {missing} that are not flown")
    return rec


def fly_landings(setup: LandingSetup | None = None, runs=1000, seed: int = 0, *,
                 params: Parameters | None = None, design=None, record=(),
                 substeps: int = 4) -> LandingRuns:
    """Fly `runs` seeded landings (or take-offs) of `setup` (module docstring) and judge
    them. `runs`: a count or run indices; `params`: the plant (default
    `flight_parameters`); `design`: the LQ design (default the printed one); `record`: run
    indices whose traces to keep; `substeps`: RK4 steps per sample."""
    setup = LandingSetup() if setup is None else setup
    if not isinstance(setup, LandingSetup):
        raise LandingCampaignError(f"setup must be a LandingSetup, got {setup!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise LandingCampaignError(f"seed must be a whole number >= 0, got {seed!r}")
    ids = _run_ids(runs)
    rec = _check_record(record, ids)
    p0 = flight_parameters(params)
    T, B = p0.T, ids.size
    take_off = setup.task == "take-off"
    horizon = TAKE_OFF_TIMEOUT if take_off else setup.duration
    N = int(round(horizon / T))
    draws = [_draws(r, seed, setup, T, horizon + _PATH_MARGIN) for r in ids]
    mass = np.array([d[0] for d in draws])
    plants = StackedParameters([_with_mass(p0, f) for f in mass])
    K = N + 1
    px = np.stack([d[1].x[:K] for d in draws]), np.stack([d[1].y[:K] for d in draws])
    pv = np.stack([d[1].vx[:K] for d in draws]), np.stack([d[1].vy[:K] for d in draws])
    feedforward = setup.supervised and setup.feedforward
    ctrl = make_controllers(
        p0, design, drag=assumed_drag(setup.speed) if feedforward else 0.0,
        thrust_gain=(assumed_thrust_gain() if setup.supervised and setup.thrust_compensation
                     else 1.0))[setup.controller]()
    surface = Surface(p0, setup.model)
    base = p0.platform_height + p0.skid_drop          # body-origin height with skids on pad

    x = np.zeros((B, 15))
    x[:, 0], x[:, 1] = px[0][:, 0], px[1][:, 0]
    if take_off:
        x[:, 2] = -base
        x[:, 6], x[:, 7] = pv[0][:, 0], pv[1][:, 0]
        phase0 = landing.Phase.TAKE_OFF
    else:
        x[:, :2] += np.stack([d[2] for d in draws])
        x[:, 2] = -(landing.TRACK_HEIGHT + base)
        phase0 = landing.Phase.TRACK
    plant = disturbances.DisturbedPlant(plants, ids, seed, T, substeps, False)
    noise = _Noise(ids, seed, (), 6)
    pad_noise = _Noise(ids, seed, (4,), 2)
    sigma_v = math.sqrt(p0.vicon_variance)
    drop = np.stack([Dropouts().mask(int(r), seed, K, T) for r in ids])

    pred, lead = predictor_for(p0, setup.controller, setup.speed, feedforward, setup.arena)
    n = pred.Phi.shape[0]
    xf = np.zeros((B, 2, n))                          # x_hat(k|k-1) per axis
    xf[:, 0, 0], xf[:, 1, 0] = px[0][:, 0], px[1][:, 0]
    state = landing.start_batch(B, 0.0, phase0)
    sigma = np.full(B, pred.sigma)
    h_cmd = -x[:, 2] - base
    hold_xy = x[:, :2].copy()

    active = np.ones(B, dtype=bool)
    on_pad = np.zeros(B, dtype=bool)
    lifted = ~np.full(B, take_off)                    # take-off: contact counts once airborne
    touch_t = np.full(B, np.nan)
    crashed = np.zeros(B, dtype=bool)
    at_touch = np.full((B, 15), np.nan)
    pad_v_touch = np.full((B, 2), np.nan)
    pad_xy_touch = np.full((B, 2), np.nan)
    airborne_t = np.full(B, np.nan)
    last = np.full(B, N)                              # a run's own last sample (its end)
    traces = {r: [] for r in rec}
    rows = {r: i for i, r in enumerate(ids.tolist())}
    buf = np.empty((2, B, 15))
    for k in range(K):
        t = k * T
        pad_xy = np.column_stack([px[0][:, k], px[1][:, k]])
        pose = surface.pose(x, pad_xy)
        touch, crash = surface.contact(pose)
        touch &= active & lifted
        crash &= active
        newly = touch | crash
        on_pad |= touch
        if newly.any():
            touch_t[touch] = t
            crashed |= crash
            at_touch[newly] = x[newly]
            pad_v_touch[newly] = np.column_stack([pv[0][newly, k], pv[1][newly, k]])
            pad_xy_touch[newly] = pad_xy[newly]
            last[newly] = [k if c else _settled(k, T, N) for c in crash[newly]]
        y = x[:, :6] + sigma_v * noise.at(k)
        y[drop[:, k], 3:] = 0.0
        z_pad = pad_xy + math.sqrt(pred.r) * pad_noise.at(k)
        # The filter: x_hat(k|k) = x_hat(k|k-1) + M (z - H x_hat(k|k-1)).
        upd = xf + pred.M[None, None, :] * (z_pad - xf[:, :, 0])[:, :, None]
        est_now = upd[:, :, 0]
        # The platform cannot leave its territory (App. A.4.2): a lead past the boundary
        # would fly the vehicle beyond the wall the platform stops at.
        est_lead = np.clip(upd @ pred.F[0], -0.5 * setup.arena, 0.5 * setup.arena)
        xf = upd @ pred.Phi.T
        h_meas = -y[:, 2] - base
        if setup.supervised:
            window = straight_window(upd[:, :, 0], upd[:, :, 1], setup.speed, setup.arena)
            # A vehicle that has touched down rests on the pad: contact holds from then on.
            new, cmd = landing.step_batch(state, t, est_now - y[:, :2], sigma, h_meas,
                                          on_pad, window)
            # A run past its own last sample keeps the supervisor state it ended with.
            state = new if last.min() >= k else landing.SupervisorBatch(**{
                f.name: np.where(last >= k, getattr(new, f.name), getattr(state, f.name))
                for f in fields(new)})
            h_ref, rate, track = cmd.h_ref, cmd.rate, cmd.track
            ref_xy = np.where(track[:, None], est_lead, hold_xy)
            v_xy = np.where(track[:, None], upd[:, :, 1], 0.0)
        else:
            h_ref = np.zeros(B)
            rate = np.full(B, landing.FINAL_DESCENT_RATE)
            ref_xy = pad_xy + np.column_stack([pv[0][:, k], pv[1][:, k]])  # eq. 12.1, lambda 1
        lifted |= -x[:, 2] - base > LIFT_OFF
        if take_off:
            up = active & np.isnan(airborne_t) & (state.phase == landing.PHASES.index(
                landing.Phase.TRACK))
            airborne_t[up], last[up] = t, k           # airborne: the take-off has ended
        active &= ~newly
        if take_off:
            active &= np.isnan(airborne_t)
        for r in [r for r in rec if k <= last[rows[r]]]:
            i = rows[r]
            traces[r].append((t, *x[i, :3], *pad_xy[i], -x[i, 2] - base,
                              int(state.phase[i]) if setup.supervised else -1))
        if k >= last.max():
            break
        step = np.clip(h_ref - h_cmd, -rate * T, rate * T)
        h_cmd = h_cmd + step
        r_now = np.column_stack([ref_xy, -(h_cmd + base), np.zeros(B)])
        if not k:
            ctrl.reset(y)
        # The reference's own velocity: the platform's estimate while tracking (the
        # descent's rate is not fed forward, module docstring).
        v_ref = np.column_stack([v_xy, np.zeros(B)]) if feedforward else None
        u = np.array(ctrl.step(y, r_now, v_ref))
        if setup.supervised and setup.compensate and setup.model != "none":
            u[:, 2] = descent.feedforward_stick(u[:, 2], np.maximum(h_meas + p0.skid_drop,
                                                                    1e-3), p0, setup.model)
        load = surface.load(pose, active)
        plant.step(x, u, k, t, buf, ground=load)
        x_next = buf[1]
        x_next[~active] = x[~active]
        if take_off:
            rest_on_pad(x_next, ~lifted & (x_next[:, 2] > -base), -base,
                         px[0][:, k + 1], px[1][:, k + 1], pv[0][:, k + 1], pv[1][:, k + 1])
        x = x_next.copy()
        if not np.all(np.isfinite(x[active])):
            raise LandingCampaignError("a landing's state became non-finite: the plant or "
                                       "controller diverged")
    table = _judge(ids, p0.m * mass, setup, touch_t, crashed, at_touch, pad_v_touch,
                   pad_xy_touch, state, airborne_t, surface)
    frames = {r: pd.DataFrame(v, columns=["t", "x", "y", "z", "pad_x", "pad_y", "h",
                                          "phase"]) for r, v in traces.items()}
    return LandingRuns(setup, int(seed), table, frames)


def _settled(k: int, T: float, N: int) -> int:
    """The sample (<= `N`) at which `landing.step_batch` turns off a touchdown's motors."""
    j = k
    while j < N and j * T - k * T < landing.TOUCHDOWN_SETTLE:
        j += 1
    return j


def _judge(ids, mass, setup, touch_t, crashed, at_touch, pad_v, pad_xy, state, airborne_t,
           surface) -> pd.DataFrame:
    """One row per run (see `LandingRuns`)."""
    rows = []
    aborts = np.asarray(state.aborts) if setup.supervised else np.zeros(ids.size, int)
    for i, r in enumerate(ids):
        xs = at_touch[i]
        contact = not np.isnan(xs[0])
        if contact:
            skid = xs[:3] + surface.drop * body_axes(xs[None])[2][0]
            offset = skid[:2] - pad_xy[i]
            v = earth_velocity(xs[None])[0]
            v_rel = np.array([v[0] - pad_v[i, 0], v[1] - pad_v[i, 1], v[2]])
            roll, pitch = float(xs[3]), float(xs[4])
        else:
            offset, v_rel, roll, pitch = np.full(2, np.nan), np.full(3, np.nan), np.nan, np.nan
        if setup.task == "take-off":
            ok = not crashed[i] and not np.isnan(airborne_t[i])
            failure = None if ok else ("floor contact" if crashed[i] else "timeout")
            time = airborne_t[i]
        else:
            time = None if (crashed[i] or not contact) else float(touch_t[i])
            verdict = landing.judge_touchdown(
                offset if time is not None else np.zeros(2),
                v_rel if time is not None else np.zeros(3),
                roll if time is not None else 0.0, pitch if time is not None else 0.0,
                floor_contact=bool(crashed[i]), time=time, aborts=int(aborts[i]))
            ok = verdict.success
            failure = None if ok else verdict.failure.value
            time = touch_t[i]
        rows.append(dict(run=int(r), mass=float(mass[i]), success=bool(ok), failure=failure,
                         time=float(time) if time is not None else np.nan,
                         offset_x=offset[0], offset_y=offset[1], v_rel_x=v_rel[0],
                         v_rel_y=v_rel[1], v_rel_z=v_rel[2], roll=roll, pitch=pitch,
                         aborts=int(aborts[i]), floor_contact=bool(crashed[i]),
                         phase=(landing.PHASES[int(state.phase[i])].value
                                if setup.supervised else "")))
    return pd.DataFrame(rows)


#: Runs per chunk of `run_landings` (a chunk is one batched `fly_landings` call).
CHUNK = 250


def _fly_chunk(kwargs: dict) -> pd.DataFrame:
    return fly_landings(**kwargs).table


def _ignore_interrupt() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_pool(workers: int):
    """A ``ProcessPoolExecutor`` of `workers` processes for `run_landings` whose workers
    ignore Ctrl-C: the terminal sends SIGINT to the whole process group, and the parent,
    not each worker with its own traceback, decides what stops."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, initializer=_ignore_interrupt)


def run_landings(setup: LandingSetup | None = None, runs=1000, seed: int = 0, *,
                 params: Parameters | None = None, executor=None, chunk: int = CHUNK,
                 progress: bool = False) -> LandingRuns:
    """`fly_landings` in chunks of `chunk` runs, on `executor` when given (a
    ``dask.distributed.Client`` or a ``concurrent.futures`` executor: anything whose
    ``submit(fn, arg).result()`` works), else here, with a progress bar on stderr when
    `progress`. Runs are seeded by ``(seed, run)``, so the table equals one `fly_landings`
    call's whichever way it is split (tested)."""
    from quadmodel.studies.campaign import progress_bar

    ids = _run_ids(runs)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise LandingCampaignError(f"chunk must be a whole number >= 1, got {chunk!r}")
    setup = LandingSetup() if setup is None else setup
    parts = [dict(setup=setup, runs=ids[i:i + chunk], seed=seed, params=params)
             for i in range(0, ids.size, chunk)]
    bar = progress_bar(ids.size, f"landings at {setup.speed:g} m/s") if progress else None
    tables = []
    futures = [executor.submit(_fly_chunk, kw) for kw in parts] if executor else None
    for j, kw in enumerate(parts):
        tables.append(futures[j].result() if futures else _fly_chunk(kw))
        if bar is not None:
            bar.update(len(kw["runs"]))
    if bar is not None:
        bar.close()
    return LandingRuns(setup, int(seed), pd.concat(tables, ignore_index=True))


#: [m/s] The platform speeds of the Monte Carlo (issue 12): 0.3 is Test 8's platform.
SPEEDS = (0.1, 0.2, 0.3, 0.4, 0.5)


def sweep(speeds=SPEEDS, runs=1000, seed: int = 0, *, setup: LandingSetup | None = None,
          params: Parameters | None = None, executor=None, chunk: int = CHUNK,
          progress: bool = False) -> pd.DataFrame:
    """`run_landings` of `setup` (default `LandingSetup()`) at each platform speed of
    `speeds`, every chunk of every speed submitted to `executor` at once when given: one
    `summary` row per speed (failure counts as columns). The same seeds at every speed
    (common random numbers), so the speeds differ by the platform only."""
    base = LandingSetup() if setup is None else setup
    setups = [replace(base, speed=float(v)) for v in speeds]
    if not setups:
        raise LandingCampaignError("speeds must name at least one platform speed")
    if executor is None:
        results = [run_landings(s, runs, seed, params=params, chunk=chunk, progress=progress)
                   for s in setups]
    else:
        ids = _run_ids(runs)
        jobs = [(s, [executor.submit(_fly_chunk, dict(setup=s, runs=ids[i:i + chunk],
                                                      seed=seed, params=params))
                     for i in range(0, ids.size, chunk)]) for s in setups]
        results = [LandingRuns(s, int(seed), pd.concat([f.result() for f in fs],
                                                      ignore_index=True)) for s, fs in jobs]
    # dict(s, **...) copies s after the pop: the summary's fields, then the failure counts.
    return pd.DataFrame([dict(s, **s.pop("failures")) for s in map(summary, results)])


def summary(result: LandingRuns) -> dict:
    """The success rate with its Wilson 95 % interval and the failure breakdown of
    `result`, as plain numbers (strict-JSON ready)."""
    rate = result.rate
    counts = result.table["failure"].value_counts()
    return {"task": result.setup.task, "speed": result.setup.speed,
            "controller": result.setup.controller, "supervised": result.setup.supervised,
            "runs": rate.runs, "successes": rate.successes, "rate": rate.rate,
            "wilson_low": rate.low, "wilson_high": rate.high,
            "failures": {f.value: int(counts.get(f.value, 0)) for f in landing.Failure}}


def figure_landing(result: LandingRuns, run: int):
    """One recorded landing of `result` (``record=[run]``) as a figure: top view of the
    vehicle and the pad, skid height above the pad against time, and the supervisor's
    phase timeline."""
    import matplotlib.pyplot as plt

    if run not in result.traces:
        raise LandingCampaignError(f"run {run} was not recorded: fly it with record=[{run}]")
    tr = result.traces[run]
    row = result.table.set_index("run").loc[run]
    fig, (top, height, phases) = plt.subplots(1, 3, figsize=(13, 4),
                                             gridspec_kw={"width_ratios": [1, 1.4, 1.4]})
    top.plot(tr["pad_x"], tr["pad_y"], color="0.5", lw=2, label="pad centre")
    top.plot(tr["x"], tr["y"], color="C0", lw=1, label="vehicle")
    top.plot(tr["x"].iloc[-1], tr["y"].iloc[-1], "o", color="C3", label="end")
    top.set(xlabel="x [m]", ylabel="y [m]", title="top view", aspect="equal")
    top.legend(fontsize=8)
    height.plot(tr["t"], tr["h"], color="C0")
    height.axhline(0.0, color="0.3", lw=0.8)
    height.set(xlabel="t [s] after the landing command", ylabel="skid height above pad [m]",
               title=f"{'success' if row['success'] else row['failure']}")
    if result.setup.supervised:
        names = [ph.value for ph in landing.PHASES]
        phases.step(tr["t"], tr["phase"], where="post", color="C2")
        phases.set_yticks(range(len(names)), names, fontsize=8)
        phases.set(xlabel="t [s]", title="supervisor phase")
    else:
        phases.set_axis_off()
        phases.text(0.5, 0.5, "no supervisor (ch. 15 descent)", ha="center")
    fig.tight_layout()
    return fig
