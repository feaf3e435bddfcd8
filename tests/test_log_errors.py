"""Bad flight logs given to ``python -m quadmodel identify`` (issue classes 2, 3, 5, 6, 7):
misnamed or damaged files, Parquet, wrong units, degenerate excitation and the delay
search. Every refusal is one line naming the file, the problem and the fix, exit 2;
warnings are one line each on stderr and in the JSON. The logs are the project's own
synthetic flight (data/synthetic), damaged or converted to the wrong unit."""

import gzip
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from quadmodel.__main__ import main
from quadmodel.identification import excitation, intervals, logs, sysid
from quadmodel.model.parameters import Parameters
from quadmodel.published import DATA

#: The eq. 4.4 roll plant the synthetic flights were flown with.
B0_PHI, A1_PHI, A0_PHI = (getattr(Parameters(), n) for n in ("b0_phi", "a1_phi", "a0_phi"))

SYNTHETIC = DATA / "synthetic" / "identification_flight_precise.csv.gz"
NOISY = DATA / "synthetic" / "identification_flight.csv.gz"
# The roll actuation of the synthetic flight (60-120 s), cut to 30 s to keep the fits fast.
ROLL = ("--axis", "roll", "--start", "60", "--stop", "90")


@pytest.fixture(scope="module")
def flight():
    return pd.read_csv(SYNTHETIC)


def run(capsys, path, *options):
    """Exit code, stdout and the stderr lines of ``identify path options``."""
    code = main(["identify", str(path), *options])
    out, err = capsys.readouterr()
    return code, out, [line for line in err.splitlines() if line]


def refused(capsys, path, *options):
    """The one error line of a refused ``identify``; asserts exit 2 and the file named."""
    code, out, err = run(capsys, path, *options)
    assert code == 2 and out == "" and len(err) == 1, (code, out, err)
    assert err[0].startswith(f"error: {path}"), err
    return err[0]


def written(tmp_path, log, name="flight.csv"):
    path = tmp_path / name
    log.to_csv(path, index=False)
    return path


