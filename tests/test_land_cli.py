"""The `land` and `calibrate` commands tried as a hostile user would: every output path is
checked before the flight or the fit, a figure is written atomically, Ctrl-C ends in one
line (also with worker processes), and a platform speed the predictor cannot be tuned for
is refused with the usable range."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadmodel.model.parameters import Parameters
from quadmodel.studies import calibrate
from quadmodel.studies import landing_campaign as lc

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def no_flight(monkeypatch):
    """Fail the test if a landing is flown: the refusals must come first."""
    def flown(*args, **kwargs):
        raise AssertionError("the input must be checked before flying")
    monkeypatch.setattr(lc, "fly_landings", flown)
    monkeypatch.setattr(lc, "run_landings", flown)


def one_line(result):
    assert result.returncode == 2 and result.stdout == "", result
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


@pytest.mark.parametrize("plot, says", [
    ("noext", "noext: has no extension; name the file noext.png"),
    ("/dev/full", "/dev/full: has no extension"),
    ("", "image file '' is empty"),
    ("bad.xyz", "bad.xyz: has the unknown image type .xyz"),
    ("/sys/landing.png", "/sys/landing.png: no file can be written in /sys"),
    ("missing/landing.png", "the folder missing does not exist"),
])
def test_a_bad_plot_path_is_refused_before_flying(plot, says, run_cli, no_flight, tmp_path,
                                                  monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert says in one_line(run_cli("land", "--one", "--plot", plot))
    assert list(tmp_path.iterdir()) == [] and not Path("/dev/full.png").exists()


def test_ctrl_c_while_the_plot_is_saved_leaves_the_old_file(run_cli, tmp_path, monkeypatch):
    target = tmp_path / "landing.png"
    target.write_bytes(b"the previous plot")

    class Figure:
        def savefig(self, path, **kwargs):
            Path(path).write_bytes(b"\x89PNG half")     # cut short by the interrupt
            raise KeyboardInterrupt

    monkeypatch.setattr(lc, "fly_landings", lambda *a, **k: None)
    monkeypatch.setattr(lc, "figure_landing", lambda result, run: Figure())
    result = run_cli("land", "--one", "--plot", target)
    assert result.returncode == 130
    assert result.stderr == "error: interrupted; no output file was left half-written\n"
    assert target.read_bytes() == b"the previous plot"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["landing.png"]


def test_a_speed_too_slow_for_the_predictor_names_the_usable_range(run_cli, no_flight):
    result = run_cli("land", "--speed", "1e-3")               # argparse: usage, then the error
    assert result.returncode == 2
    line = result.stderr.strip().splitlines()[-1]
    assert "--speed takes the platform speed in [0.0024, 1] m/s" in line
    assert "no path of the predictor's statistics reaches a wall of the 2 m arena" in line
    assert "got '1e-3'" in line
    # The bound: from the arena's centre the farthest wall point, a corner, is AREA/sqrt(2)
    # away, and each path of the statistics lasts STATISTICS_DURATION.
    assert lc.MIN_SPEED * 600.0 >= 2.0 / 2 ** 0.5 > (lc.MIN_SPEED - 1e-4) * 600.0
    with pytest.raises(lc.LandingCampaignError, match=r"speed must be in \[0.0024, 1\] m/s"):
        lc.LandingSetup(speed=0.002)


@pytest.mark.slow
def test_ctrl_c_with_workers_is_one_line_and_stops_them():
    """SIGINT to the whole process group, as a terminal sends it: the workers ignore it, the
    command stops them and says one line, exit 130."""
    psutil = pytest.importorskip("psutil")
    def default_sigint():                  # a test runner's worker may ignore it, and an
        signal.signal(signal.SIGINT, signal.SIG_DFL)   # ignored signal stays so after exec

    proc = subprocess.Popen([sys.executable, "-m", "quadmodel", "land", "--runs", "4000",
                             "--workers", "2", "--json"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 60
        while len(psutil.Process(proc.pid).children()) < 2:    # the pool's workers
            assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read()
            time.sleep(0.2)
        workers = psutil.Process(proc.pid).children()
        time.sleep(2.0)                                        # flying their chunks
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert (proc.returncode, out) == (130, ""), err
    assert err == "error: interrupted; no output file was left half-written\n"
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert alive == []


def test_calibrate_is_a_command_with_help_and_checks_its_path_first(run_cli, monkeypatch,
                                                                    tmp_path):
    def no_fit(*args, **kwargs):
        raise AssertionError("the path must be checked before fitting")
    monkeypatch.setattr(calibrate, "fit", no_fit)
    helped = run_cli("calibrate", "--help")
    assert helped.returncode == 0 and "usage: python -m quadmodel calibrate" in helped.stdout
    assert list(tmp_path.iterdir()) == []
    assert "does not exist" in one_line(run_cli("calibrate", tmp_path / "no" / "fit.toml"))
    assert "is a folder" in one_line(run_cli("calibrate", tmp_path))

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(calibrate, "fit", interrupted)
    result = run_cli("calibrate", tmp_path / "fit.toml")
    assert result.returncode == 130 and result.stderr.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_the_old_module_entry_point_points_to_the_command():
    """``python -m quadmodel.studies.calibrate --help`` used to start the fit and would
    have written a file named --help; now it says where the command is, and does nothing."""
    done = subprocess.run([sys.executable, "-m", "quadmodel.studies.calibrate", "--help"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == ("error: the calibration is a command now: python -m quadmodel "
                           "calibrate [OUT] (--help for its options)\n")
    assert not (REPO / "--help").exists()


@pytest.mark.parametrize("assignment", ["vicon_variance=0.001", "dropout_rate=0.5",
                                        "dropout_duration=0.2"])
def test_sensing_the_landings_would_ignore_is_refused(run_cli, assignment):
    done = run_cli("land", "--one", "--set", assignment)
    assert done.returncode != 0
    assert assignment.split("=")[0] in done.stderr and "drop the --set" in done.stderr
    assert done.stdout == ""


def test_the_flights_own_vicon_variance_is_not_refused():
    p = lc.flight_parameters(Parameters().replace(vicon_variance=lc.FLIGHT_VICON_VARIANCE))
    assert p.vicon_variance == lc.FLIGHT_VICON_VARIANCE


@pytest.mark.parametrize("args, says", [
    (("--plant", "999"), "plant must be a row of the flight twin's ensemble, 0 to"),
    (("--ensemble", "--one"), "--one flies a single landing; --ensemble flies --runs"),
    (("--baseline", "--no-feedforward"), "--baseline is the ch. 15 descent"),
    (("--plant", "1", "--ensemble"), "not allowed with argument"),
    (("--latency", "0.105"), "latency must be whole samples of T = 0.01 s (e.g. 0.1)"),
    (("--latency", "-0.1"), "latency must be >= 0"),
    (("--latency", "nan"), "latency must be"),
    (("--arena", "20"), "arena must be in [1, 10] m"),
])
def test_plant_and_system_flags_that_cannot_fly_are_refused_first(run_cli, no_flight, args,
                                                                  says):
    done = run_cli("land", *args)
    assert done.returncode == 2 and done.stdout == ""
    assert says in done.stderr


def test_plant_and_system_flags_change_what_is_flown(run_cli):
    """Each of --plant, --no-feedforward and --no-thrust-compensation flies something else
    than the default landing of the same seed (its JSON differs), and --plant K flies the
    ensemble's plant K."""
    import json

    def landed(*args):
        done = run_cli("land", "--one", "--seed", "2", "--json", *args)
        assert done.returncode == 0, done
        return json.loads(done.stdout)

    default = landed()
    for args in (("--plant", "3"), ("--no-feedforward",), ("--no-thrust-compensation",),
                 ("--latency", "0.3"), ("--arena", "4")):
        assert landed(*args) != default, args
    from quadmodel.studies.twin import load_ensemble
    member = lc.fly_landings(lc.LandingSetup(), [0], 2, params=load_ensemble()[3]).table
    assert landed("--plant", "3")["time"] == pytest.approx(float(member["time"].iloc[0]),
                                                          nan_ok=True)


