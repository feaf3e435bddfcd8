"""The landing supervisor, the touchdown criteria and the success rate (issue 12, ch. 16.1)."""

import math

import numpy as np
import pytest

from quadmodel.errors import QuadmodelError
from quadmodel.simulation import estimators as E
from quadmodel.simulation import landing as L
from quadmodel.simulation.landing import Failure, Phase

INSIDE, OUTSIDE = 1 - 1e-9, 1 + 1e-9
GOOD = dict(offset=(0.0, 0.0), relative_velocity=(0.0, 0.0, 0.1), roll=0.0, pitch=0.0,
            floor_contact=False, time=20.0)


def judge(**kw):
    return L.judge_touchdown(**{**GOOD, **kw})


def test_a_good_landing_succeeds():
    r = judge()
    assert r.success and r.failure is None and r.failures == ()


@pytest.mark.parametrize("kw_inside, kw_outside, failure", [
    (dict(offset=(L.PAD_RADIUS * INSIDE / math.sqrt(2),) * 2),
     dict(offset=(L.PAD_RADIUS * OUTSIDE / math.sqrt(2),) * 2), Failure.MISSED_PAD),
    (dict(relative_velocity=(0, 0, -L.MAX_VERTICAL_SPEED * INSIDE)),
     dict(relative_velocity=(0, 0, -L.MAX_VERTICAL_SPEED * OUTSIDE)), Failure.HARD_TOUCHDOWN),
    (dict(relative_velocity=(0.6 * L.MAX_HORIZONTAL_SPEED * INSIDE,
                             0.8 * L.MAX_HORIZONTAL_SPEED * INSIDE, 0)),
     dict(relative_velocity=(0.6 * L.MAX_HORIZONTAL_SPEED * OUTSIDE,
                             0.8 * L.MAX_HORIZONTAL_SPEED * OUTSIDE, 0)),
     Failure.HARD_TOUCHDOWN),
    (dict(roll=-L.MAX_TILT * INSIDE), dict(roll=-L.MAX_TILT * OUTSIDE), Failure.TIPPED),
    (dict(pitch=L.MAX_TILT * INSIDE), dict(pitch=L.MAX_TILT * OUTSIDE), Failure.TIPPED),
    (dict(time=L.TIMEOUT * INSIDE), dict(time=L.TIMEOUT * OUTSIDE), Failure.TIMEOUT),
    (dict(time=L.TIMEOUT, aborts=L.ABORT_LOOP_ABORTS),
     dict(time=None, aborts=L.ABORT_LOOP_ABORTS), Failure.ABORT_LOOP),
    (dict(floor_contact=False), dict(floor_contact=True), Failure.FLOOR_CONTACT),
])
def test_each_criterion_at_its_boundary(kw_inside, kw_outside, failure):
    assert judge(**kw_inside).success
    r = judge(**kw_outside)
    assert not r.success and r.failure is failure and r.failures == (failure,)


def test_the_criteria_are_the_issues():
    assert (L.PAD_RADIUS, L.MAX_VERTICAL_SPEED, L.MAX_HORIZONTAL_SPEED, L.TIMEOUT) == \
        (0.15, 0.5, 0.3, 60.0)
    assert math.degrees(L.MAX_TILT) == pytest.approx(10.0)


def test_a_crash_outranks_the_rest_and_all_failures_are_listed():
    r = judge(offset=(0.3, 0), roll=0.5, relative_velocity=(0, 0, 2.0), floor_contact=True)
    assert r.failure is Failure.FLOOR_CONTACT
    assert r.failures == (Failure.FLOOR_CONTACT, Failure.MISSED_PAD, Failure.TIPPED,
                          Failure.HARD_TOUCHDOWN)
    # A timeout with fewer aborts than the loop count is a plain timeout.
    assert judge(time=None, aborts=L.ABORT_LOOP_ABORTS - 1).failure is Failure.TIMEOUT


@pytest.mark.parametrize("kw", [dict(offset=(0.0,)), dict(offset=(np.nan, 0.0)),
                                dict(relative_velocity="fast"), dict(roll=float("inf")),
                                dict(floor_contact=0), dict(time=-1.0), dict(aborts=-1),
                                dict(aborts=1.5)])
def test_judge_refuses_bad_input(kw):
    with pytest.raises(L.LandingError):
        judge(**kw)
    assert issubclass(L.LandingError, QuadmodelError)


# ---- The supervisor ----------------------------------------------------------------------

#: The platform estimator's steady-state position variance (Singer model, ch. 1.3 Vicon
#: noise) on each axis: what a real observation's covariance looks like.
PF = E.steady_state_gain(E.singer(0.05, 2.0)).Pf[0, 0]
T = 1 / 64                                                   # exact in binary: exact dwell times


def obs(t, e, h, contact=False, var=PF, window=math.inf):
    return L.Observation(t, (e, 0.0), np.eye(2) * var, h, -0.2, contact, window)


def fly(errors, heights, contacts=None, state=None, windows=None, states=None):
    """Feed a scripted sequence; return the states' phases and the last state (and every
    state after each sample into `states`, when given a list)."""
    state = state if state is not None else L.start(0.0)
    phases = [state.phase]
    for k, (e, h) in enumerate(zip(errors, heights)):
        c = bool(contacts[k]) if contacts is not None else False
        w = windows[k] if windows is not None else math.inf
        state, cmd = L.step(state, obs(k * T, e, h, c, window=w))
        assert cmd == L._COMMANDS[state.phase]
        phases.append(state.phase)
        if states is not None:
            states.append(state)
    return phases, state


