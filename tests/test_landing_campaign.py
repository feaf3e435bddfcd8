"""The landing Monte Carlo of ch. 16 (`quadmodel.studies.landing_campaign`)."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from quadmodel.__main__ import main
from quadmodel.model import ground_effect
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import landing
from quadmodel.simulation.surface import Surface
from quadmodel.studies import landing_campaign as lc

SHORT = lc.LandingSetup(duration=4.0)


@pytest.fixture(scope="module")
def six():
    return lc.fly_landings(SHORT, runs=6, seed=3, record=[2])


def test_hubs_and_ground_load_are_ground_effect_s():
    """The batched geometry equals `ground_effect`'s (which uses scipy's rotations)."""
    rng = np.random.default_rng(0)
    B = 7
    x = np.zeros((B, 15))
    x[:, :2] = rng.uniform(-0.2, 0.2, (B, 2))
    x[:, 2] = -rng.uniform(0.25, 0.5, B)
    x[:, 3:6] = rng.uniform(-0.2, 0.2, (B, 3))
    pad = rng.uniform(-0.1, 0.1, (B, 2))
    p = Parameters()
    surface = Surface(p, "cheeseman_bennett")
    pose = surface.pose(x, pad)
    np.testing.assert_allclose(pose.hubs, ground_effect.rotor_positions(
        x[:, :3], x[:, 3:6], p.arm_length), atol=1e-12)
    load = surface.load(pose, np.ones(B, dtype=bool))
    ref = ground_effect.rotor_multipliers(x[:, :3], x[:, 3:6], pad, p)
    np.testing.assert_allclose(load.thrust, ref.thrust, rtol=1e-12)
    np.testing.assert_allclose(load.roll, ref.roll, atol=1e-12)
    np.testing.assert_allclose(load.pitch, ref.pitch, atol=1e-12)
    # One rotor radius of clearance doubles the disturbances at ge_turbulence = 1.
    level = np.zeros((1, 15))
    level[0, 2] = -(p.platform_height + p.rotor_radius)
    one = surface.load(surface.pose(level, np.zeros((1, 2))), np.ones(1, dtype=bool))
    np.testing.assert_allclose(one.turbulence, 1.0 + p.ge_turbulence, rtol=1e-12)


def test_contact_is_the_skids_on_the_pad_or_a_crash_beside_it():
    p = Parameters()
    surface = Surface(p, "cheeseman_bennett")
    x = np.zeros((3, 15))
    z_touch = -(p.platform_height + p.skid_drop)
    x[0, 2] = z_touch + 1e-3                    # over the pad, just touching
    x[1, 2] = z_touch - 1e-3 + p.platform_height  # nothing below but the floor, 1 mm above it
    x[1, 0] = 1.0
    x[2, 2] = -(p.skid_drop - 1e-3)             # beside the pad, skids below the floor
    x[2, 0] = 1.0
    touch, crash = surface.contact(surface.pose(x, np.zeros((3, 2))))
    assert touch.tolist() == [True, False, False]
    assert crash.tolist() == [False, False, True]


@pytest.mark.slow
def test_a_run_depends_on_seed_and_index_only(six):
    split = pd.concat([lc.fly_landings(SHORT, runs=[0, 1, 2], seed=3).table,
                       lc.fly_landings(SHORT, runs=[3, 4, 5], seed=3).table],
                      ignore_index=True)
    pd.testing.assert_frame_equal(split, six.table)
    with ThreadPoolExecutor(2) as pool:
        chunked = lc.run_landings(SHORT, runs=6, seed=3, executor=pool, chunk=4)
    pd.testing.assert_frame_equal(chunked.table, six.table)
    other = lc.fly_landings(SHORT, runs=6, seed=4).table
    assert not np.allclose(other["mass"], six.table["mass"])


def test_masses_spread_within_ten_percent_and_the_trace_is_recorded(six):
    m = Parameters().m
    assert np.all(np.abs(six.table["mass"] / m - 1) <= lc.MASS_SPREAD)
    assert six.table["mass"].std() > 0
    tr = six.traces[2]
    assert list(tr.columns) == ["t", "x", "y", "z", "pad_x", "pad_y", "h", "phase"]
    # The first sample is recorded after the supervisor's first decision (from track).
    assert tr["t"].iloc[0] == 0.0 and landing.PHASES[tr["phase"].iloc[0]] in (
        landing.Phase.TRACK, landing.Phase.ALIGN)
    np.testing.assert_allclose(tr["h"].iloc[0], landing.TRACK_HEIGHT, atol=1e-12)


def test_take_off_climbs_to_the_tracking_height():
    runs = lc.fly_landings(lc.LandingSetup(task="take-off"), runs=8, seed=0)
    assert runs.table["success"].all()
    assert (runs.table["time"] < lc.TAKE_OFF_TIMEOUT).all()


def test_summary_is_strict_json_with_every_failure_class(six):
    out = lc.summary(six)
    assert set(out["failures"]) == {f.value for f in landing.Failure}
    assert sum(out["failures"].values()) == out["runs"] - out["successes"]
    json.loads(json.dumps(out, allow_nan=False))


@pytest.mark.parametrize("kw, match", [
    (dict(speed=0.0), "speed"), (dict(speed=2.0), "speed"), (dict(controller="MPC"), "controller"),
    (dict(model="magic"), "model"), (dict(task="hover"), "task"), (dict(duration=-1), "duration"),
    (dict(mass_spread=0.7), "mass_spread")])
def test_bad_setups_are_refused(kw, match):
    with pytest.raises(lc.LandingCampaignError, match=match):
        lc.LandingSetup(**kw)


@pytest.mark.parametrize("kw, match", [
    (dict(runs=0), "runs"), (dict(runs=[-1]), "runs"), (dict(seed=-1), "seed"),
    (dict(runs=2, record=[5]), "record"), (dict(setup="LQ"), "setup")])
def test_bad_runs_are_refused(kw, match):
    with pytest.raises(lc.LandingCampaignError, match=match):
        lc.fly_landings(**kw)


@pytest.mark.parametrize("argv, match", [
    (["land", "--speed", "0"], "--speed"), (["land", "--speed", "abc"], "--speed"),
    (["land", "--runs", "0"], "--runs"), (["land", "--seed", "-3"], "--seed"),
    (["land", "--plot", "x.png"], "--one"), (["land", "--baseline", "--take-off"], "take-off"),
    (["land", "--workers", "0"], "--workers")])
def test_land_command_refuses_bad_input_in_one_line(argv, match, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:                    # argparse's usage errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and match in err[-1]


def test_land_one_json_is_one_strict_object(capsys, tmp_path):
    plot = tmp_path / "landing.png"
    assert main(["land", "--one", "--seed", "3", "--json", "--plot", str(plot)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 1 and out["task"] == "land"
    assert plot.stat().st_size > 10_000


def test_the_predictor_measures_one_set_of_platform_paths(monkeypatch):
    from quadmodel.simulation import estimators

    p = Parameters()
    made = []
    real = estimators.random_path
    monkeypatch.setattr(estimators, "random_path",
                        lambda *a, **k: made.append(a) or real(*a, **k))
    from quadmodel.studies import landing_guidance

    landing_guidance._predictor.cache_clear()
    landing_guidance._platform_filter.cache_clear()
    predictor, lead = landing_guidance.predictor_for(p, "LQ", 0.3)
    assert len(made) == len(estimators.STATISTICS_SEEDS)
    # The same filter and lead as the two measures on their own paths.
    paths = estimators.statistics_paths(T=p.T, speed=0.3)
    assert estimators.platform_statistics(T=p.T, paths=paths) == \
        estimators.platform_statistics(T=p.T, speed=0.3)
    assert estimators.platform_frequency(T=p.T, paths=paths) == \
        estimators.platform_frequency(T=p.T, speed=0.3)


def test_the_arena_bounds_the_platform_and_its_slowest_speed():
    with pytest.raises(lc.LandingCampaignError, match=r"arena must be in \[1, 10\] m"):
        lc.LandingSetup(arena=0.5)
    assert lc.min_speed(4.0) == pytest.approx(2 * lc.MIN_SPEED, abs=1e-4)
    with pytest.raises(lc.LandingCampaignError, match="wall of the 10 m arena"):
        lc.LandingSetup(arena=10.0, speed=0.01)
    # A 4 m arena: the platform drives beyond the 2 m arena's walls and stays inside its own.
    runs = lc.fly_landings(lc.LandingSetup(arena=4.0, speed=0.6, duration=20.0), range(4), 0,
                           record=range(4))
    reach = max(float(np.max(np.abs(t[["pad_x", "pad_y"]].to_numpy())))
                for t in runs.traces.values())
    assert 1.0 < reach <= 2.0
