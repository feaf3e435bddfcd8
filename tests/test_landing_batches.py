"""A landing run's row and trace are a function of ``(seed, run, setup)`` only: the same
flown alone, inside a `landing_campaign.CHUNK`-run batch and in chunks of 7, which is what
lets split runs, thread executors and dask give identical tables (issue 12, section 6)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from quadmodel.simulation import landing
from quadmodel.studies import twin
from quadmodel.studies import landing_campaign as lc

SETUP = lc.LandingSetup(speed=0.3)
RUNS = range(50)
# Batch invariance is a property of the simulator, not of a plant: flown on the default
# plant, on which the ch. 16 system (feed-forward, thrust compensation) lands nearly every
# run, so that the touchdown bookkeeping is exercised and the batches end early.
PLANT = twin.load_twin()


def labels(table: pd.DataFrame) -> pd.DataFrame:
    """`table` with "no failure" as None whatever dtype pandas gave the column (an
    all-success slice is object, a mixed one string)."""
    t = table.reset_index(drop=True).copy()
    t["failure"] = t["failure"].astype(object).where(t["failure"].notna(), None)
    return t


@pytest.fixture(scope="module")
def alone():
    return lc.fly_landings(SETUP, RUNS, 0, record=RUNS, params=PLANT)


@pytest.fixture(scope="module")
def batch():
    return lc.fly_landings(SETUP, lc.CHUNK, 0, record=RUNS, params=PLANT)


@pytest.mark.slow
def test_every_column_is_the_same_alone_and_inside_a_full_chunk(alone, batch):
    pd.testing.assert_frame_equal(labels(alone.table), labels(batch.table.head(len(RUNS))),
                                  check_exact=True)
    # The comparison bites: the chunk flies on long after some of these runs have ended.
    ended = alone.table["time"].dropna()
    assert ended.min() + 1.0 < batch.table["time"].max()


@pytest.mark.slow
def test_every_trace_is_the_same_alone_and_inside_a_full_chunk(alone, batch):
    for r in RUNS:
        pd.testing.assert_frame_equal(alone.traces[r], batch.traces[r], check_exact=True)


@pytest.mark.slow
def test_chunks_of_seven_give_the_same_rows(alone):
    chunked = lc.run_landings(SETUP, range(14), 0, chunk=7, params=PLANT).table
    pd.testing.assert_frame_equal(labels(chunked), labels(alone.table.head(14)),
                                  check_exact=True)


@pytest.mark.slow
def test_a_touchdown_ends_after_its_own_settle_time(alone):
    """A run that touched down in final descent reads "motors off": its supervisor is
    stepped `TOUCHDOWN_SETTLE` past its touchdown and frozen there, its trace ends there."""
    t, T = alone.table, lc.flight_parameters().T
    down = t[t["success"]]
    assert len(down) > 0.9 * len(RUNS)
    for _, row in down.iterrows():
        tr = alone.traces[int(row["run"])]
        codes = tr["phase"].to_numpy()
        assert tr["t"].iloc[-1] == pytest.approx(row["time"] + landing.TOUCHDOWN_SETTLE,
                                                 abs=1.5 * T)
        if landing.PHASES[codes[-1]] is not landing.Phase.ABORT:
            assert row["phase"] == landing.Phase.MOTORS_OFF.value
            assert landing.PHASES[codes[-1]] is landing.Phase.MOTORS_OFF
    # Before the fix a touched-down run read "touchdown" when its batch ended first.
    assert not (t["phase"] == landing.Phase.TOUCHDOWN.value).any()
    assert np.all(t.loc[t["success"], "phase"].isin(
        [landing.Phase.MOTORS_OFF.value, landing.Phase.ABORT.value]))
