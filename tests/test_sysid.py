import numpy as np
import pandas as pd
import pytest
from scipy import signal

from quadmodel import sysid

T = 0.01
TRUE = {"b0": 14.56, "a1": 67.08, "a0": 870.6}   # eq. 4.4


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
    rates = sysid.body_rates(log)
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
    mask = sysid.find_dropouts(broken)
    assert set(np.flatnonzero(mask)) == {100, 101, 350}
    repaired = sysid.repair_dropouts(broken)
    np.testing.assert_allclose(repaired["phi"], log["phi"], atol=2e-3)
    assert (broken.loc[100, "phi"] == 0.0)            # input untouched
    spikes = sysid.body_rates(broken)["w_phi"].abs().max()
    clean = sysid.body_rates(repaired)["w_phi"].abs().max()
    assert spikes > 5 * clean


def test_level_hover_is_not_a_dropout():
    log = make_log(300)
    log.loc[:, ["phi", "theta", "psi"]] = 0.0
    assert not sysid.find_dropouts(log).any()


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
])
def test_malformed_logs_are_rejected_with_the_fix(change, message):
    with pytest.raises(sysid.LogError, match=message):
        sysid.validate_log(change(make_log()))


def test_validation_does_not_modify_the_input_and_loads_csv(tmp_path):
    log = make_log()
    before = log.copy()
    sysid.validate_log(log)
    pd.testing.assert_frame_equal(log, before)
    path = tmp_path / "flight.csv"
    log.to_csv(path, index=False)
    pd.testing.assert_frame_equal(sysid.load_log(path), sysid.validate_log(log))
    (tmp_path / "flight.txt").write_text("t,x\n")
    with pytest.raises(sysid.LogError, match="unknown log format"):
        sysid.load_log(tmp_path / "flight.txt")
    with pytest.raises(sysid.LogError, match="no log at"):
        sysid.load_log(tmp_path / "missing.csv")


def test_fit_rejects_unusable_data():
    with pytest.raises(sysid.LogError, match="constant"):
        sysid.fit_oe(np.ones(1000), np.zeros(1000), T)
    with pytest.raises(sysid.LogError, match="equal length"):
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
    with pytest.raises(sysid.LogError, match="segment"):
        sysid.identify(log, "roll", start=10.0, stop=11.0)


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
