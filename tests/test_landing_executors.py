"""The landing Monte Carlo on executors: the speed sweep on dask and the land command's
--workers equal the local path; an unreachable --scheduler is refused in one line."""

from __future__ import annotations

import contextlib
import io
import json

import pandas as pd
import pytest

from quadmodel.__main__ import main
from quadmodel.simulation import landing
from quadmodel.studies import landing_campaign as lc

SHORT = lc.LandingSetup(duration=4.0)
#: Nothing listens on port 1: the connection is refused until the Client's timeout.
UNREACHABLE = "tcp://127.0.0.1:1"


@pytest.mark.slow
def test_sweep_on_a_dask_local_cluster_equals_the_local_sweep():
    """Two speeds, 6 runs in chunks of 4 (four tasks for two workers): the summary rows
    equal the local path's exactly, since every run is seeded by (seed, run)."""
    distributed = pytest.importorskip("dask.distributed")
    kw = dict(speeds=(0.2, 0.4), runs=6, seed=5, setup=SHORT, chunk=4)
    local = lc.sweep(**kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = lc.sweep(**kw, executor=client)
    pd.testing.assert_frame_equal(remote, local)
    assert local["speed"].tolist() == [0.2, 0.4]
    assert (local["runs"] == 6).all()
    failures = [f.value for f in landing.Failure]
    assert (local[failures].sum(axis=1) == local["runs"] - local["successes"]).all()


@pytest.mark.slow
def test_land_json_with_workers_equals_the_local_json(capsys):
    assert main(["land", "--runs", "4", "--seed", "1", "--json"]) == 0
    here = capsys.readouterr()
    assert main(["land", "--runs", "4", "--seed", "1", "--json", "--workers", "2"]) == 0
    pool = capsys.readouterr()
    assert pool.out == here.out
    out = json.loads(pool.out)
    assert out["runs"] == 4 and out["speed"] == 0.3 and out["task"] == "land"
    assert pool.err == ""                              # --json: no progress bar


@pytest.fixture(scope="module")
def unreachable():
    """(exit code, stderr lines) of ``land --scheduler`` at an address nobody serves (the
    Client waits for its timeout, ~10 s: asked once for the tests below)."""
    pytest.importorskip("dask.distributed")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["land", "--runs", "4", "--scheduler", UNREACHABLE])
    return code, err.getvalue().strip().splitlines()


@pytest.mark.slow
def test_an_unreachable_scheduler_exits_2_with_one_line_naming_it(unreachable):
    code, err = unreachable
    assert code == 2
    assert len(err) == 1
    assert err[0].startswith("error: ") and UNREACHABLE in err[0] and "--scheduler" in err[0]


@pytest.mark.slow
def test_an_unreachable_scheduler_is_not_given_file_advice(unreachable):
    assert "path" not in unreachable[1][0]