def transitions(phases):
    return [(a, b) for a, b in zip(phases, phases[1:]) if a is not b]


def landing_script(n=1500):
    """Climb to track height, converge the error, descend to the hold at `FINAL_HEIGHT`,
    wait there `HOLD_DWELL` and half a second more, descend to the pad, touch and stay."""
    t = np.arange(n) * T
    e = 0.3 * np.exp(-t / 0.5)
    t_desc = 4.0                                             # after dwell, start lowering
    t_low = t_desc + (L.TRACK_HEIGHT - L.FINAL_HEIGHT) / 0.4 + L.HOLD_DWELL + 0.5
    h = np.where(t < 1.0, L.TRACK_HEIGHT * t, L.TRACK_HEIGHT)
    h = np.where(t > t_desc, np.maximum(L.TRACK_HEIGHT - 0.4 * (t - t_desc), L.FINAL_HEIGHT),
                 h)
    h = np.where(t > t_low, np.maximum(L.FINAL_HEIGHT - 0.2 * (t - t_low), 0.0), h)
    return e, h, h <= 0.0


#: [m] A descent height between the track and the hold band: descending, not holding.
MID = (L.TRACK_HEIGHT + L.FINAL_HEIGHT) / 2


def abort_script(n=600):
    """Descending with a good error, then the error grows beyond `HOLD_BUDGET`, climbs
    back to track height after the abort and converges again."""
    t = np.arange(n) * T
    e = np.where(t < 1.0, 0.01, np.minimum(0.01 + 0.4 * (t - 1.0), 1.5 * L.HOLD_BUDGET))
    e = np.where(t > 1.0 + 2 * L.HOLD_BUDGET / 0.4, 0.01, e)  # and converges again later
    t_up = 1.0 + L.HOLD_BUDGET / 0.4 + 0.5                    # the climb begins after it
    h = np.where(t < t_up, MID, np.minimum(MID + 0.5 * (t - t_up), L.TRACK_HEIGHT))
    return e, h


#: [s] The hold script's times: the margin leaves the budget at `T_OUT` for 0.1 s, the
#: window stays one float short of `FINAL_WINDOW` until `T_WINDOW`.
T_OUT, T_WINDOW = 0.5, 0.6 + L.HOLD_DWELL + 1.0


def hold_script(n=1500):
    """Holding at `FINAL_HEIGHT` from the start (descend): the margin inside, then out of
    `DESCEND_BUDGET` but inside `HOLD_BUDGET` for 0.1 s (the dwell resets, no abort), inside
    again; the window one float short of `FINAL_WINDOW` until `T_WINDOW`, then exactly at
    it; the skids never touch, so the final descent goes on."""
    t = np.arange(n) * T
    e = np.where((t >= T_OUT) & (t < T_OUT + 0.1), (L.DESCEND_BUDGET + L.HOLD_BUDGET) / 2,
                 0.01)
    w = np.where(t < T_WINDOW, np.nextafter(L.FINAL_WINDOW, 0.0), L.FINAL_WINDOW)
    return e, np.full(n, L.FINAL_HEIGHT), w


def test_a_converging_error_lands_through_every_phase_in_order():
    e, h, c = landing_script()
    phases, state = fly(e, h, c)
    assert transitions(phases) == [
        (Phase.TAKE_OFF, Phase.TRACK), (Phase.TRACK, Phase.ALIGN),
        (Phase.ALIGN, Phase.DESCEND), (Phase.DESCEND, Phase.FINAL_DESCENT),
        (Phase.FINAL_DESCENT, Phase.TOUCHDOWN), (Phase.TOUCHDOWN, Phase.MOTORS_OFF)]
    assert state.phase is Phase.MOTORS_OFF and state.aborts == 0
    assert not L._COMMANDS[Phase.MOTORS_OFF].motors


def test_the_descent_waits_for_the_dwell():
    e, h, c = landing_script()
    phases, _ = fly(e, h, c)
    k_align = phases.index(Phase.ALIGN) - 1
    k_desc = phases.index(Phase.DESCEND) - 1
    first_good = next(k for k in range(len(e)) if k >= k_align
                      and L.margin(obs(k * T, e[k], h[k])) <= L.DESCEND_BUDGET)
    assert (k_desc - first_good) * T == L.DWELL