def test_land_ensemble_reports_every_plant_and_the_tenth_percentile(run_cli, monkeypatch):
    """--ensemble flies --runs on every plant (here three, each landing or not by a rule)
    and reports the pooled rate, the per-plant rates and the 10th-percentile plant."""
    import json

    import pandas as pd

    from quadmodel.studies import twin

    monkeypatch.setattr(twin, "load_ensemble", lambda *a, **k: [Parameters()] * 3)
    calls = []

    def fly(setup, runs, seed, *, params, executor=None, **kw):
        k = len(calls)
        calls.append(runs)
        success = [i < (runs - k) for i in range(runs)]            # plant k fails k runs
        table = pd.DataFrame({"success": success})
        return lc.LandingRuns(setup, seed, table)

    from quadmodel.studies import landing_results

    monkeypatch.setattr(landing_results, "run_landings", fly)
    done = run_cli("land", "--ensemble", "--runs", "10", "--json")
    assert done.returncode == 0, done
    out = json.loads(done.stdout)
    assert calls == [10, 10, 10]
    assert out["plants"] == [(10 - k) / 10 for k in range(3)]        # plant k fails k of 10
    assert out["rate"] == pytest.approx(0.9)
    assert out["p10"]["plant"] == 2 and out["p10"]["rate"] == 0.8


def test_latency_adds_whole_samples_to_the_plants_delay():
    from quadmodel.studies.twin import load_twin

    p = load_twin()
    assert lc.with_latency(p, 0.1).delay_samples == p.delay_samples + 10
    assert lc.with_latency(p, 0.0) == p
    with pytest.raises(lc.LandingCampaignError, match="whole samples"):
        lc.with_latency(p, 0.015)
