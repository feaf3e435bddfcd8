import json

import numpy as np
import pandas as pd
import pytest
from scipy import signal

from quadmodel.identification import logs, sysid
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters

T = 0.01
# The roll plant of eq. 4.4 as the model carries it (an input of `Parameters`).
TRUE = dict(zip(("b0", "a1", "a0"), Parameters().transfer_function("phi")))


def stick(rng, n, cutoff_hz=2.0, amplitude=60.0):
    b, a = signal.butter(2, cutoff_hz, fs=1 / T)
    u = signal.lfilter(b, a, rng.normal(size=n))
    return amplitude * u / np.abs(u).max()


def roll_data(seed, n=6000, noise=0.05):
    rng = np.random.default_rng(seed)
    u = stick(rng, n)
    y0 = sysid.simulate_tf(TRUE["b0"], (TRUE["a1"], TRUE["a0"]), u, T)
    return u, y0 + noise * np.std(y0) * rng.normal(size=n)


def make_log(n=500, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    return pd.DataFrame({
        "t": t, "x": 0.1 * np.sin(t), "y": 0.1 * np.cos(t), "z": -1 + 0 * t,
        "phi": 0.2 * np.sin(2 * t), "theta": 0.1 * np.cos(3 * t),
        "psi": np.angle(np.exp(1j * 0.8 * t)),
        "S_phi": stick(rng, n), "S_theta": stick(rng, n), "S_col": 30 + 0 * t,
        "S_psi": stick(rng, n)})


def test_output_error_fit_recovers_eq_4_4_within_its_interval():
    u, y = roll_data(1)
    fit = sysid.fit_oe(u, y, T)
    for k, v in TRUE.items():
        lo, hi = fit.ci95[k]
        assert lo <= v <= hi, (k, v, fit.ci95[k])
    np.testing.assert_allclose(sorted(np.real(fit.poles)), [-49.49, -17.59], atol=0.5)
    assert fit.dc_gain == pytest.approx(TRUE["b0"] / TRUE["a0"], rel=0.01)
    assert 90 < fit.fit_percent < 100


def test_intervals_are_honest_over_seeds():
    hits = {k: 0 for k in TRUE}
    seeds = range(20)
    for seed in seeds:
        fit = sysid.fit_oe(*roll_data(100 + seed, n=3000), T)
        for k, v in TRUE.items():
            lo, hi = fit.ci95[k]
            hits[k] += lo <= v <= hi
    # Nominal 95 %: fewer than 15 of 20 has probability < 0.3 % for an honest interval.
    assert all(h >= 15 for h in hits.values()), hits


def test_first_order_structure_fits_worse():
    u, y = roll_data(2, noise=0.01)
    second, first = sysid.fit_oe(u, y, T), sysid.fit_oe(u, y, T, order=1)
    assert second.fit_percent > first.fit_percent + 3


def test_residual_tests_detect_a_wrong_model():
    u, y = roll_data(3)
    good = sysid.fit_oe(u, y, T)
    assert sysid.residual_tests(good.residuals, u).white
    bad = sysid.fit_oe(u, y, T, order=1)
    assert not sysid.residual_tests(bad.residuals, u).white


def test_body_rates_follow_eq_3_7():
    log = make_log(2000)
    rates = logs.body_rates(log)
    t = log["t"].to_numpy()
    phi, theta = 0.2 * np.sin(2 * t), 0.1 * np.cos(3 * t)
    phi_d, theta_d, psi_d = 0.4 * np.cos(2 * t), -0.3 * np.sin(3 * t), 0.8 + 0 * t
    w_psi = -np.sin(phi) * theta_d + np.cos(phi) * np.cos(theta) * psi_d
    inner = slice(50, -50)
    np.testing.assert_allclose(rates["w_phi"][inner], (phi_d - np.sin(theta) * psi_d)[inner],
                               atol=2e-3)
    np.testing.assert_allclose(rates["w_psi"][inner], w_psi[inner], atol=2e-3)


def test_dropouts_are_found_and_repaired():
    log = make_log(600)
    broken = log.copy()
    broken.loc[[100, 101, 350], ["phi", "theta", "psi"]] = 0.0
    mask = logs.find_dropouts(broken)
    assert set(np.flatnonzero(mask)) == {100, 101, 350}
    repaired = logs.repair_dropouts(broken)
    np.testing.assert_allclose(repaired["phi"], log["phi"], atol=2e-3)
    assert (broken.loc[100, "phi"] == 0.0)            # input untouched
    spikes = logs.body_rates(broken)["w_phi"].abs().max()
    clean = logs.body_rates(repaired)["w_phi"].abs().max()
    assert spikes > 5 * clean


def test_level_hover_is_not_a_dropout():
    log = make_log(300)
    log.loc[:, ["phi", "theta", "psi"]] = 0.0
    assert not logs.find_dropouts(log).any()


@pytest.mark.parametrize("change, message", [
    (lambda d: d.drop(columns="S_col"), "missing column.*S_col"),
    (lambda d: d.rename(columns={"phi": "Phi"}), "found 'Phi': rename"),
    (lambda d: d.assign(theta=d["theta"].where(d.index != 7, np.nan)),
     "column 'theta', row 7: nan is not finite"),
    (lambda d: d.assign(x=d["x"].astype(object).where(d.index != 3, "oops")),
     "column 'x', row 3"),
    (lambda d: d.assign(t=d["t"].where(d.index != 10, d["t"].shift(1))), "row 10: duplicated"),
    (lambda d: d.assign(t=d["t"].where(d.index != 10, 0.0)), "row 10: time decreases"),
    (lambda d: d.assign(t=d["t"] * 1.5), "sampling interval"),
    (lambda d: d.assign(phi=np.degrees(d["phi"]) * 20), "look like degrees"),
    (lambda d: d.assign(psi=d["psi"] + 1.0), "outside \\+-pi"),
    (lambda d: d.assign(S_psi=d["S_psi"] * 3), "stick range"),
    (lambda d: d.iloc[:50], "at least 200"),
    (lambda d: d.iloc[:0], "log has 0 samples"),
    (lambda d: d.assign(psi=d["psi"].where(d.index != 4, np.inf)),
     "column 'psi', row 4: inf is not finite"),
    (lambda d: d.to_numpy(), "must be a pandas DataFrame, got ndarray"),
])
def test_malformed_logs_are_rejected_with_the_fix(change, message):
    with pytest.raises(logs.LogError, match=message):
        logs.validate_log(change(make_log()))


def test_validation_does_not_modify_the_input_and_loads_csv(tmp_path):
    log = make_log()
    before = log.copy()
    logs.validate_log(log)
    pd.testing.assert_frame_equal(log, before)
    path = tmp_path / "flight.csv"
    log.to_csv(path, index=False)
    pd.testing.assert_frame_equal(logs.load_log(path), logs.validate_log(log))
    log.to_csv(tmp_path / "flight.csv.gz", index=False)
    pd.testing.assert_frame_equal(logs.load_log(tmp_path / "flight.csv.gz"),
                                  logs.validate_log(log))
    (tmp_path / "flight.txt").write_text("t,x\n")
    with pytest.raises(logs.LogError, match="unknown log format"):
        logs.load_log(tmp_path / "flight.txt")
    with pytest.raises(logs.LogError, match="no log at"):
        logs.load_log(tmp_path / "missing.csv")


def test_fit_rejects_unusable_data():
    with pytest.raises(logs.LogError, match="constant"):
        sysid.fit_oe(np.ones(1000), np.zeros(1000), T)
    with pytest.raises(logs.LogError, match="equal length"):
        sysid.fit_oe(np.ones(1000), np.zeros(999), T)


def flight_log(seed=5, n=3000):
    """A roll-only log whose body rate follows eq. 4.4 (level attitude, no yaw)."""
    rng = np.random.default_rng(seed)
    u = stick(rng, n)
    # The roll angle is the ZOH response of H_phi(s) / s, sampled like the Vicon.
    phi = sysid.simulate_tf(TRUE["b0"], (TRUE["a1"], TRUE["a0"], 0.0), u, T)
    log = make_log(n, seed)
    log["phi"], log["theta"], log["psi"] = phi, 0.0, 0.0
    log["S_phi"], log["S_theta"], log["S_psi"] = u, 0.0, 0.0
    log.loc[[500, 1700], ["phi", "theta", "psi"]] = 0.0      # two Vicon dropouts
    return log


def test_identify_runs_the_pipeline_with_dropout_repair():
    log = flight_log()
    fit = sysid.identify(log, "roll")
    assert fit.fit_percent > 95
    assert fit.params["a0"] == pytest.approx(TRUE["a0"], rel=0.05)
    unrepaired = sysid.identify(log, "roll", repair=False)
    assert unrepaired.fit_percent < fit.fit_percent - 5
    with pytest.raises(logs.LogError, match="segment"):
        sysid.identify(log, "roll", start=10.0, stop=11.0)


@pytest.mark.slow
def test_cli_identify_prints_json(tmp_path):
    import json
    import subprocess
    import sys

    path = tmp_path / "flight.csv"
    flight_log().to_csv(path, index=False)
    out = subprocess.run([sys.executable, "-m", "quadmodel", "identify", str(path), "--axis",
                          "roll", "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data[0]["axis"] == "roll" and {"params", "stderr", "poles", "fit_percent"} <= set(data[0])
    bad = subprocess.run([sys.executable, "-m", "quadmodel", "identify",
                          str(tmp_path / "none.csv")], capture_output=True, text=True)
    assert bad.returncode == 2 and "no log at" in bad.stderr


# --- ZOH, intervals under coloured residuals, delay, bounds, frames, CLI options -----------

@pytest.mark.parametrize("b0, den, Ts", [(TRUE["b0"], (TRUE["a1"], TRUE["a0"]), 0.01),
                                         (3.0, (20.0,), 0.002),
                                         (1.0, (TRUE["a1"], TRUE["a0"], 0.0), 0.01),
                                         (2.4e4, (190.5, 2.26e4), 0.002)])
def test_zoh_equals_control_c2d(b0, den, Ts):
    import control as ct

    sysd = ct.c2d(ct.tf([b0], [1.0, *den]), Ts, method="zoh")
    num, dend = sysid.zoh(b0, den, Ts)
    ref = np.asarray(sysd.num[0][0], float)
    np.testing.assert_allclose(num[len(num) - len(ref):], ref, rtol=1e-8)
    np.testing.assert_allclose(dend, sysd.den[0][0], rtol=1e-10, atol=1e-14)


def test_zoh_reproduces_the_step_response_at_a_repeated_pole():
    p, b0, Ts = 72.6, 3.0, 0.002                   # critically damped: (s + p)^2
    t = np.arange(300) * Ts
    exact = b0 / p ** 2 * (1 - np.exp(-p * t) * (1 + p * t))
    y = sysid.simulate_tf(b0, (2 * p, p * p), np.ones(300), Ts)
    np.testing.assert_allclose(y, exact, rtol=1e-12, atol=1e-15)


VICON_PRECISION = VICON_PRECISION_VARIANCE  # ch. 1.3 (ch. 5.2's 0.002 drowns the rates)


def pipeline_data(seed, n=3000, vicon_variance=VICON_PRECISION, disturbance=0.0):
    """Eq. 4.4 roll driven by a band-limited stick; the measured rate is what Appendix A.1
    computes: the angle (integral of the rate, plus Vicon noise) differentiated and filtered
    by the zero-phase 25-Hz Butterworth. `disturbance` [rad/s] adds a slow (0.3 Hz
    first-order) rate disturbance, e.g. gusts or unmodelled slow dynamics."""
    rng = np.random.default_rng(seed)
    u = stick(rng, n)
    # The sampled angle: the ZOH response of H_phi(s) / s, exact at the samples.
    phi = sysid.simulate_tf(TRUE["b0"], (TRUE["a1"], TRUE["a0"], 0.0), u, T)
    if disturbance:
        b, a = signal.butter(1, 0.3, fs=1 / T)
        d = signal.lfilter(b, a, rng.normal(size=n))
        d = disturbance * d / d.std()
        phi = phi + np.concatenate([[0.0], np.cumsum(0.5 * (d[1:] + d[:-1])) * T])
    phi = phi + np.sqrt(vicon_variance) * rng.normal(size=n)
    b, a = signal.butter(2, 25.0, fs=1 / T)
    return u, signal.filtfilt(b, a, np.gradient(phi, T))


# Over 40 seeds an honest 95 % interval contains the truth X ~ Binomial(40, 0.95) times:
# P(X <= 32) = 0.07 %, so "at least 33 of 40" almost never fails an honest interval, while a
# white-noise interval that covers ~60 % (below) passes it with probability ~1e-6. The band
# also passes a slightly short interval (coverage 0.90: 96 %), which is what the HAC one is
# under a slow disturbance (measured over 80 seeds: 71-73 of 80).
SEEDS, HONEST_MIN = 40, 33


def coverage(disturbance):
    hits = {c: dict.fromkeys(TRUE, 0) for c in sysid.COVARIANCES}
    se = {c: {k: [] for k in TRUE} for c in sysid.COVARIANCES}
    estimates = {k: [] for k in TRUE}
    for seed in range(SEEDS):
        u, y = pipeline_data(500 + seed, disturbance=disturbance)
        for c in sysid.COVARIANCES:
            fit = sysid.fit_oe(u, y, T, covariance=c)
            for k, v in TRUE.items():
                lo, hi = fit.ci95[k]
                hits[c][k] += lo <= v <= hi
                se[c][k].append(fit.stderr[k])
        for k in TRUE:
            estimates[k].append(fit.params[k])
    spread = {c: {k: np.mean(se[c][k]) / np.std(estimates[k]) for k in TRUE} for c in se}
    return hits, spread


def test_hac_intervals_are_honest_where_white_ones_under_cover():
    """A slow disturbance in the rate colours the residuals at the input's frequencies:
    ``s^2 (J'J)^-1`` then under-covers clearly, the Newey-West default does not."""
    hits, spread = coverage(disturbance=0.05)
    assert all(h >= HONEST_MIN for h in hits["hac"].values()), hits
    assert all(h < HONEST_MIN for h in hits["white"].values()), hits
    assert all(0.7 < s < 1.4 for s in spread["hac"].values()), spread
    assert all(s < 0.7 for s in spread["white"].values()), spread


def test_differentiated_vicon_noise_makes_white_intervals_too_wide():
    """Differentiating the Vicon angle puts its noise at high frequency, away from the
    input band: the white-noise covariance overstates the spread (about 2.5 times here).
    The HAC one overstates it less (about 1.5 times: a Bartlett kernel cannot follow the
    near-zero low-frequency spectrum of differentiated noise). Both cover."""
    hits, spread = coverage(disturbance=0.0)
    assert all(h >= HONEST_MIN for c in hits for h in hits[c].values()), hits
    assert all(spread["white"][k] > 1.8 for k in TRUE), spread
    assert all(0.9 < spread["hac"][k] < 2.0 for k in TRUE), spread
    assert all(spread["hac"][k] < 0.8 * spread["white"][k] for k in TRUE), spread


def test_bartlett_lag_follows_the_memory_of_the_scores():
    rng = np.random.default_rng(0)
    white = rng.normal(size=(3000, 3))
    slow = signal.lfilter([1.0], [1.0, -0.95], white, axis=0)
    assert sysid.bartlett_lag(white) <= 8
    assert sysid.bartlett_lag(slow) > 40
    J, r = rng.normal(size=(3000, 3)), rng.normal(size=3000)
    cov, lag = sysid.hac_covariance(J, r, lag=0)
    np.testing.assert_allclose(np.diag(cov), np.diag((r @ r / 2997) * np.linalg.inv(J.T @ J)),
                               rtol=0.15)
    assert lag == 0
    with pytest.raises(logs.LogError, match="HAC lag must be in"):
        sysid.hac_covariance(J, r, lag=-1)
    # Collinear sensitivities: the data do not determine the parameters, so the variance
    # is infinite, not the zero a pseudo-inverse would give along the lost direction.
    collinear = np.column_stack([J[:, 0], 1e4 * J[:, 0], J[:, 2]])
    cov, _ = sysid.hac_covariance(collinear, r)
    assert np.all(np.isinf(cov))


def test_delay_search_finds_the_input_delay():
    rng = np.random.default_rng(7)
    u = stick(rng, 3000)
    y = sysid.simulate_tf(TRUE["b0"], (TRUE["a1"], TRUE["a0"]), u, T, delay=3)
    y = y + 0.02 * np.std(y) * rng.normal(size=len(y))
    fit = sysid.fit_oe(u, y, T, delay="auto", max_delay=6)
    assert fit.delay == 3
    assert fit.params["a0"] == pytest.approx(TRUE["a0"], rel=0.03)
    assert sysid.fit_oe(u, y, T, delay=0).fit_percent < fit.fit_percent - 1


def test_bounded_fit_reports_eq_4_1_and_flags_active_bounds():
    u, y = roll_data(4)
    free = sysid.fit_oe(u, y, T)
    inside = sysid.fit_oe(u, y, T, bounds={"wn": (5.0, 100.0), "zeta": (0.2, 3.0)})
    assert set(inside.params) == {"b0", "a1", "a0"} and inside.at_bound == ()
    for k in TRUE:
        assert inside.params[k] == pytest.approx(free.params[k], rel=1e-3)
        assert inside.stderr[k] == pytest.approx(free.stderr[k], rel=0.05)
    # eq. 4.4 has zeta = 67.08 / (2 sqrt(870.6)) = 1.14: a bound at 0.9 must be hit.
    capped = sysid.fit_oe(u, y, T, bounds={"zeta": (0.1, 0.9)})
    assert capped.at_bound == ("zeta",) and capped.damping == pytest.approx(0.9)
    first = sysid.fit_oe(u, y, T, order=1, bounds={"wn": (1.0, 10.0)})
    assert first.at_bound == ("wn",) and first.params["a0"] == pytest.approx(10.0)


@pytest.mark.parametrize("kwargs, message", [
    ({"covariance": "robust"}, "covariance must be one of"),
    ({"delay": "best"}, "delay must be a number of samples or 'auto'"),
    ({"delay": -1}, "delay must be a whole number of samples"),
    ({"delay": 1.5}, "delay must be a whole number of samples"),
    ({"delay": "auto", "max_delay": 5000},
     r"max_delay \(--max-delay\) must be a whole number in"),
    ({"bounds": {"wn": (10, 5)}}, "must satisfy 0 < low < high"),
    ({"bounds": {"omega": (1, 5)}}, "bounds may give 'wn'"),
    ({"order": 3}, "order must be 1 or 2"),
])
def test_fit_options_are_checked(kwargs, message):
    u, y = roll_data(5, n=1000)
    with pytest.raises(logs.LogError, match=message):
        sysid.fit_oe(u, y, T, **kwargs)


def test_fit_columns_fits_any_pair_with_a_held_out_segment():
    u, y = roll_data(6, n=4000)
    frame = pd.DataFrame({"t": 5.0 + np.arange(4000) * T, "cmd": u, "rate": y})
    before = frame.copy()
    fit = sysid.fit_columns(frame, "cmd", "rate", start=0.0, stop=25.0,
                            validate=(25.0, 40.0))
    pd.testing.assert_frame_equal(frame, before)
    assert len(fit.u) == 2500 and fit.t[0] == 0.0 and fit.t[-1] == pytest.approx(24.99)
    assert fit.validation is not None and len(fit.validation.y) == 1500
    assert fit.validation_fit_percent == pytest.approx(fit.fit_percent, abs=3)
    assert fit.params["a0"] == pytest.approx(TRUE["a0"], rel=0.1)
    with pytest.raises(logs.LogError, match=r"no column\(s\) \['gyro'\]"):
        sysid.fit_columns(frame, "cmd", "gyro")
    with pytest.raises(logs.LogError, match="validation segment .* has 0 samples"):
        sysid.fit_columns(frame, "cmd", "rate", validate=(50.0, 60.0))
    with pytest.raises(logs.LogError, match="start must be before stop"):
        sysid.fit_columns(frame, "cmd", "rate", start=10.0, stop=5.0)
    with pytest.raises(logs.LogError, match="validate must be"):
        sysid.fit_columns(frame, "cmd", "rate", validate=(1.0,))
    uneven = frame.assign(t=frame["t"].where(frame.index != 100, frame["t"] + 0.004))
    with pytest.raises(logs.LogError, match="column 't', row 100: .* resample"):
        sysid.fit_columns(uneven, "cmd", "rate")


def test_identify_axes_returns_a_tidy_table_of_both_orders():
    log = flight_log(n=3000)
    table, fits = sysid.identify_axes(logs.body_rate_frame(log), {"roll": ("S_phi", "w_phi")},
                                      segments={"roll": (0.0, 20.0)},
                                      validate={"roll": (20.0, 30.0)})
    assert list(table["order"]) == [1, 2] and set(fits) == {("roll", 1), ("roll", 2)}
    assert {"b0", "se_a0", "natural_frequency", "damping", "dc_gain", "fit_percent",
            "validation_fit_percent", "delay_s", "residuals_white", "lag"} <= set(table.columns)
    second, first = table.iloc[1], table.iloc[0]
    # Eq. 4.4 is second order: the first-order structure fits clearly worse (ch. 4).
    assert second["fit_percent"] > first["fit_percent"] + 3
    assert second["validation_fit_percent"] > first["validation_fit_percent"] + 3
    assert np.isnan(first["a1"]) and second["a0"] == pytest.approx(TRUE["a0"], rel=0.05)
    with pytest.raises(logs.LogError, match="not in pairs"):
        sysid.identify_axes(log, {"roll": ("S_phi", "w_phi")}, segments={"yaw": (0, 1)})


def test_identify_keeps_validation_and_covariance_choices():
    log = flight_log(n=3000)
    fit = sysid.identify(log, "roll", 0.0, 20.0, validate=(20.0, 30.0), covariance="white")
    assert fit.covariance == "white" and fit.lag == 0 and fit.validation_fit_percent > 90
    s = sysid.summary(fit, "roll")
    assert s["validation_fit_percent"] == fit.validation_fit_percent and s["samples"] == 2000


def test_cli_identify_options(tmp_path, capsys):
    from quadmodel.__main__ import main

    path = tmp_path / "flight.csv"
    flight_log(n=3000).to_csv(path, index=False)
    plot = tmp_path / "fig-8-4.png"
    assert main(["identify", str(path), "--axis", "roll", "--start", "1", "--stop", "20",
                 "--validate", "20", "30", "--order", "1", "--delay", "auto",
                 "--max-delay", "3", "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    assert "roll (stick -> body rate): H(s) =" in text and "/ (s + " in text
    assert "validation fit" in text and "intervals: hac (lag" in text and plot.exists()
    assert main(["identify", str(path), "--axis", "roll", "--json", "--delay", "0",
                 "--covariance", "white"]) == 0
    (out,) = json.loads(capsys.readouterr().out)
    assert out["axis"] == "roll" and out["order"] == 2 and out["covariance"] == "white"
    assert out["samples"] == 3000 and out["validation_fit_percent"] is None
    assert main(["identify", str(path), "--axis", "roll", "--json", "--order", "1"]) == 0
    (out,) = json.loads(capsys.readouterr().out)           # strict JSON: no NaN
    assert out["natural_frequency"] is None and set(out["params"]) == {"b0", "a0"}
    assert main(["identify", str(path), "--axis", "roll", "--zeta", "0.1", "0.9",
                 "--wn", "5", "100"]) == 0
    assert "on a bound: zeta" in capsys.readouterr().out       # eq. 4.4 has zeta = 1.14
    # The roll-only log holds no pitch stick: "all" stops there and says why.
    assert main(["identify", str(path), "--axis", "all"]) == 2
    assert "the input is constant" in capsys.readouterr().err
    assert main(["identify", str(path), "--start", "25", "--stop", "26"]) == 2
    assert "estimation segment [25.0, 26.0) s has 100 samples" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["identify", str(path), "--delay", "soon"])
    assert "--delay takes a whole number of samples or 'auto'" in capsys.readouterr().err