def test_a_noisy_dwell_restarts():
    # The margin is good except for one sample in the middle: the dwell starts over.
    n = int(3 * L.DWELL / T)
    e = np.full(n, 0.01)
    e[n // 3] = L.DESCEND_BUDGET * 1.01
    state = L.SupervisorState(Phase.ALIGN, 0.0)
    phases, _ = fly(e, np.full(n, L.TRACK_HEIGHT), state=state)
    k_desc = phases.index(Phase.DESCEND) - 1
    assert (k_desc - n // 3 - 1) * T == L.DWELL


def test_a_growing_error_aborts_and_climbs_back_to_track():
    # Descending with a good error, then the error grows: abort, climb, track, align again.
    e, h = abort_script()
    phases, state = fly(e, h, state=L.SupervisorState(Phase.DESCEND, 0.0))
    assert transitions(phases) == [
        (Phase.DESCEND, Phase.ABORT), (Phase.ABORT, Phase.TRACK),
        (Phase.TRACK, Phase.ALIGN), (Phase.ALIGN, Phase.DESCEND)]
    assert state.aborts == 1
    assert L._COMMANDS[Phase.ABORT].h_ref == L.TRACK_HEIGHT
    k_abort = phases.index(Phase.ABORT) - 1
    assert L.margin(obs(0, e[k_abort], MID)) > L.HOLD_BUDGET
    assert L.margin(obs(0, e[k_abort - 1], MID)) <= L.HOLD_BUDGET
    # Descend tolerates what would abort the final descent: the hysteresis of the hold.
    assert L.margin(obs(0, e[k_abort - 1], MID)) > L.ABORT_BUDGET
    # The climb back ends at track height, not before.
    k_track = phases.index(Phase.TRACK) - 1
    assert h[k_track] >= L.TRACK_HEIGHT - L.HEIGHT_TOLERANCE > h[k_track - 1]


def hold(e, h, w, dwell_from=None):
    """Fly a script from descend; return the phases and the states after each sample."""
    states = []
    phases, _ = fly(e, h, windows=w, state=L.SupervisorState(Phase.DESCEND, 0.0, dwell_from),
                    states=states)
    return phases, states


def test_the_final_descent_waits_for_the_hold_dwell_at_the_hold_height():
    # Descending from track height with a good margin: the dwell of align does not carry
    # over, the hold dwell begins on the first sample in the hold band and the final
    # descent follows exactly HOLD_DWELL later.
    n = 600
    t = np.arange(n) * T
    h = np.maximum(L.TRACK_HEIGHT - 0.4 * t, L.FINAL_HEIGHT)
    phases, states = hold(np.full(n, 0.01), h, None)
    assert transitions(phases) == [(Phase.DESCEND, Phase.FINAL_DESCENT)]
    k_hold = int(np.argmax(h <= L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE))
    assert all(s.dwell_from is None for s in states[:k_hold])
    assert states[k_hold].dwell_from == k_hold * T           # set on the first inside sample
    k_final = phases.index(Phase.FINAL_DESCENT) - 1
    assert (k_final - k_hold) * T == L.HOLD_DWELL
    assert states[k_final].dwell_from is None and states[k_final].since == k_final * T


def test_a_hold_dwell_restarts_and_the_window_gates_the_final_descent():
    e, h, w = hold_script()
    phases, states = hold(e, h, w)
    assert transitions(phases) == [(Phase.DESCEND, Phase.FINAL_DESCENT)]
    assert states[0].dwell_from == 0.0                       # starts on the first sample
    k_out = int(np.argmax(e > L.DESCEND_BUDGET))
    assert k_out * T >= T_OUT and states[k_out - 1].dwell_from == 0.0
    # The margin leaves the budget (inside the hold budget: no abort): the dwell resets...
    assert all(s.dwell_from is None and s.phase is Phase.DESCEND
               for s, x in zip(states, e) if x > L.DESCEND_BUDGET)
    k_back = k_out + int(np.argmax(e[k_out:] <= L.DESCEND_BUDGET))
    assert states[k_back].dwell_from == k_back * T            # ...and starts over
    # The dwell is complete at k_back + HOLD_DWELL, but the window is one float short of
    # FINAL_WINDOW until T_WINDOW: it waits there, and descends on the first sample at it.
    k_done = k_back + round(L.HOLD_DWELL / T)
    k_window = int(np.argmax(w >= L.FINAL_WINDOW))
    assert k_done < k_window and w[k_window] == L.FINAL_WINDOW
    assert all(s.phase is Phase.DESCEND and s.dwell_from == k_back * T
               for s in states[k_done:k_window])
    assert phases.index(Phase.FINAL_DESCENT) - 1 == k_window
    # With the window long from the start, the final descent follows the dwell at once.
    phases, _ = hold(e, h, np.full(len(e), L.FINAL_WINDOW))
    assert phases.index(Phase.FINAL_DESCENT) - 1 == k_done


def test_a_hold_dwell_resets_on_a_single_sample_just_outside_the_budget():
    n = 300
    e = np.full(n, 0.0)
    e[40] = np.nextafter(L.DESCEND_BUDGET, 1.0)
    phases, states = hold(e, np.full(n, L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE), None,
                          dwell_from=0.0)
    assert states[39].dwell_from == 0.0 and states[40].dwell_from is None
    assert (phases.index(Phase.FINAL_DESCENT) - 1 - 41) * T == L.HOLD_DWELL


@pytest.mark.parametrize("phase, budget, h", [
    (Phase.FINAL_DESCENT, L.ABORT_BUDGET, 0.1), (Phase.DESCEND, L.HOLD_BUDGET, MID),
    (Phase.DESCEND, L.HOLD_BUDGET, L.FINAL_HEIGHT)])
def test_a_growing_covariance_alone_aborts(phase, budget, h):
    # A perfect error but an estimate gone uncertain (e.g. Vicon dropouts): abort.
    s = L.SupervisorState(phase, 0.0)
    sigma = budget / L.SIGMAS
    s1, _ = L.step(s, obs(0.1, 0.0, h, var=(sigma * INSIDE) ** 2))
    s2, cmd = L.step(s, obs(0.1, 0.0, h, var=(sigma * OUTSIDE) ** 2))
    assert s1.phase is phase and s2.phase is Phase.ABORT and cmd.h_ref > 0
    assert s2.aborts == 1 and s1.aborts == 0


def test_no_phase_is_ever_skipped_and_step_is_pure():
    # Every transition the scripts produce is an edge of the issue's state machine.
    edges = {(Phase.TAKE_OFF, Phase.TRACK), (Phase.TRACK, Phase.ALIGN),
             (Phase.ALIGN, Phase.TRACK), (Phase.ALIGN, Phase.DESCEND),
             (Phase.DESCEND, Phase.FINAL_DESCENT), (Phase.DESCEND, Phase.ABORT),
             (Phase.FINAL_DESCENT, Phase.ABORT), (Phase.FINAL_DESCENT, Phase.TOUCHDOWN),
             (Phase.TOUCHDOWN, Phase.FINAL_DESCENT), (Phase.TOUCHDOWN, Phase.MOTORS_OFF),
             (Phase.ABORT, Phase.TRACK)}
    rng = np.random.default_rng(0)
    state = L.start(0.0)
    for k in range(3000):
        o = L.Observation(k * T, rng.normal(0, 0.05, 2), np.eye(2) * PF,
                          rng.uniform(-0.05, 1.0), 0.0, bool(rng.random() < 0.2),
                          rng.choice(EDGE_W))
        before = state
        state, _ = L.step(state, o)
        assert before.phase is state.phase or (before.phase, state.phase) in edges
    # Even an observation that satisfies everything at once moves one phase only.
    everything = L.Observation(100.0, (0, 0), np.zeros((2, 2)), L.TRACK_HEIGHT, 0.0, True)
    assert L.step(L.start(0.0), everything)[0].phase is Phase.TRACK
    err = np.array([0.01, 0.0])
    o = L.Observation(0.0, err, np.eye(2) * PF, 1.0)
    err[0] = 5.0
    assert o.error[0] == 0.01 and not o.error.flags.writeable


@pytest.mark.parametrize("make", [
    lambda: L.Observation(0.0, (0.0,), np.eye(2), 1.0),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(3), 1.0),
    lambda: L.Observation(0.0, (0.0, 0.0), [[1.0, 0.5], [0.0, 1.0]], 1.0),
    lambda: L.Observation(0.0, (0.0, 0.0), -np.eye(2), 1.0),
    lambda: L.Observation(-1.0, (0.0, 0.0), np.eye(2), 1.0),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), float("nan")),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, contact="yes"),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=-1.0),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=-math.inf),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=float("nan")),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window="long"),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=True),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=None),
    lambda: L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=np.array([1.0])),
    lambda: L.start(0.0, Phase.DESCEND),
    lambda: L.step("take-off", L.Observation(0.0, (0, 0), np.eye(2), 1.0)),
    lambda: L.step(L.start(5.0), L.Observation(1.0, (0, 0), np.eye(2), 1.0)),
])
def test_supervisor_refuses_bad_input(make):
    with pytest.raises(L.LandingError):
        make()


