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


def obs(t, e, h, contact=False, var=PF):
    return L.Observation(t, (e, 0.0), np.eye(2) * var, h, -0.2, contact)


def fly(errors, heights, contacts=None, state=None):
    """Feed a scripted sequence; return the states' phases and the last state."""
    state = state if state is not None else L.start(0.0)
    phases = [state.phase]
    for k, (e, h) in enumerate(zip(errors, heights)):
        c = bool(contacts[k]) if contacts is not None else False
        state, cmd = L.step(state, obs(k * T, e, h, c))
        assert cmd == L._COMMANDS[state.phase]
        phases.append(state.phase)
    return phases, state


def transitions(phases):
    return [(a, b) for a, b in zip(phases, phases[1:]) if a is not b]


def landing_script(n=1500):
    """Climb to track height, converge the error, descend to the pad, touch and stay."""
    t = np.arange(n) * T
    e = 0.3 * np.exp(-t / 0.5)
    t_desc = 4.0                                             # after dwell, start lowering
    h = np.where(t < 1.0, L.TRACK_HEIGHT * t, L.TRACK_HEIGHT)
    h = np.where(t > t_desc, np.maximum(L.TRACK_HEIGHT - 0.4 * (t - t_desc), 0.0), h)
    return e, h, h <= 0.0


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
    n = 600
    t = np.arange(n) * T
    e = np.where(t < 1.0, 0.01, np.minimum(0.01 + 0.2 * (t - 1.0), 0.2))
    e = np.where(t > 2.5, 0.01, e)                           # and converges again later
    h = np.where(t < 2.0, 0.8, np.minimum(0.8 + 0.5 * (t - 2.0), L.TRACK_HEIGHT))
    phases, state = fly(e, h, state=L.SupervisorState(Phase.DESCEND, 0.0))
    assert transitions(phases)[:4] == [
        (Phase.DESCEND, Phase.ABORT), (Phase.ABORT, Phase.TRACK),
        (Phase.TRACK, Phase.ALIGN), (Phase.ALIGN, Phase.DESCEND)]
    assert state.aborts == 1
    assert L._COMMANDS[Phase.ABORT].h_ref == L.TRACK_HEIGHT
    k_abort = phases.index(Phase.ABORT) - 1
    assert L.margin(obs(0, e[k_abort], 0.8)) > L.ABORT_BUDGET
    assert L.margin(obs(0, e[k_abort - 1], 0.8)) <= L.ABORT_BUDGET


def test_a_growing_covariance_alone_aborts():
    # A perfect error but an estimate gone uncertain (e.g. Vicon dropouts): abort.
    s = L.SupervisorState(Phase.FINAL_DESCENT, 0.0)
    sigma = L.ABORT_BUDGET / L.SIGMAS
    s1, _ = L.step(s, obs(0.1, 0.0, 0.2, var=(sigma * INSIDE) ** 2))
    s2, cmd = L.step(s, obs(0.1, 0.0, 0.2, var=(sigma * OUTSIDE) ** 2))
    assert s1.phase is Phase.FINAL_DESCENT and s2.phase is Phase.ABORT and cmd.h_ref > 0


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
                          rng.uniform(-0.05, 1.0), 0.0, bool(rng.random() < 0.2))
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
    lambda: L.start(0.0, Phase.DESCEND),
    lambda: L.step("take-off", L.Observation(0.0, (0, 0), np.eye(2), 1.0)),
    lambda: L.step(L.start(5.0), L.Observation(1.0, (0, 0), np.eye(2), 1.0)),
])
def test_supervisor_refuses_bad_input(make):
    with pytest.raises(L.LandingError):
        make()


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
          "second abort"}


