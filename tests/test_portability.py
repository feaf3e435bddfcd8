"""Portability as a tested property: the simulator compiled for numba's generic CPU target
(another machine's code, in a subprocess) gives what the host gives, within the tolerances
the tests hold committed data to. A new test that freezes one machine's bits fails here
first, on any machine, instead of on the next one."""

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import test_simulate_speed_paths as speed
from quadmodel.studies import landing_campaign as LC
from quadmodel.studies import landing_results as LR

pytestmark = pytest.mark.slow

TESTS = Path(__file__).resolve().parent
#: A short disturbed run of both controllers and ten landings at 0.3 m/s (notebook 16.6's
#: campaign), as `test_simulate_speed_paths` and `test_landing_results` fly them.
LANDINGS = range(700, 710)
SCRIPT = textwrap.dedent(f"""
    import pickle, sys
    sys.path.insert(0, {str(TESTS)!r})
    import test_simulate_speed_paths as speed
    from quadmodel.studies import landing_campaign as LC, landing_results as LR
    table = LC.fly_landings(LC.LandingSetup(**LR.CAMPAIGNS[2]), range({LANDINGS.start},
                                                                      {LANDINGS.stop}), 0).table
    pickle.dump((speed._runs(), table), open(sys.argv[1], "wb"))
""")


@pytest.fixture(scope="module")
def generic(tmp_path_factory):
    pytest.importorskip("numba")
    out = tmp_path_factory.mktemp("generic") / "runs.pickle"
    env = dict(os.environ, NUMBA_CPU_NAME="generic", NUMBA_CPU_FEATURES="")
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(out)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    with open(out, "rb") as f:
        return pickle.load(f)


def test_disturbed_runs_compiled_for_a_generic_cpu_match_the_host(generic):
    runs, _ = generic
    assert speed._differences(runs, speed._runs()) == []


def test_landings_compiled_for_a_generic_cpu_match_the_host(generic):
    _, table = generic
    host = LC.fly_landings(LC.LandingSetup(**LR.CAMPAIGNS[2]), LANDINGS, 0).table
    assert LR.compare_runs(host, table).problems() == []
