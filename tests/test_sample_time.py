"""One sample time (issue 9, section 3): ``Parameters.T`` reaches the PID (runtime and
linearised), the LQ (design and runtime), the simulator and the platform path model, and
``--set`` of a PID gain reaches the PID controller and the export.

Every check runs at ``T = 0.02`` s and is one that a piece silently keeping the default
0.01 s would fail. The PID's filter cut-off must come down with T (25 Hz is the Nyquist
frequency at 50 Hz); 10 Hz is not the default's ratio to the sampling rate, so a filter
designed at the wrong rate does not coincide with the right one.
"""

import json

import control as ct
import numpy as np
import pytest

from quadmodel import export
from quadmodel.control import lq, pid
from quadmodel.control.lq_controller import LQController
from quadmodel.model import forces, linear, nonlinear
from quadmodel.model.parameters import Parameters, parse_assignments, with_overrides
from quadmodel.simulation import platform, scenarios
from quadmodel.simulation.simulate import MixedBatch, SimulationError, simulate
from quadmodel.studies import campaign

T = 0.02
P = Parameters().replace(T=T, pid_cutoff_hz=10.0)
R = np.array([0.1, -0.2, -0.7, 0.05])          # constant reference [m, m, m, rad]
#: The PID step the `path` fixture (conftest) runs compiled, then as numpy.
COMPILED_STEP = (pid, "_pid_step_compiled")


# --- PID --------------------------------------------------------------------------------

def test_pid_integrators_advance_by_T_times_the_error(path):
    ctrl = pid.PIDController(P)
    assert ctrl.T == T
    ctrl.reset(np.zeros(6))
    for _ in range(7):
        ctrl.step(np.zeros(6), R)
    np.testing.assert_allclose(ctrl.integrators, 7 * T * R, rtol=1e-12)


def test_pid_velocity_is_the_difference_over_T(path):
    # x ramps 3 cm per sample = 1.5 m/s at T = 0.02 s; the filter has unit DC gain.
    ctrl = pid.PIDController(P)
    ctrl.reset(np.zeros(6))
    for k in range(1, 40):
        ctrl.step([0.03 * k, 0, 0, 0, 0, 0], [0.03 * k, 0, 0, 0])
    assert ctrl.last_state[6] == pytest.approx(0.03 / T, rel=1e-9)


def test_pid_filter_is_designed_at_the_sampling_rate():
    b, a = pid.pid_butterworth(P)

    def gain_db(f):
        z = np.exp(2j * np.pi * f * T)
        return 20 * np.log10(abs(np.polyval(b, z) / np.polyval(a, z)))

    assert gain_db(10.0) == pytest.approx(-3.0103, abs=1e-4)
    assert gain_db(25.0) < -150                     # both zeros at z = -1: Nyquist at 25 Hz


def test_pid_linearisation_runs_at_T_and_equals_the_runtime():
    lti, cl = pid.pid_lti(P), pid.pid_closed_loop(P)
    assert lti.dt == T and cl.dt == T
    # The difference-and-filter block is a derivative at low frequency only if it divides
    # by its own dt: |H(e^{j w T})| = w.
    w = 0.05
    H = pid.pid_velocity_filter(P)
    assert H.dt == T
    assert abs(H(np.exp(1j * w * T))) == pytest.approx(w, rel=1e-3)
    # With level attitude the runtime controller is exactly linear: same numbers as pid_lti.
    rng = np.random.default_rng(0)
    y = np.cumsum(rng.normal(0, 1e-3, (80, 6)), axis=0)
    y -= y[0]                       # engaged at rest at the origin, as pid_lti's zero state
    y[:, 3:] = 0.0
    r = np.tile(R * 0.01, (80, 1))
    ctrl = pid.PIDController(P)
    ctrl.reset(y[0])
    U = np.array([ctrl.step(yk, rk) for yk, rk in zip(y, r)])
    s_hover = forces.hover_stick(P)
    U[:, 2] = -float(forces.thrust_slope(s_hover, P)) * (U[:, 2] - s_hover)
    resp = ct.forced_response(lti, U=np.hstack([y - y[0], r]).T)
    np.testing.assert_allclose(U, resp.outputs.T, rtol=0, atol=1e-10 * np.max(np.abs(U)))


# --- LQ ---------------------------------------------------------------------------------