def test_the_window_is_a_float_and_infinite_by_default():
    o = L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0)
    assert o.window == math.inf
    for w, expected in ((2, 2.0), (np.int64(0), 0.0), (np.float32(1.5), 1.5), (math.inf,) * 2):
        o = L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=w)
        assert type(o.window) is float and o.window == expected
    with pytest.raises(L.LandingError, match="window must be a time >= 0 s"):
        L.Observation(0.0, (0.0, 0.0), np.eye(2), 1.0, window=-0.5)


# ---- Success rate ------------------------------------------------------------------------

def wilson(k, n, z=1.959963984540054):
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize("k, n", [(990, 1000), (0, 20), (20, 20), (7, 9)])
def test_wilson_interval(k, n):
    r = L.success_rate(k, n)
    low, high = wilson(k, n)
    assert (r.low, r.high) == (pytest.approx(low, abs=1e-12), pytest.approx(high, abs=1e-12))
    assert r.rate == k / n and r.low <= r.rate <= r.high


def test_wilson_990_of_1000_meets_the_issues_lower_bound():
    # Issue 12's goal is >= 99 % with the Wilson lower bound >= 98 %: 990/1000 meets both.
    r = L.success_rate(990, 1000)
    assert r.low == pytest.approx(0.98169, abs=1e-5) and r.high == pytest.approx(0.99456,
                                                                                 abs=1e-5)


@pytest.mark.parametrize("k, n", [(5, 0), (11, 10), (-1, 10), (1.0, 10), (True, 10),
                                  (1, "10")])
def test_success_rate_refuses_bad_input(k, n):
    with pytest.raises(L.LandingError):
        L.success_rate(k, n)
    with pytest.raises(L.LandingError):
        L.success_rate(5, 10, confidence=1.5)


# ---- The batched supervisor --------------------------------------------------------------

EDGES = {(Phase.TAKE_OFF, Phase.TRACK), (Phase.TRACK, Phase.ALIGN), (Phase.ALIGN, Phase.TRACK),
         (Phase.ALIGN, Phase.DESCEND), (Phase.DESCEND, Phase.FINAL_DESCENT),
         (Phase.DESCEND, Phase.ABORT), (Phase.FINAL_DESCENT, Phase.ABORT),
         (Phase.FINAL_DESCENT, Phase.TOUCHDOWN), (Phase.TOUCHDOWN, Phase.FINAL_DESCENT),
         (Phase.TOUCHDOWN, Phase.MOTORS_OFF), (Phase.ABORT, Phase.TRACK)}
EVENTS = {"dwell starts", "dwell starts entering align", "dwell resets", "motors off stays",
          "second abort", "hold dwell start", "hold dwell reset", "hold waits for the window",
          "final descent at the window's threshold"}


