import dataclasses

import control as ct
import numpy as np
import pytest

from quadmodel import published
from quadmodel.control import closedloop as cl
from quadmodel.control import loop_metrics as lm
from quadmodel.model import linear
from quadmodel.control import lq

REF_ROWS = [linear.OUTPUT_NAMES.index(o) for o in cl.REFERENCED]


@pytest.fixture(scope="module")
def robustness(p, design):
    return {integ: cl.Loop(p, design, integ).robustness_table() for integ in cl.INTEGRATORS}


def scan_margins(f, dt, points=1_000_000):
    """Independent margins: `f` on a dense grid of the unit circle (linear in log w), every
    crossing located by linear interpolation between grid points. Returns the smallest-
    magnitude phase margin [deg] and every gain margin [dB]."""
    w = np.geomspace(1e-3, 0.999999 * np.pi / dt, points)
    H = np.concatenate([f(chunk) for chunk in np.array_split(w, max(1, points // 50_000))])
    logmag = np.log(np.abs(H))
    pms = []
    for k in np.flatnonzero(np.diff(np.sign(logmag)) != 0):
        t = logmag[k] / (logmag[k] - logmag[k + 1])
        ph = np.angle(H[k]) + t * np.angle(H[k + 1] / H[k])
        pm = (np.degrees(ph) + 180.0) % 360.0
        pms.append(pm - 360.0 if pm > 180 else pm)
    gms = []
    for k in np.flatnonzero(np.diff(np.sign(H.imag)) != 0):
        t = H.imag[k] / (H.imag[k] - H.imag[k + 1])
        re = H.real[k] + t * (H.real[k + 1] - H.real[k])
        if re < 0:
            gms.append(-20 * np.log10(-re))
    return min(pms, key=abs) if pms else np.inf, gms


def batched(sys):
    """Frequency response by plain batched solves (no Schur form, no refinement)."""
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))

    def f(w):
        z = np.exp(1j * w * sys.dt)
        X = np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A,
                            np.broadcast_to(B, (z.size,) + B.shape))
        return (C @ X)[:, 0, 0] + D[0, 0]
    return f


# --- structure ---------------------------------------------------------------------------------

def test_closed_loop_signals_and_sample_time(p, design):
    sys = cl.Loop(p, design).closed_loop()
    assert sys.dt == p.T
    assert list(sys.input_labels) == list(cl.REFERENCE_NAMES)
    assert list(sys.output_labels) == list(linear.OUTPUT_NAMES) + list(linear.INPUT_NAMES)
    assert sys.nstates == 15 + 15 + 4
    assert cl.Loop(p, design, integral="outputs").closed_loop().nstates == 36
    assert cl.Loop(p, design).closed_loop(observer=False).nstates == 19
    d = cl.Loop(p, design).closed_loop(disturbance=True)
    assert list(d.input_labels)[4:] == [f"d_{u}" for u in linear.INPUT_NAMES]


def test_closed_loop_matrices_are_eq_13_11(p, design):
    loop = cl.Loop(p, design, "printed", integral="outputs")
    b, sys = loop.blocks, loop.closed_loop()
    G, H, Z = b.Gamma, b.H, np.zeros
    A = np.block([[b.Phi, -G @ design.Ks, -G @ design.Ki],
                  [design.L @ H, b.Phi - design.L @ H - G @ design.Ks, -G @ design.Ki],
                  [-H, Z((6, 15)), Z((6, 6))]])
    B = np.vstack([-G @ design.Kr, -G @ design.Kr, lq.H_R])
    np.testing.assert_allclose(sys.A, A, atol=1e-12)
    np.testing.assert_allclose(sys.B, B, atol=1e-12)
    # u = -Ks x_hat - Kr r - Ki x_i (eq. 11.70, eq. 13.6)
    np.testing.assert_allclose(sys.D[6:], -design.Kr, atol=1e-12)


def test_intended_loop_is_stable_and_the_literal_euler_gain_is_not(p, design):
    assert np.max(np.abs(cl.Loop(p, design, "intended").closed_loop().poles())) < 1
    assert np.max(np.abs(cl.Loop(p, design, "printed").closed_loop().poles())) < 1
    literal = cl.Loop(p, design, "intended", euler_gain=1.0)
    assert np.max(np.abs(literal.closed_loop().poles())) > 1.01


def test_integral_action_gives_unit_dc_gain_and_rejects_input_disturbances(p, design):
    sys = cl.Loop(p, design, "intended").closed_loop(disturbance=True)
    G = ct.dcgain(sys)
    np.testing.assert_allclose(G[REF_ROWS, :4], np.eye(4), atol=1e-8)
    np.testing.assert_allclose(G[:6, 4:], 0, atol=1e-8)


def test_printed_integrator_is_a_delay_not_an_integrator(p, design):
    intended = cl.Loop(p, design, "intended").closed_loop(disturbance=True)
    printed = cl.Loop(p, design, "printed").closed_loop(disturbance=True)
    # Four integrator poles just inside z = 1 in the intended loop, none in the printed one.
    assert np.sum(np.abs(intended.poles() - 1) < 1e-2) == 4
    assert np.sum(np.abs(printed.poles() - 1) < 1e-2) == 0
    # Kr alone already tracks a constant reference on the exact model: both have unit DC gain
    # from r, but a constant thrust error (1 N on F_z) leaves a steady z error without the
    # integrator (eq. 13.3) and none with it.
    G = ct.dcgain(printed)
    np.testing.assert_allclose(G[REF_ROWS, :4], np.eye(4), atol=1e-8)
    fz = 4 + linear.INPUT_NAMES.index("F_z")
    assert abs(G[linear.OUTPUT_NAMES.index("z"), fz]) > 0.1
    assert abs(ct.dcgain(intended)[linear.OUTPUT_NAMES.index("z"), fz]) < 1e-8


def test_reference_responses_do_not_depend_on_observer_or_dead_integrators(p, design):
    w = np.geomspace(1e-3, 300, 300)
    loop = cl.Loop(p, design, "intended")
    base = loop.closed_loop()
    for other in (loop.closed_loop(observer=False),
                  cl.Loop(p, design, "intended", integral="outputs").closed_loop()):
        for o in list(REF_ROWS) + [6, 7, 8, 9]:
            for i in range(4):
                a = linear.frequency_response(base[o, i], w)
                b = linear.frequency_response(other[o, i], w)
                np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def test_dead_phi_theta_integrators_sit_at_z_equal_1(p, design):
    poles = cl.Loop(p, design, "intended", integral="outputs").closed_loop().poles()
    assert np.sum(np.abs(poles - 1) < 1e-12) == 2


def test_tracking_channels_are_minimal_and_equal_the_full_loop(p, design):
    w = np.geomspace(1e-3, 300, 400)
    for integ in cl.INTEGRATORS:
        loop = cl.Loop(p, design, integ)
        full = loop.closed_loop()
        for k, (axis, order) in enumerate(zip(cl.REFERENCED, (6, 6, 3, 4))):
            t = loop.tracking(axis)
            assert t.nstates == order
            ref = linear.frequency_response(full[REF_ROWS[k], k], w)
            np.testing.assert_allclose(linear.frequency_response(t, w), ref, rtol=1e-7)


def test_separation_structure(p, design):
    for integ in cl.INTEGRATORS:
        s = cl.Loop(p, design, integ).separation()
        assert len(s.closed_loop) == len(s.regulator) + len(s.observer) == 34
        assert s.max_error < 1e-6
        np.testing.assert_allclose(np.sort(s.observer.real), design.observer_poles, atol=1e-6)


# --- margins ------------------------------------------------------------------------------------

@pytest.mark.slow
def test_margins_agree_with_an_independent_dense_scan(p, design):
    loop = cl.Loop(p, design, "printed")
    T = loop.tracking("x")                                # the loop eq. 13.13/13.16 is
    m = loop.margins("x", "closed-loop")
    pm, gms = scan_margins(batched(T), p.T)
    assert abs(m.phase_margin - pm) < 1e-3
    assert min(abs(lm.db(m.gain_margin) - g) for g in gms) < 1e-3


@pytest.mark.slow
def test_loop_at_input_margins_agree_with_a_dense_scan(p, design):
    L = cl.Loop(p, design, "intended").loop_at_input("S_theta")
    m = linear.margins(L, points=cl.LOOP_POINTS)
    pm, gms = scan_margins(batched(L), p.T, points=50_000)
    assert abs(m.phase_margin - pm) < 1e-3
    # conditionally stable: one crossover where the gain may fall, one where it may rise
    assert len(gms) == 2
    assert abs(lm.db(m.lower_gain_margin) - min(gms)) < 1e-3
    assert abs(lm.db(m.gain_margin) - max(gms)) < 1e-3


def test_closing_the_broken_loops_gives_the_closed_loop_poles(p, design):
    loop = cl.Loop(p, design, "intended")
    target = np.sort_complex(loop.closed_loop().poles())
    for L in (loop.loop_at_input("S_phi"), loop.loop_at_output("y")):
        closed = np.linalg.eigvals(L.A - L.B @ L.C)      # unity negative feedback
        np.testing.assert_allclose(np.sort_complex(closed), target, atol=1e-6)


def test_loop_at_a_time_margins_are_finite_and_positive(robustness):
    df = robustness["intended"]
    assert list(df["loop"]) == list(linear.INPUT_NAMES)
    assert np.all((df["pm_deg"] > 30) & (df["pm_deg"] < 180))
    assert np.all(np.isfinite(df["gm_db"]) & (df["gm_db"] > 6))
    assert np.all(df["gm_low_db"] < -6)
    assert np.all(df["disk_alpha"] > 0.5)


def test_z_loop_is_the_same_broken_at_input_or_output(p, design):
    loop = cl.Loop(p, design, "intended")
    a, b = loop.loop_at_input("F_z"), loop.loop_at_output("z")
    w = np.geomspace(1e-2, 300, 200)
    np.testing.assert_allclose(linear.frequency_response(a, w), linear.frequency_response(b, w),
                               rtol=1e-7)


def test_printed_integrator_and_closed_loop_tf_reproduce_eq_13_13_to_13_17(p, design):
    df = cl.margin_table(p, design, definitions=("closed-loop",)).set_index(
        ["integrator", "axis"])
    for axis in ("x", "y"):
        assert df.loc[("printed", axis), "reproduced"]
        assert not df.loc[("intended", axis), "reproduced"]
    # z (eq. 13.15, 13.18) deviates with the default model, and is met with the printed
    # inflow coefficient of Appendix A.3.
    assert not df.loc[("printed", "z"), "reproduced"]
    q = p.replace(If=published.value("A.3-If"))
    assert cl.margin_table(q, definitions=("closed-loop",), axes=("z",),
                           integrators=("printed",))["reproduced"].all()


# --- disk margins, sensitivity, bandwidth -------------------------------------------------------

def test_disk_margin_of_a_gain_and_delay_has_the_closed_form():
    k = 0.5
    L = ct.ss([[0.0]], [[1.0]], [[k]], 0, 0.01)           # k / z
    dm = lm.disk_margin(L)
    assert dm.alpha == pytest.approx(2 * (1 - k) / (1 + k), rel=1e-9)
    # worst case at the phase crossover: the disk gain margin equals the classical 1/k
    assert dm.gain_margin_db == pytest.approx(20 * np.log10(1 / k), rel=1e-9)
    assert dm.phase_margin == pytest.approx(np.degrees(2 * np.arctan(dm.alpha / 2)))


def test_disk_margin_is_within_the_classical_margins(robustness):
    for df in robustness.values():
        assert np.all(df["gm_db"] >= df["disk_gm_db"] - 1e-9)
        assert np.all(df["gm_low_db"] <= -df["disk_gm_db"] + 1e-9)
        assert np.all(df["pm_deg"] >= df["disk_pm_deg"] - 1e-9)
        # max |S - 1/2| >= max |S| - 1/2: the |S| peak bounds the disk margin from above
        ms = 10 ** (df["s_peak_db"] / 20)
        assert np.all(df["disk_alpha"] <= 1 / (ms - 0.5) + 1e-9)


def test_disk_margin_agrees_with_python_control(p, design):
    L = cl.Loop(p, design, "intended").loop_at_input("S_phi")
    w = lm.default_omega(p.T, 800)
    alpha_ct = ct.disk_margins(L, w, skew=0.0)[0]
    ours = lm.disk_margin(L, w)
    assert ours.alpha <= alpha_ct + 1e-9                  # refined: never above the grid value
    assert ours.alpha == pytest.approx(alpha_ct, rel=1e-3)
    mimo = cl.Loop(p, design, "intended").mimo_input_disk_margin()
    assert mimo.alpha <= ours.alpha * 1.01


def test_bandwidth_of_a_first_order_lag():
    a, dt = 0.9, 0.01
    G = ct.ss([[a]], [[1.0]], [[1 - a]], 0, dt)           # (1 - a) / (z - a)
    level = 10 ** (-3 / 10)                               # |G|^2 at -3 dB (MATLAB's definition)
    theta = np.arccos((1 + a * a - (1 - a) ** 2 / level) / (2 * a))
    assert lm.bandwidth(G) == pytest.approx(theta / dt, rel=1e-9)


def test_cutoff_and_phase_lag_at_pi_over_4(p, design):
    df = cl.Loop(p, design, "intended").tracking_table().set_index("axis")
    np.testing.assert_allclose(df["dc_gain"], 1.0, atol=1e-8)
    assert 1.5 < df.loc["x", "bandwidth"] < 3.0 and 1.5 < df.loc["y", "bandwidth"] < 3.0
    flown = published.flight_lags("LQ")
    for axis in ("x", "y"):
        assert abs(df.loc[axis, "lag_pi_4"] - flown[axis]) < 5
    assert 5 < df.loc["z", "lag_pi_4"] < flown["z"]
    assert df["lag_flight_lq"].drop("psi").to_dict() == flown
    assert df["lag_flight_pid"].drop("psi").to_dict() == published.flight_lags("PID")
    assert df[["lag_flight_lq", "lag_flight_pid"]].loc["psi"].isna().all()


# --- zeros --------------------------------------------------------------------------------------

def test_four_zeros_outside_the_unit_circle_are_the_plant_sampling_zeros(p, design):
    disc = linear.discrete(p)
    for integ in cl.INTEGRATORS:
        outside = []
        for axis in ("x", "y", "z"):
            z = cl.Loop(p, design, integ).channel_zeros(axis)
            out = np.sort(z[np.abs(z) > 1].real)
            plant = linear.subsystem(disc, cl.AXIS_INPUT[axis], axis).zeros()
            np.testing.assert_allclose(out, np.sort(plant[np.abs(plant) > 1].real), rtol=1e-6)
            outside.extend(out)
        assert len(outside) == 4
        assert max(abs(np.asarray(outside))) < 30            # nothing near -135000
    df = cl.zeros_table(p, design).set_index(["integrator", "system"])
    assert df.loc[("intended", "SISO x, y, z"), "outside_unit_circle"] == 4
    assert df.loc[("printed", "SISO x, y, z, psi"), "positive_real_part"] == 0


# --- arguments ----------------------------------------------------------------------------------

def test_bad_arguments_raise_clear_errors(p, design):
    # The loop's own arguments are checked when it is built ...
    with pytest.raises(cl.ClosedLoopError, match="integrator"):
        cl.Loop(p, design, "euler")
    with pytest.raises(cl.ClosedLoopError, match="integral"):
        cl.Loop(p, design, integral="six")
    for bad in (0.0, -0.01, np.nan, np.inf):
        with pytest.raises(cl.ClosedLoopError, match="euler_gain"):
            cl.Loop(p, design, euler_gain=bad)
    with pytest.raises(cl.ClosedLoopError, match="design.Ks"):
        cl.Loop(p, dataclasses.replace(design, Ks=design.Ks[:, :14]))
    with pytest.raises(cl.ClosedLoopError, match="non-finite"):
        cl.Loop(p, dataclasses.replace(design, L=design.L * np.nan))
    with pytest.raises(cl.ClosedLoopError, match="Parameters"):
        cl.Loop({"m": 0.4})
    # ... the methods' arguments when they are called.
    loop = cl.Loop(p, design)
    with pytest.raises(cl.ClosedLoopError, match="axis"):
        loop.tracking(axis="phi")
    with pytest.raises(cl.ClosedLoopError, match="definition"):
        loop.loop(definition="open-loop")
    with pytest.raises(cl.ClosedLoopError, match="channel"):
        loop.loop_at_input(channel="S_col")
    with pytest.raises(cl.ClosedLoopError, match="channel"):
        loop.loop_at_output(channel="v1")
    with pytest.raises(cl.ClosedLoopError, match="where"):
        loop.robustness_table(where="inside")
    with pytest.raises(cl.ClosedLoopError, match="outputs"):
        loop.mimo_zeros(outputs=("x", "y"))
    with pytest.raises(lm.LoopMetricsError, match="SISO"):
        lm.disk_margin(loop.input_loop_matrix())
    with pytest.raises(lm.LoopMetricsError, match="SISO"):
        lm.bandwidth(loop.closed_loop())


def test_loop_defaults_and_immutability(p, design):
    """Loop() is the default plant with its own LQ design; the loop is frozen and leaves
    the design it was given alone."""
    default = cl.Loop()
    assert default.p == p and default.integrator == "intended"
    np.testing.assert_array_equal(default.design.Ks, design.Ks)
    np.testing.assert_array_equal(default.blocks.Ks, design.Ks)
    assert cl.Loop(p).design is not design                   # designed afresh for p
    given = cl.Loop(p, design, "printed")
    assert given.design is design and given.blocks.a == 0.0 and given.blocks.g == 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        given.integrator = "intended"
    heavy = cl.Loop(p.replace(m=0.45))                       # a different plant, redesigned
    assert not np.allclose(heavy.blocks.Ks, design.Ks)