# --- class 2: content that does not match the name -------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory, flight):
    d = tmp_path_factory.mktemp("files")
    text = flight.iloc[:3000].to_csv(index=False).encode()
    packed = gzip.compress(text)
    (d / "truncated.csv.gz").write_bytes(packed[: len(packed) // 2])
    (d / "plain.csv.gz").write_bytes(text)
    (d / "packed.csv").write_bytes(packed)
    (d / "flight.csv").write_bytes((DATA / "betaflight" / "example_smooth_tune.BBL")
                                   .read_bytes()[:20000])
    flight.iloc[:3000].to_parquet(d / "table.csv")
    (d / "noise.csv").write_bytes(np.random.default_rng(0).bytes(5000))
    (d / "empty.csv").write_bytes(b"")
    (d / "text.parquet").write_bytes(text)
    (d / "binary.csv.gz").write_bytes(gzip.compress(np.random.default_rng(1).bytes(5000)))
    lines = text.decode().splitlines()
    (d / "extra.csv").write_text("\n".join(lines[:5] + ["1,2,3,4,5,6,7,8,9,10,11,12"]
                                           + lines[5:]) + "\n")
    (d / "quote.csv").write_text("\n".join(lines[:300] + ['0.3,"open'] + lines[300:]) + "\n")
    (d / "semicolon.csv").write_text("\n".join(l.replace(",", ";") for l in lines) + "\n")
    (d / "folder.csv").mkdir()
    return d


@pytest.mark.parametrize("name, kind, says", [
    ("truncated.csv.gz", "gzip", "gzip stream is truncated or damaged.*export the log again"),
    ("plain.csv.gz", "text", "name says .csv.gz but the file holds plain text; rename it to "
                             "plain.csv$"),
    ("packed.csv", "gzip", "holds gzip-compressed data; rename it to packed.csv.gz$"),
    ("flight.csv", "blackbox", "holds a Betaflight blackbox log \\(header 'H Product:Blackbox'"
                               "\\); rename it to flight.BBL"),
    ("table.csv", "parquet", "holds a Parquet table; rename it to table.parquet$"),
    ("noise.csv", "binary", "holds binary data of no known log format; check that this is "
                            "the flight log"),
    ("empty.csv", "empty", "holds nothing \\(0 bytes\\); export the log again"),
    ("text.parquet", "text", "holds plain text; rename it to text.csv$"),
    ("binary.csv.gz", "gzip", "decompresses to binary data at byte \\d+, not CSV text"),
    ("extra.csv", "text", "extra.csv, line 6: 12 fields where the header has 11"),
    ("quote.csv", "text", "data row 300: a quoted field is never closed"),
    ("semicolon.csv", "text", "header is one column separated by ';': write the CSV with "
                              "commas"),
])
def test_content_is_sniffed_and_named(files, capsys, name, kind, says):
    path = files / name
    assert logs.sniff(path) == kind
    with pytest.raises(logs.LogError, match=says) as err:
        logs.load_log(path)
    assert str(err.value).startswith(str(path))
    line = refused(capsys, path, "--axis", "roll")
    assert "Error tokenizing" not in line and "codec" not in line and "EOFError" not in line


def test_a_comment_in_latin_1_is_read_as_text(tmp_path, flight, capsys):
    """A '#' comment is not data, so its encoding does not matter: the log reads as the same
    log without it, at any line. A data line that is not UTF-8 is refused naming the line,
    as text in another encoding, never as binary data."""
    body = flight[(flight["t"] >= 60) & (flight["t"] < 90)].to_csv(index=False).encode()
    plain = tmp_path / "plain.csv"
    plain.write_bytes(body)
    commented = tmp_path / "commented.csv"
    commented.write_bytes("# pilot: José\n".encode("latin-1") + body)
    assert logs.sniff(commented) == "text"
    pd.testing.assert_frame_equal(logs.load_log(commented), logs.load_log(plain))
    lines = body.split(b"\n")
    packed = tmp_path / "late.csv.gz"     # past the first 4096 bytes, and compressed
    packed.write_bytes(gzip.compress(b"\n".join(lines[:500] + ["# Møller".encode("latin-1")]
                                                + lines[500:])))
    pd.testing.assert_frame_equal(logs.load_log(packed), logs.load_log(plain))
    results = [run(capsys, path, "--axis", "roll", "--json") for path in (commented, plain)]
    assert results[0][0] == 0 and results[0] == results[1]
    lines[40] += " é".encode("latin-1")
    (bad := tmp_path / "bad.csv").write_bytes(b"\n".join(lines))
    line = refused(capsys, bad, "--axis", "roll")
    assert line == (f"error: {bad}, line 41: text in an encoding other than UTF-8 (byte 0xe9 "
                    f"at character {len(lines[40])}); save the log as UTF-8")


def test_a_folder_is_not_a_log(files, capsys):
    assert "is a folder, not a log file" in refused(capsys, files / "folder.csv")


# --- class 3: Parquet ----------------------------------------------------------------------

def test_parquet_round_trip_identifies_as_the_csv(tmp_path, flight, capsys):
    log = flight[(flight["t"] >= 60) & (flight["t"] < 90)]
    csv = written(tmp_path, log)
    parquet = tmp_path / "flight.parquet"
    log.to_parquet(parquet)
    assert logs.sniff(parquet) == "parquet"
    pd.testing.assert_frame_equal(logs.load_log(parquet), logs.load_log(csv))
    results = []
    for path in (csv, parquet):
        code, out, err = run(capsys, path, "--axis", "roll", "--json")
        assert code == 0 and err == [], err
        results.append(json.loads(out))
    assert results[0] == results[1]
    assert results[0][0]["params"]["b0"] == pytest.approx(B0_PHI, rel=0.02)   # eq. 4.4


# --- class 5: units ------------------------------------------------------------------------

ATTITUDE = ["phi", "theta", "psi", "S_phi", "S_theta", "S_psi"]


def gentle(flight, scale=0.05):
    """The synthetic flight with sticks and angles scaled down: a gentle flight (roll below
    1.1 deg), still eq. 4.4-4.6 since the attitude model is linear."""
    out = flight.copy()
    out[ATTITUDE] = out[ATTITUDE] * scale
    return out


def test_a_gentle_flight_in_degrees_is_refused_by_the_rate_it_implies(tmp_path, flight,
                                                                      capsys):
    ok = gentle(flight)
    code, out, err = run(capsys, written(tmp_path, ok, "ok.csv"), *ROLL, "--json")
    assert code == 0 and err == []
    assert json.loads(out)[0]["excitation"]["gain_ratio"] == pytest.approx(1.0, abs=0.05)
    degrees = ok.assign(**{c: np.degrees(ok[c]) for c in ("phi", "theta", "psi")})
    assert degrees["phi"].abs().max() < np.pi / 2          # no range check can see it
    line = refused(capsys, written(tmp_path, degrees), *ROLL)
    assert "roll axis: w_phi is 57" in line and "most likely the angles are in degrees" in line
    assert "numpy.radians" in line
    line = refused(capsys, written(tmp_path, degrees), "--axis", "yaw", "--start", "120")
    assert "yaw axis: w_psi is 57" in line and "eq. 4.6" in line


def test_a_large_but_possible_gain_is_warned_not_refused(tmp_path, flight, capsys):
    # Rates ten times eq. 4.4's: 17 rad/s at full stick, fast for the X-3D-BL but within a
    # flight controller's range, so the unit is only suspected.
    log = gentle(flight)
    log[["phi", "theta", "psi"]] *= 10
    code, out, err = run(capsys, written(tmp_path, log), *ROLL, "--json")
    assert code == 0 and len(err) == 1
    assert "w_phi is 9.98 times what eq. 4.4 predicts" in err[0] and "check the units" in err[0]
    assert json.loads(out)[0]["params"]["b0"] == pytest.approx(10 * B0_PHI, rel=0.02)


@pytest.mark.parametrize("angle, value, says", [
    ("phi", 2.0, "2.000 rad \\(115 deg\\) is beyond the \\+-90 deg .* look like degrees"),
    ("theta", 4.0, "beyond the \\+-90 deg .* look like degrees"),
    ("phi", 20.0, "values up to 20.0 look like degrees"),
    ("psi", 4.0, "outside \\+-pi; if yaw is in radians wrap it .* if the angles are in "
                 "degrees convert"),
])
def test_angles_out_of_range_name_degrees(tmp_path, flight, capsys, angle, value, says):
    """Half a second of the log beyond the range: a stretch in another unit, not a spike."""
    log = flight.iloc[:3000].copy()
    log.loc[1000:1049, angle] = value
    with pytest.raises(logs.LogError, match=says):
        logs.validate_log(log)
    assert "wrap the angle" not in refused(capsys, written(tmp_path, log))


@pytest.mark.parametrize("angle, rows, values, says", [
    ("phi", [800], [1e300], r"column 'phi', row 800: 1e\+300 rad is a non-physical single "
                            r"sample, beyond \+-1.57 rad between neighbours within it "
                            r"\(-?\d\.\d+(e-\d+)?, -?\d\.\d+(e-\d+)? rad\); drop or "
                            r"interpolate it"),
    ("theta", [700, 1500], [-40.0, 1e9], r"column 'theta', row 700: -40 rad is a "
                                          r"non-physical single sample \(2 such samples, "
                                          r"the first here\)"),
    ("psi", [900], [7.0], r"column 'psi', row 900: 7 rad is a non-physical single sample, "
                          r"beyond \+-3.14 rad"),
])
def test_a_lone_non_physical_sample_is_named_not_taken_for_degrees(
        tmp_path, flight, capsys, angle, rows, values, says):
    log = flight.iloc[:3000].copy()
    log.loc[rows, angle] = values
    with pytest.raises(logs.LogError, match=says):
        logs.validate_log(log)
    line = refused(capsys, written(tmp_path, log))
    assert "degrees" not in line and f"row {rows[0]}" in line


def test_sticks_in_plus_minus_one_are_refused(tmp_path, flight, capsys):
    all_sticks = flight.assign(**{c: flight[c] / 100 for c in logs.STICKS})
    assert "the sticks look normalised to +-1; multiply them by 100" in refused(
        capsys, written(tmp_path, all_sticks), *ROLL)
    # Collective in +-100 but the attitude sticks in +-1: the gain gives it away.
    attitude = flight.assign(**{c: flight[c] / 100 for c in ("S_phi", "S_theta", "S_psi")})
    line = refused(capsys, written(tmp_path, attitude), *ROLL)
    assert "w_phi is 99" in line and "most likely the sticks are normalised to +-1" in line


def test_pwm_sticks_are_named(tmp_path, flight):
    log = flight.iloc[:3000].assign(S_col=1500 + 5 * flight["S_col"].iloc[:3000])
    with pytest.raises(logs.LogError, match="PWM pulse width in us: map 1000..2000 us"):
        logs.validate_log(log)


@pytest.mark.parametrize("factor, says", [
    (1e3, "the time is in milliseconds; divide t by 1000"),
    (1e6, "the time is in microseconds; divide t by 1e\\+06"),
    (2.0, "median sampling interval 0.02 s \\(50 Hz\\), expected 0.01 s .* resample"),
])
def test_time_units_are_named(tmp_path, flight, capsys, factor, says):
    log = flight.iloc[:3000].assign(t=flight["t"].iloc[:3000] * factor)
    with pytest.raises(logs.LogError, match=says):
        logs.validate_log(log)
    refused(capsys, written(tmp_path, log))


# --- class 6: degenerate data --------------------------------------------------------------

def test_a_one_sample_blip_is_refused_before_the_fit(tmp_path, flight, capsys):
    log = flight.assign(S_phi=0.0)
    log.loc[7000, "S_phi"] = 50.0
    line = refused(capsys, written(tmp_path, log), *ROLL)
    assert "roll axis: S_phi: the input moves in only about 1 sample(s)" in line
    assert excitation.active_samples(log["S_phi"]) == pytest.approx(1.0)
    pulse, step = np.r_[np.zeros(45), np.ones(10), np.zeros(45)], np.r_[np.zeros(30), np.ones(70)]
    assert excitation.active_samples(pulse) == pytest.approx(10)
    assert excitation.active_samples(step) == pytest.approx(30)


def test_a_constant_input_names_its_axis(tmp_path, flight, capsys):
    line = refused(capsys, written(tmp_path, flight.assign(S_theta=0.0)), "--axis", "all")
    assert "pitch axis: S_theta: the input is constant (0)" in line


def test_all_zero_angles_are_refused_at_once(tmp_path, flight, capsys):
    import time

    log = flight.assign(phi=0.0, theta=0.0, psi=0.0)
    start = time.perf_counter()
    assert "phi, theta and psi are 0 in every sample" in refused(capsys, written(tmp_path, log))
    assert time.perf_counter() - start < 5        # it took 58 s: dropout search was O(n^2)
    assert not logs.find_dropouts(log).any()      # a level log is not a dropout


def test_validation_must_be_held_out(tmp_path, flight, capsys):
    path = written(tmp_path, flight)
    assert "lies inside the estimation segment [60, 90) s" in refused(
        capsys, path, *ROLL, "--validate", "60", "90")
    code, out, err = run(capsys, path, *ROLL, "--validate", "80", "110", "--json")
    assert code == 0 and len(err) == 1
    assert err[0].startswith(f"warning: {path}, roll axis: validation segment [80.0, 110.0) s "
                             "overlaps the estimation segment [60, 90) s in 33% of its")
    assert json.loads(out)[0]["warnings"] == [err[0].split("roll axis: ", 1)[1]]


def test_weak_excitation_is_reported_and_warned(tmp_path, flight, capsys):
    path = written(tmp_path, flight)
    # 60-120 s the pitch stick is only the slow pilot: nothing in the band of eq. 4.5.
    code, out, err = run(capsys, path, "--axis", "pitch", "--start", "60", "--stop", "90",
                         "--json")
    assert code == 0 and len(err) == 1
    assert "pitch axis: S_theta has 0.00" in err[0] and "band 2.47-24.8 rad/s" in err[0]
    (s,) = json.loads(out)
    assert s["excitation"]["in_band_rms"] < excitation.MIN_IN_BAND_RMS
    code, out, err = run(capsys, path, *ROLL, "--json")
    (s,) = json.loads(out)
    assert code == 0 and err == [] and s["warnings"] == []
    assert s["excitation"]["in_band_rms"] > 30 and s["excitation"]["band"] == pytest.approx(
        [1.759, 49.49], rel=1e-3)
    code, out, _ = run(capsys, path, *ROLL)
    assert "excitation: input RMS" in out


# --- class 7: the delay search and fits that diverge ---------------------------------------

def test_bartlett_lag_leaves_out_a_constant_column():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(3000, 2))
    with_constant = np.column_stack([g, np.zeros(3000)])
    with np.errstate(all="raise"):
        assert intervals.bartlett_lag(with_constant) == intervals.bartlett_lag(g)
        assert intervals.bartlett_lag(np.ones((3000, 3))) == 0
    assert sysid.bartlett_lag is intervals.bartlett_lag


def test_a_diverging_candidate_is_skipped_and_noted(monkeypatch):
    rng = np.random.default_rng(7)
    u = 60 * np.sin(np.cumsum(rng.normal(0.05, 0.02, 3000)))
    y = sysid.simulate_tf(B0_PHI, (A1_PHI, A0_PHI), u, 0.01, delay=2)
    honest = sysid._fit_once
    bad = {4}

    def diverging(u, y, T, order, delay, *rest):
        fit = honest(u, y, T, order, delay, *rest)
        return replace(fit, params={**fit.params, "b0": np.nan}) if delay in bad else fit

    monkeypatch.setattr(sysid, "_fit_once", diverging)
    fit = sysid.fit_oe(u, y, 0.01, delay="auto", max_delay=5)
    assert fit.delay == 2
    assert fit.warnings == ("delay search skipped 1 of 6 candidates whose fit diverged "
                            "(delays 4) and searched the rest",)
    bad.update(range(6))
    with pytest.raises(logs.LogError, match="no delay in 0..5 samples gives a fit: the fit "
                                            "of output to input \\(delay 0\\) diverged"):
        sysid.fit_oe(u, y, 0.01, delay="auto", max_delay=5)


@pytest.mark.parametrize("scale_u, scale_y, says", [
    (1e160, 1.0, "input: values up to .* are too large for the fit to square"),
    (1e-300, 1.0, "the fit of output to input \\(delay 0\\) diverged: the model's response "
                  "is not finite from the start"),
])
def test_fits_that_cannot_be_computed_say_so(scale_u, scale_y, says):
    rng = np.random.default_rng(0)
    with np.errstate(all="ignore"), pytest.raises(logs.LogError, match=says):
        sysid.fit_oe(scale_u * rng.normal(size=3000), scale_y * rng.normal(size=3000), 0.01)


@pytest.mark.slow
def test_delay_auto_with_max_delay_40_on_the_synthetic_log(capsys):
    """It stopped with "cannot convert float NaN to integer": a candidate of the noisy
    roll fit drove a1 to 4e-9, whose score column is then constant (0/0 in bartlett_lag)."""
    code, out, err = run(capsys, NOISY, "--axis", "roll", "--delay", "auto", "--max-delay",
                         "40", "--json")
    assert code == 0, err
    (s,) = json.loads(out)
    assert s["delay"] == 0                  # the synthetic flight has no input delay


def test_a_delay_search_too_long_for_its_segment_is_refused_at_once(capsys):
    """--max-delay 5000 on the 180-s (18000-sample) log: 5001 fits of 18000 samples would run
    for half an hour; every candidate must leave the fit 90 % of the segment, so at most a
    tenth of it (1799 samples) may be searched, and the refusal says so before any fit."""
    line = refused(capsys, NOISY, "--axis", "roll", "--delay", "auto", "--max-delay", "5000")
    assert line.endswith("roll axis: max_delay (--max-delay) must be a whole number in "
                         "[0, 1799] samples (0-17.99 s) for this segment of 18000 samples, so "
                         "that every candidate delay leaves the fit 90% of it; got 5000: "
                         "search fewer delays or fit a longer segment")


def test_the_delay_search_bound_and_its_progress(capsys):
    rng = np.random.default_rng(3)
    u = np.repeat(rng.choice([-20.0, 20.0], 30), 10)              # 300 samples, 3 s
    y = sysid.simulate_tf(B0_PHI, (A1_PHI, A0_PHI), u, 0.01, delay=2)
    assert sysid.max_delay_limit(300) == 29
    calls = []
    fit = sysid.fit_oe(u, y, 0.01, delay="auto", max_delay=29,
                       progress=lambda done, total: calls.append((done, total)))
    assert fit.delay == 2 and calls == [(k, 30) for k in range(1, 31)]
    for bad in (30, -1, 2.5):
        with pytest.raises(logs.LogError, match=r"must be a whole number in \[0, 29\] samples "
                                                r"\(0-0.29 s\) for this segment of 300"):
            sysid.fit_oe(u, y, 0.01, delay="auto", max_delay=bad)
    # The command line says how far a search of more than 20 candidates is, in ten lines.
    code, out, err = run(capsys, NOISY, "--axis", "roll", "--start", "60", "--stop", "63",
                         "--delay", "auto", "--max-delay", "25", "--json")
    assert code == 0
    progress = [line for line in err if "delay search" in line]
    assert len(progress) == 10 and progress[-1].startswith(
        f"{NOISY}, roll axis: delay search 26/26 candidates (")
    assert all(line in progress or line.startswith("warning: ") for line in err)


def test_max_delay_without_delay_auto_is_a_usage_error(tmp_path, flight, capsys):
    path = written(tmp_path, flight.iloc[6000:9000])
    code, out, err = run(capsys, path, "--axis", "roll", "--max-delay", "5")
    assert code == 2 and err == ["error: --max-delay bounds the search of --delay auto; with "
                                 "--delay 0 it would be ignored: add --delay auto or drop it"]