def events(a, b, o):
    """What one scalar step from `a` to `b` on observation `o` did: its edge and the
    dwell/abort events."""
    out = {(a.phase, b.phase)} if a.phase is not b.phase else set()
    if a.phase is b.phase is Phase.DESCEND:
        if a.dwell_from is None and b.dwell_from is not None:
            out.add("hold dwell start")
        if a.dwell_from is not None and b.dwell_from is None:
            out.add("hold dwell reset")
        if (b.dwell_from is not None and o.t - b.dwell_from >= L.HOLD_DWELL
                and o.h <= L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE
                and L.margin(o) <= L.DESCEND_BUDGET):
            assert o.window < L.FINAL_WINDOW                 # the one reason left to wait
            out.add("hold waits for the window")
    if (a.phase, b.phase) == (Phase.DESCEND, Phase.FINAL_DESCENT) and \
            o.window == L.FINAL_WINDOW:
        out.add("final descent at the window's threshold")
    if b.phase is Phase.ALIGN and b.dwell_from is not None:
        if a.phase is Phase.TRACK:
            out.add("dwell starts entering align")
        elif a.dwell_from is None:
            out.add("dwell starts")
    if a.phase is b.phase is Phase.ALIGN and a.dwell_from is not None and b.dwell_from is None:
        out.add("dwell resets")
    if a.phase is b.phase is Phase.MOTORS_OFF:
        out.add("motors off stays")
    if b.aborts == 2 > a.aborts:
        out.add("second abort")
    return out


def both(batch, n, observe, dt=T):
    """Step `batch` n times with `step_batch` and each run with `step` on the same
    observations, asserting equal states and commands at every sample; `observe(k, cmd)`
    gives error (B, 2), covariance (B, 2, 2), h (B,), contact (B,) and window (B,) or one
    number. Returns the events."""
    runs = [batch.run(i) for i in range(len(batch))]
    seen, cmd = set(), None
    for k in range(n):
        t = k * dt
        err, P, h, c, w = observe(k, cmd)
        batch, cmd = L.step_batch(batch, t, err, L.principal_sigma(P), h, c, w)
        w = np.broadcast_to(w, len(runs))
        for i, before in enumerate(runs):
            o = L.Observation(t, err[i], P[i], h[i], 0.0, bool(c[i]), w[i])
            runs[i], one = L.step(before, o)
            assert batch.run(i) == runs[i], (k, i)
            assert (cmd.h_ref[i], cmd.rate[i], cmd.track[i], cmd.motors[i]) == \
                (one.h_ref, one.rate, one.track, one.motors), (k, i)
            seen |= events(before, runs[i], o)
    return seen


def in_phases(phases, t=0.0, dwell_from=np.nan):
    n = len(phases)
    return L.SupervisorBatch([L.PHASES.index(p) for p in phases], np.full(n, t),
                             np.broadcast_to(dwell_from, n), np.zeros(n, int))