def test_discrete_model_is_zoh_at_T():
    cont, disc = linear.continuous(P), linear.discrete(P)
    Phi, Gamma = linear.zoh_blocks(np.asarray(cont.A), np.asarray(cont.B), T)
    assert disc.dt == T
    np.testing.assert_allclose(disc.A, Phi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(disc.B, Gamma, rtol=0, atol=1e-12)


def test_lq_gains_are_designed_on_the_model_sampled_at_T():
    cont = linear.continuous(P)
    Phi, Gamma = linear.zoh_blocks(np.asarray(cont.A), np.asarray(cont.B), T)
    Q1e, Q2, _ = lq.weights(P)
    H_e = np.asarray(cont.C)
    Ks, _, _ = ct.dlqr(Phi, Gamma, H_e.T @ Q1e @ H_e, Q2)
    d = lq.design(P)
    np.testing.assert_allclose(d.Ks, Ks, rtol=1e-8, atol=1e-10)
    assert np.max(np.abs(d.Ks - lq.design(Parameters()).Ks)) > 1.0


def test_lq_controller_integrates_with_T():
    ctrl = LQController(P)
    assert ctrl.T == T
    ctrl.reset(np.zeros(6))
    for _ in range(5):
        ctrl.step(np.zeros(6), R)
    np.testing.assert_allclose(ctrl.integrators, 5 * T * R, rtol=1e-12)


# --- simulator ---------------------------------------------------------------------------

@pytest.mark.parametrize("make", [pid.PIDController, LQController])
def test_simulation_samples_and_integrates_at_T(make):
    res = simulate(make(P), R, 1.0, params=P, noise=False, position=(0.0, 0.0, -0.7))
    np.testing.assert_allclose(np.diff(res.t), T, rtol=0, atol=1e-12)
    assert res.t.size == 51 and res.t[-1] == pytest.approx(1.0)
    # One held stick over one period of T: the plant's second state is open_loop's.
    x1 = nonlinear.open_loop(res.x[0, 0], res.u[0, :1], P, "S_col", res.substeps)[1]
    np.testing.assert_allclose(res.x[0, 1], x1, rtol=0, atol=1e-12)


def test_a_controller_at_another_sample_time_is_refused():
    for ctrl in (pid.PIDController(), LQController(),
                 MixedBatch([(pid.PIDController(P), [0]), (LQController(), [1])]),
                 campaign.StickDeadZone(pid.PIDController(), 1.0)):
        with pytest.raises(SimulationError, match=r"runs at T = 0.01 s but the plant samples "
                                                  r"at params.T = 0.02 s"):
            simulate(ctrl, R, 0.2, params=P, runs=2 if isinstance(ctrl, MixedBatch) else 1)


def test_scenario_controllers_are_built_from_the_parameters():
    made = scenarios.make_controllers(P)
    assert made["PID"]().T == T and made["LQ"]().T == T


# --- platform path -----------------------------------------------------------------------

def test_platform_path_samples_at_T():
    path = platform.random_path(4.0, seed=3, T=T)
    assert path.T == T and path.t.size == 201
    np.testing.assert_allclose(np.diff(path.t), T, rtol=0, atol=1e-12)
    ref = platform.tracking_reference(path, lam=1.0)
    assert ref.T == T
    # The default is Parameters().T, not a second literal.
    assert platform.random_path(4.0, seed=3).T == Parameters().T


def test_a_campaign_refuses_a_path_at_another_sample_time():
    with pytest.raises(scenarios.ScenarioError, match="samples at T = 0.01 s but params.T = "
                                                      "0.02 s"):
        campaign.run_campaign((8,), ("PID",), params=P,
                              path=platform.random_path(platform.DURATION_TEST8, 0))


# --- --set of a PID gain -----------------------------------------------------------------

def test_set_pid_gain_reaches_the_controller_and_the_analysis():
    p = with_overrides(parse_assignments(["pid_kp_x=0.3"]))
    # At +1 m in x of the reference, level and at rest: S_theta = Kp_theta Kp_x (pid.py's
    # sign notes).
    for params, kp_x in ((Parameters(), 0.2), (p, 0.3)):
        ctrl = scenarios.make_controllers(params)["PID"]()
        ctrl.reset([1.0, 0, -1, 0, 0, 0])
        u = ctrl.step([1.0, 0, -1, 0, 0, 0], [0, 0, -1, 0])
        assert u[1] == pytest.approx(params.pid_kp_theta * kp_x * 1.0, rel=1e-12)
    # dS_theta / dx and / dx_ref of the linearisation change by -+Kp_theta (0.3 - 0.2).
    dD = np.asarray(pid.pid_lti(p).D) - np.asarray(pid.pid_lti().D)
    assert (dD[1, 0], dD[1, 6]) == pytest.approx((p.pid_kp_theta * 0.1,
                                                  -p.pid_kp_theta * 0.1), rel=1e-9)
    assert np.count_nonzero(dD) == 2


def test_cli_export_set_pid_gain(tmp_path, run_cli):
    out = tmp_path / "model.json"
    done = run_cli("export", out, "--set", "pid_kp_x=0.3", "--set", "T=0.02",
                   "--set", "pid_cutoff_hz=10")
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert (doc["params"]["pid_kp_x"], doc["T"]) == (0.3, 0.02)
    assert doc == json.loads(json.dumps(export.model_document(P.replace(pid_kp_x=0.3))))


@pytest.mark.parametrize("item, message", [
    ("pid_kd_x=0.1", "pid_kd_x cannot be set"),
    ("pid_kp_x=fast", "'pid_kp_x': 'fast' is not a number"),
    ("T=0.02", "'pid_cutoff_hz' (25 Hz) must be below the Nyquist frequency"),
])
def test_cli_rejects_a_bad_pid_setting_by_name(tmp_path, item, message, run_cli):
    done = run_cli("export", tmp_path / "m.json", "--set", item)
    assert done.returncode != 0
    assert message in done.stderr
    assert not (tmp_path / "m.json").exists()