def events(a, b):
    """What one scalar step from `a` to `b` did: its edge and the dwell/abort events."""
    out = {(a.phase, b.phase)} if a.phase is not b.phase else set()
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
    gives error (B, 2), covariance (B, 2, 2), h (B,), contact (B,). Returns the events."""
    runs = [batch.run(i) for i in range(len(batch))]
    seen, cmd = set(), None
    for k in range(n):
        t = k * dt
        err, P, h, c = observe(k, cmd)
        batch, cmd = L.step_batch(batch, t, err, L.principal_sigma(P), h, c)
        for i, before in enumerate(runs):
            runs[i], one = L.step(before, L.Observation(t, err[i], P[i], h[i], 0.0, bool(c[i])))
            assert batch.run(i) == runs[i], (k, i)
            assert (cmd.h_ref[i], cmd.rate[i], cmd.track[i], cmd.motors[i]) == \
                (one.h_ref, one.rate, one.track, one.motors), (k, i)
            seen |= events(before, runs[i])
    return seen


def in_phases(phases, t=0.0, dwell_from=np.nan):
    n = len(phases)
    return L.SupervisorBatch([L.PHASES.index(p) for p in phases], np.full(n, t),
                             np.broadcast_to(dwell_from, n), np.zeros(n, int))


def scripted():
    """The scalar tests' scripts side by side, a touchdown that bounces once, an error
    that leaves the align gate and comes back, and a final descent that aborts, climbs
    back, aligns, descends and aborts again. Together they visit every edge and event."""
    e1, h1, c1 = landing_script()
    n = len(e1)
    t = np.arange(n) * T
    e2 = np.where(t < 1.0, 0.01, np.minimum(0.01 + 0.2 * (t - 1.0), 0.2))
    e2 = np.where(t > 2.5, 0.01, e2)
    h2 = np.where(t < 2.0, 0.8, np.minimum(0.8 + 0.5 * (t - 2.0), L.TRACK_HEIGHT))
    e3 = np.full(n, 0.01)
    e3[int(L.DWELL / T) // 3] = L.DESCEND_BUDGET * 1.01
    h3 = np.full(n, L.TRACK_HEIGHT)
    c4 = (t > 0.5) & ~((t > 0.6) & (t < 0.7))                # touch, lift off, settle
    e5 = np.where((t > 1.0) & (t < 1.5), 0.2, 0.01)
    e6 = np.where(((t > 0.5) & (t < 0.6)) | ((t > 6) & (t < 6.1)), 0.2, 0.01)
    never = np.zeros(n, bool)
    cols = [(e1, h1, c1, Phase.TAKE_OFF), (e2, h2, never, Phase.DESCEND),
            (e3, h3, never, Phase.ALIGN), (np.full(n, 0.01), np.where(c4, 0, 0.1), c4,
                                           Phase.FINAL_DESCENT),
            (e5, h3, never, Phase.ALIGN), (e6, h3, never, Phase.FINAL_DESCENT)]
    E_, H, C = (np.stack([col[j] for col in cols], 1) for j in range(3))

    def observe(k, cmd):
        err = np.stack([E_[k], np.zeros(len(cols))], 1)
        return err, np.broadcast_to(np.eye(2) * PF, (len(cols), 2, 2)), H[k], C[k]
    return in_phases([col[3] for col in cols]), n, observe


#: Errors [m] and heights [m] exactly at each threshold and one float beyond it.
EDGE_E = [x for b in (L.ALIGN_GATE, L.DESCEND_BUDGET, L.ABORT_BUDGET)
          for x in (b, np.nextafter(b, 1.0))]
EDGE_H = [x for b in (L.TRACK_HEIGHT - L.HEIGHT_TOLERANCE, L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE)
          for x in (b, np.nextafter(b, 1.0), np.nextafter(b, -1.0))]


def random_walks(seed, B=24, n=1500):
    """Open loop: any start phase, errors, covariances, heights and contact at random, a
    tenth of the errors and heights exactly at a threshold (covariance 0 there, so the
    margin is the error exactly)."""
    rng = np.random.default_rng(seed)
    batch = in_phases(rng.choice(list(Phase), B), dwell_from=np.where(
        rng.random(B) < 0.3, 0.0, np.nan))

    def observe(k, cmd):
        err = rng.normal(0, rng.choice([0.01, 0.05, 0.1]), (B, 2))
        P = np.eye(2) * rng.choice([0.0, PF, 4 * PF]) * rng.uniform(0.5, 1.5, (B, 1, 1))
        edge = rng.random(B) < 0.1
        err[edge] = np.stack([rng.choice(EDGE_E, edge.sum()), np.zeros(edge.sum())], 1)
        P[edge] = 0.0
        h = rng.uniform(-0.05, 1.0, B)
        h = np.where(rng.random(B) < 0.1, rng.choice(EDGE_H, B), h)
        return err, P, h, rng.random(B) < 0.2
    return batch, n, observe


def flights(seed, B=24, n=2000):
    """Closed loop: the height follows the batch's command at its rate, the tracking error
    wanders with gusts, the covariance grows in Vicon dropouts, the skids bounce."""
    rng = np.random.default_rng(seed)
    h = np.zeros(B)
    x = np.zeros((B, 2))
    scale = rng.choice([0.003, 0.01, 0.02], B)[:, None]
    var = np.full(B, PF)

    def observe(k, cmd):
        nonlocal h, x, var
        if cmd is not None:
            step_h = np.clip(cmd.h_ref - h, -cmd.rate * T, cmd.rate * T)
            h = np.maximum(h + np.where(cmd.motors, step_h + rng.normal(0, 0.002, B), 0), 0)
        x = 0.98 * x + rng.normal(0, 1, (B, 2)) * scale * 0.3
        gust = rng.random(B) < 0.002
        x[gust] += 0.15
        var = np.where(rng.random(B) < 0.002, 50 * PF, np.maximum(0.97 * var, PF))
        contact = (h <= 0.005) & (rng.random(B) > 0.05)
        return x.copy(), np.eye(2) * var[:, None, None], h.copy(), contact
    return L.start_batch(B, 0.0), n, observe


def test_step_batch_is_step_run_by_run():
    seen = both(*scripted())
    missing = (EDGES | EVENTS) - seen
    assert not missing, f"the scripts do not visit {missing}"
    for seed in range(2):
        seen |= both(*random_walks(seed, B=16, n=800))
        seen |= both(*flights(seed, B=16, n=1200))
    assert {e for e in seen if isinstance(e, tuple)} <= EDGES   # and nothing else happens


GATE, BUDGET, ABORT = L.ALIGN_GATE, L.DESCEND_BUDGET, L.ABORT_BUDGET
UP, LOW, HIGH = L.TRACK_HEIGHT - L.HEIGHT_TOLERANCE, L.FINAL_HEIGHT + L.HEIGHT_TOLERANCE, 1.0
DW, ST = L.DWELL, L.TOUCHDOWN_SETTLE


def beyond(b, direction=1.0):
    return float(np.nextafter(b, direction))


@pytest.mark.parametrize("phase, dwell_from, t, e, h, contact, expected", [
    (Phase.TAKE_OFF, None, 1.0, 0.3, UP, False, Phase.TRACK),
    (Phase.TAKE_OFF, None, 1.0, 0.3, beyond(UP, 0), False, Phase.TAKE_OFF),
    (Phase.TRACK, None, 1.0, GATE, HIGH, False, Phase.ALIGN),
    (Phase.TRACK, None, 1.0, beyond(GATE), HIGH, False, Phase.TRACK),
    (Phase.ALIGN, None, 1.0, beyond(GATE), HIGH, False, Phase.TRACK),
    (Phase.ALIGN, 0.0, DW, BUDGET, HIGH, False, Phase.DESCEND),
    (Phase.ALIGN, 0.0, beyond(DW, 0), BUDGET, HIGH, False, Phase.ALIGN),
    (Phase.ALIGN, 0.0, DW, beyond(BUDGET), HIGH, False, Phase.ALIGN),
    (Phase.DESCEND, None, 1.0, ABORT, HIGH, False, Phase.DESCEND),
    (Phase.DESCEND, None, 1.0, beyond(ABORT), LOW, False, Phase.ABORT),
    (Phase.DESCEND, None, 1.0, 0.0, LOW, False, Phase.FINAL_DESCENT),
    (Phase.DESCEND, None, 1.0, 0.0, beyond(LOW), False, Phase.DESCEND),
    (Phase.FINAL_DESCENT, None, 1.0, beyond(ABORT), 0.0, True, Phase.ABORT),
    (Phase.TOUCHDOWN, None, ST, 0.0, 0.0, True, Phase.MOTORS_OFF),
    (Phase.TOUCHDOWN, None, beyond(ST, 0), 0.0, 0.0, True, Phase.TOUCHDOWN),
    (Phase.MOTORS_OFF, None, 1.0, 1.0, 1.0, False, Phase.MOTORS_OFF),
])
def test_step_batch_at_each_threshold_is_inclusive_like_step(phase, dwell_from, t, e, h,
                                                             contact, expected):
    # Phase entered at 0 s; covariance 0, so the margin is the error exactly.
    one, cmd1 = L.step(L.SupervisorState(phase, 0.0, dwell_from),
                       L.Observation(t, (e, 0.0), np.zeros((2, 2)), h, 0.0, contact))
    batch = L.SupervisorBatch([L.PHASES.index(phase)], [0.0],
                              [np.nan if dwell_from is None else dwell_from], [0])
    new, cmd = L.step_batch(batch, t, [[e, 0.0]], 0.0, [h], np.array([contact]))
    assert one.phase is expected and new.run(0) == one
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
    args = [err, sigma, np.array([0.0, 0.5, 1.0]), np.array([True, False, False])]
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