def scripted():
    """The scalar tests' scripts side by side, a touchdown that bounces once, an error
    that leaves the align gate and comes back, and a final descent that aborts, climbs
    back, aligns, descends (tolerating an error the final descent would abort on) and
    aborts again. Together they visit every edge and event."""
    e1, h1, c1 = landing_script()
    n = len(e1)
    t = np.arange(n) * T
    e2, h2 = (np.concatenate([a, np.full(n - len(a), a[-1])]) for a in abort_script())
    e7, h7, w7 = hold_script(n)
    e3 = np.full(n, 0.01)
    e3[int(L.DWELL / T) // 3] = L.DESCEND_BUDGET * 1.01
    h3 = np.full(n, L.TRACK_HEIGHT)
    c4 = (t > 0.5) & ~((t > 0.6) & (t < 0.7))                # touch, lift off, settle
    e5 = np.where((t > L.DWELL / 2) & (t < L.DWELL), 0.2, 0.01)  # leaves the gate, returns
    between = (L.ABORT_BUDGET + L.HOLD_BUDGET) / 2           # aborts final descent only
    e6 = np.select([(t > 0.5) & (t < 0.6), (t > 4) & (t < 4.1), (t > 6) & (t < 6.1)],
                   [between, between, 1.5 * L.HOLD_BUDGET], 0.01)
    never, inf = np.zeros(n, bool), np.full(n, math.inf)
    cols = [(e1, h1, c1, inf, Phase.TAKE_OFF), (e2, h2, never, inf, Phase.DESCEND),
            (e3, h3, never, inf, Phase.ALIGN),
            (np.full(n, 0.01), np.where(c4, 0, 0.1), c4, inf, Phase.FINAL_DESCENT),
            (e5, h3, never, inf, Phase.ALIGN), (e6, h3, never, inf, Phase.FINAL_DESCENT),
            (e7, h7, never, w7, Phase.DESCEND)]
    E_, H, C, W = (np.stack([col[j] for col in cols], 1) for j in range(4))

    def observe(k, cmd):
        err = np.stack([E_[k], np.zeros(len(cols))], 1)
        return err, np.broadcast_to(np.eye(2) * PF, (len(cols), 2, 2)), H[k], C[k], W[k]
    return in_phases([col[-1] for col in cols]), n, observe


#: Errors [m] and heights [m] exactly at each threshold and one float beyond it.
EDGE_E = [x for b in (L.ALIGN_GATE, L.DESCEND_BUDGET, L.ABORT_BUDGET, L.HOLD_BUDGET)
          for x in (b, np.nextafter(b, 1.0))]
EDGE_H = [x for b in (L.TRACK_HEIGHT - L.HEIGHT_TOLERANCE, L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE)
          for x in (b, np.nextafter(b, 1.0), np.nextafter(b, -1.0))]
#: Windows [s]: none, exactly at `FINAL_WINDOW` and one float either side, long, endless.
EDGE_W = [0.0, L.FINAL_WINDOW / 2, np.nextafter(L.FINAL_WINDOW, 0.0), L.FINAL_WINDOW,
          np.nextafter(L.FINAL_WINDOW, math.inf), 4 * L.FINAL_WINDOW, math.inf]


def random_walks(seed, B=24, n=1500):
    """Open loop: any start phase, errors, covariances, heights and contact (each held for
    a while) and windows at random, a tenth of the errors and heights and half the windows
    exactly at a threshold (covariance 0 there, so the margin is the error exactly; a
    quiet run's errors stay inside the descend budget); every fifth sample one window for
    all runs."""
    rng = np.random.default_rng(seed)
    batch = in_phases(rng.choice(list(Phase), B), dwell_from=np.where(
        rng.random(B) < 0.3, 0.0, np.nan))
    h = rng.uniform(-0.05, 1.0, B)
    quiet = rng.random(B) < 0.5
    contact = rng.random(B) < 0.2

    def observe(k, cmd):
        nonlocal h, quiet, contact
        # Quiet runs (a regime that persists for a while) keep the margin inside the
        # budget, at most exactly at it, so that dwells and holds complete.
        quiet = quiet ^ (rng.random(B) < 0.01)
        scale = np.where(quiet, 0.003, rng.choice([0.01, 0.05, 0.1]))[:, None]
        err = rng.normal(0, 1, (B, 2)) * scale
        P = np.eye(2) * rng.choice([0.0, PF, 4 * PF]) * rng.uniform(0.5, 1.5, (B, 1, 1))
        edge = rng.random(B) < 0.1
        at = np.where(quiet[edge], L.DESCEND_BUDGET, rng.choice(EDGE_E, edge.sum()))
        err[edge] = np.stack([at, np.zeros(edge.sum())], 1)
        P[edge] = 0.0
        # A height persists for a while, so that holds and dwells can complete.
        h = np.where(rng.random(B) < 0.05, rng.uniform(-0.05, 1.0, B), h)
        h = np.where(rng.random(B) < 0.1, rng.choice(EDGE_H, B), h)
        if k % 5 == 0:
            w = float(rng.choice(EDGE_W))
        else:
            w = np.where(rng.random(B) < 0.5, rng.choice(EDGE_W, B),
                         rng.uniform(0, 2 * L.FINAL_WINDOW, B))
        contact = contact ^ (rng.random(B) < 0.1)            # touches for a while
        return err, P, h, contact.copy(), w
    return batch, n, observe


def flights(seed, B=24, n=2000):
    """Closed loop: the height follows the batch's command at its rate, the tracking error
    wanders with gusts (some beyond the hold budget), the covariance grows in Vicon
    dropouts, the skids bounce, and the platform runs straight for a random time before
    it turns (the window counts down; now and then it is reported exactly at
    `FINAL_WINDOW` or one float short)."""
    rng = np.random.default_rng(seed)
    h = np.zeros(B)
    x = np.zeros((B, 2))
    scale = rng.choice([0.003, 0.01, 0.02], B)[:, None]
    var = np.full(B, PF)
    left = rng.uniform(0, 4 * L.FINAL_WINDOW, B)

    def observe(k, cmd):
        nonlocal h, x, var, left
        if cmd is not None:
            step_h = np.clip(cmd.h_ref - h, -cmd.rate * T, cmd.rate * T)
            h = np.maximum(h + np.where(cmd.motors, step_h + rng.normal(0, 0.002, B), 0), 0)
        x = 0.98 * x + rng.normal(0, 1, (B, 2)) * scale * 0.3
        gust = rng.random(B) < 0.002
        x[gust] += rng.choice([0.15, 1.2 * L.HOLD_BUDGET], gust.sum())[:, None]
        var = np.where(rng.random(B) < 0.002, 50 * PF, np.maximum(0.97 * var, PF))
        contact = (h <= 0.005) & (rng.random(B) > 0.05)
        left = np.where(left <= 0, rng.uniform(0, 4 * L.FINAL_WINDOW, B), left - T)
        edge = rng.random(B) < 0.05
        w = np.where(edge, rng.choice(EDGE_W[2:4], B), np.maximum(left, 0.0))
        return x.copy(), np.eye(2) * var[:, None, None], h.copy(), contact, w
    return L.start_batch(B, 0.0), n, observe


@pytest.mark.slow
def test_step_batch_is_step_run_by_run():
    seen = both(*scripted())
    missing = (EDGES | EVENTS) - seen
    assert not missing, f"the scripts do not visit {missing}"
    random = set()
    for seed in range(2):
        random |= both(*random_walks(seed, B=16, n=800))
        random |= both(*flights(seed, B=16, n=1200))
    missing = (EDGES | EVENTS) - random
    assert not missing, f"the random sequences do not visit {missing}"
    assert {e for e in random if isinstance(e, tuple)} <= EDGES  # and nothing else happens


GATE, BUDGET, ABORT, HOLD = L.ALIGN_GATE, L.DESCEND_BUDGET, L.ABORT_BUDGET, L.HOLD_BUDGET
UP, LOW, HIGH = L.TRACK_HEIGHT - L.HEIGHT_TOLERANCE, L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE, 1.0
DW, HD, ST, FW, INF = L.DWELL, L.HOLD_DWELL, L.TOUCHDOWN_SETTLE, L.FINAL_WINDOW, math.inf


def beyond(b, direction=1.0):
    return float(np.nextafter(b, direction))


@pytest.mark.parametrize("phase, dwell_from, t, e, h, contact, window, expected, dwell", [
    (Phase.TAKE_OFF, None, 1.0, 0.3, UP, False, INF, Phase.TRACK, None),
    (Phase.TAKE_OFF, None, 1.0, 0.3, beyond(UP, 0), False, INF, Phase.TAKE_OFF, None),
    (Phase.TRACK, None, 1.0, GATE, HIGH, False, INF, Phase.ALIGN, None),
    (Phase.TRACK, None, 1.0, BUDGET, HIGH, False, INF, Phase.ALIGN, 1.0),
    (Phase.TRACK, None, 1.0, beyond(GATE), HIGH, False, INF, Phase.TRACK, None),
    (Phase.ALIGN, None, 1.0, beyond(GATE), HIGH, False, INF, Phase.TRACK, None),
    (Phase.ALIGN, 0.0, DW, BUDGET, HIGH, False, INF, Phase.DESCEND, None),
    (Phase.ALIGN, 0.0, beyond(DW, 0), BUDGET, HIGH, False, INF, Phase.ALIGN, 0.0),
    (Phase.ALIGN, 0.0, DW, beyond(BUDGET), HIGH, False, INF, Phase.ALIGN, None),
    # Descend: aborts beyond the hold budget only, above the hold band and in it.
    (Phase.DESCEND, None, 1.0, ABORT, HIGH, False, INF, Phase.DESCEND, None),
    (Phase.DESCEND, None, 1.0, HOLD, HIGH, False, INF, Phase.DESCEND, None),
    (Phase.DESCEND, None, 1.0, beyond(HOLD), HIGH, False, INF, Phase.ABORT, None),
    (Phase.DESCEND, 0.0, 1.0, HOLD, LOW, False, INF, Phase.DESCEND, None),
    (Phase.DESCEND, 0.0, HD, beyond(HOLD), LOW, False, FW, Phase.ABORT, None),
    # The hold: its dwell starts, completes and resets at the budget; the window gate.
    (Phase.DESCEND, None, HD, BUDGET, LOW, False, INF, Phase.DESCEND, HD),
    (Phase.DESCEND, 0.0, HD, BUDGET, LOW, False, FW, Phase.FINAL_DESCENT, None),
    (Phase.DESCEND, 0.0, beyond(HD, 0), 0.0, LOW, False, FW, Phase.DESCEND, 0.0),
    (Phase.DESCEND, 0.0, HD, beyond(BUDGET), LOW, False, FW, Phase.DESCEND, None),
    (Phase.DESCEND, 0.0, HD, 0.0, LOW, False, beyond(FW, 0), Phase.DESCEND, 0.0),
    (Phase.DESCEND, 0.0, HD, 0.0, LOW, False, INF, Phase.FINAL_DESCENT, None),
    (Phase.DESCEND, 0.0, HD, 0.0, beyond(LOW), False, FW, Phase.DESCEND, 0.0),
    (Phase.DESCEND, None, HD, 0.0, beyond(LOW), False, FW, Phase.DESCEND, None),
    (Phase.FINAL_DESCENT, None, 1.0, ABORT, 0.1, False, INF, Phase.FINAL_DESCENT, None),
    (Phase.FINAL_DESCENT, None, 1.0, beyond(ABORT), 0.0, True, INF, Phase.ABORT, None),
    (Phase.TOUCHDOWN, None, ST, 0.0, 0.0, True, INF, Phase.MOTORS_OFF, None),
    (Phase.TOUCHDOWN, None, beyond(ST, 0), 0.0, 0.0, True, INF, Phase.TOUCHDOWN, None),
    (Phase.MOTORS_OFF, None, 1.0, 1.0, 1.0, False, 0.0, Phase.MOTORS_OFF, None),
])
def test_step_batch_at_each_threshold_is_inclusive_like_step(phase, dwell_from, t, e, h,
                                                             contact, window, expected,
                                                             dwell):
    # Phase entered at 0 s; covariance 0, so the margin is the error exactly.
    one, cmd1 = L.step(L.SupervisorState(phase, 0.0, dwell_from),
                       L.Observation(t, (e, 0.0), np.zeros((2, 2)), h, 0.0, contact, window))
    assert one.phase is expected and one.dwell_from == dwell
    assert one.since == (0.0 if expected is phase else t)
    batch = L.SupervisorBatch([L.PHASES.index(phase)], [0.0],
                              [np.nan if dwell_from is None else dwell_from], [0])
    args = (batch, t, [[e, 0.0]], 0.0, [h], np.array([contact]))
    # The window as one per run, as one for all, and (when endless) left out.
    for new, cmd in [L.step_batch(*args, [window]), L.step_batch(*args, window)] + (
            [L.step_batch(*args)] if window == INF else []):
        assert new.run(0) == one
        assert (cmd.h_ref[0], cmd.rate[0], cmd.track[0], cmd.motors[0]) == \
            (cmd1.h_ref, cmd1.rate, cmd1.track, cmd1.motors)
        assert new.aborts[0] == (expected is Phase.ABORT)


def test_batch_codes_margin_and_purity():
    assert L.PHASES == tuple(Phase) and L.PHASES[0] is Phase.TAKE_OFF
    s = L.start_batch(3, 1.0, np.array([0, 1, 1]))
    assert [s.run(i) for i in range(3)] == [L.start(1.0), L.start(1.0, Phase.TRACK),
                                            L.start(1.0, Phase.TRACK)]
    assert s.phase.dtype == np.int8 and np.isnan(s.dwell_from).all() and len(s) == 3
    err = np.array([[0.03, 0.04], [0.0, 0.0], [-0.3, 0.4]])
    P = np.stack([np.diag([4e-4, 1e-4]), np.zeros((2, 2)), np.eye(2) * PF])
    sigma = L.principal_sigma(P)
    m = L.margin_batch(err, sigma)
    assert m.tolist() == [L.margin(L.Observation(0, e, p, 1.0)) for e, p in zip(err, P)]
    assert m[0] == pytest.approx(0.05 + L.SIGMAS * 0.02, abs=1e-15)
    assert L.margin_batch(err, 0.0).tolist() == [0.05, 0.0, 0.5]
    args = [err, sigma, np.array([0.0, 0.5, 1.0]), np.array([True, False, False]),
            np.array([0.0, L.FINAL_WINDOW, math.inf])]
    copies = [a.copy() for a in args]
    new, cmd = L.step_batch(s, 2.0, *args)
    for a, c in zip(args, copies):
        np.testing.assert_array_equal(a, c)
    for a in (new.phase, new.since, new.dwell_from, new.aborts, cmd.h_ref, cmd.rate,
              cmd.track, cmd.motors, m, s.phase):
        assert not a.flags.writeable
    assert cmd.track.dtype == bool and cmd.motors.dtype == bool
    codes = np.array([1, 1, 0])
    s2 = L.SupervisorBatch(codes, np.zeros(3), np.full(3, np.nan), np.zeros(3, int))
    codes[0] = 7
    assert s2.phase[0] == 1                                   # copied when made


B3 = L.start_batch(3, 1.0)
OK = dict(t=2.0, error=np.zeros((3, 2)), sigma=np.zeros(3), h=np.ones(3),
          contact=np.zeros(3, bool))


def with_(name, value):
    return {**OK, name: value}


def nan_at(name, i=1):
    a = OK[name].astype(float)
    a.flat[i] = np.nan
    return with_(name, a)


@pytest.mark.parametrize("kw, words", [
    (with_("t", 0.5), "time order"), (with_("t", float("nan")), "t must be finite"),
    (with_("t", -1.0), ">= 0"), (with_("error", np.zeros((3, 3))), "error must have shape"),
    (with_("error", np.zeros((2, 2))), "(3, 2)"), (with_("sigma", np.zeros(2)), "sigma"),
    (with_("sigma", np.array([0.0, -0.1, 0.0])), "sigma must be >= 0"),
    (with_("h", np.ones((3, 1))), "h must have shape"), (nan_at("error", 3), "run(s) [1]"),
    (nan_at("sigma"), "sigma must be finite, got NaN or inf (run(s) [1])"),
    (with_("sigma", np.inf), "sigma must be finite, got NaN or inf"),
    (nan_at("h", 2), "h must be finite, got NaN or inf (run(s) [2]"),
    (with_("contact", np.zeros(3)), "bool"), (with_("contact", np.zeros(2, bool)), "(3,)"),
    (with_("window", -1.0), "window must be a time >= 0 s"),
    (with_("window", -math.inf), "window must be a time >= 0 s"),
    (with_("window", np.array([1.0, -0.1, 1.0])), "window must be a time >= 0 s"),
    (with_("window", float("nan")), "window must be a time >= 0 s"),
    (with_("window", np.array([1.0, np.nan, math.inf])), "window must be a time >= 0 s"),
    (with_("window", np.ones(2)), "one or (3,), got shape (2,)"),
    (with_("window", np.ones((3, 1))), "one or (3,), got shape (3, 1)"),
    (with_("window", np.ones(0)), "one or (3,), got shape (0,)"),
])
def test_step_batch_refuses_bad_input(kw, words):
    with pytest.raises(L.LandingError) as info:
        L.step_batch(B3, **kw)
    assert words in str(info.value)


@pytest.mark.parametrize("make", [
    lambda: L.step_batch(L.start(0.0), **OK),
    lambda: L.start_batch(0), lambda: L.start_batch(2.0), lambda: L.start_batch(True),
    lambda: L.start_batch(3, phase=Phase.DESCEND),
    lambda: L.start_batch(3, phase=np.array([0, 1, 3])),
    lambda: L.start_batch(3, phase=np.array([0, 1])), lambda: L.start_batch(3, t=-1.0),
    lambda: L.SupervisorBatch([0, 9], [0, 0], [np.nan] * 2, [0, 0]),
    lambda: L.SupervisorBatch([0, 1], [0, 0], [np.nan] * 3, [0, 0]),
    lambda: L.SupervisorBatch([0.5, 1], [0, 0], [np.nan] * 2, [0, 0]),
    lambda: L.SupervisorBatch([0, 1], [0, np.nan], [np.nan] * 2, [0, 0]),
    lambda: L.SupervisorBatch([0, 1], [0, 0], [np.nan] * 2, [0, -1]),
    lambda: L.SupervisorBatch([], [], [], []),
    lambda: L.SupervisorBatch([0, 1], ["0", "1"], [np.nan] * 2, [0, 0]),
    lambda: L.margin_batch(np.zeros(2), 0.0), lambda: L.margin_batch(np.zeros((2, 2)), -1.0),
    lambda: L.principal_sigma(np.zeros((2, 3))), lambda: L.principal_sigma(np.full((2, 2), np.inf)),
])
def test_batch_constructors_refuse_bad_input(make):
    with pytest.raises(L.LandingError):
        make()
