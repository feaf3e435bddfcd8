"""The simulator's fast paths give the numbers of the code they replaced: disturbed and
idealised runs stored as the code before the loop, the effects integrator and the
disturbance buffers were reorganised for speed computed them (within what another machine's
rounding moves), and per-run effect values (motor lags, delays) mixed in one batch give each
run the numbers it has alone, bit for bit."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from quadmodel.control import lq
from quadmodel.control.lq_controller import LQController
from quadmodel.control.pid import PIDController
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters
from quadmodel.simulation.simulate import simulate

P = Parameters().replace(vicon_variance=VICON_PRECISION_VARIANCE)
EFFECTS = dict(dist_sigma_x=0.02, dist_sigma_y=0.02, dist_sigma_z=0.02, dist_sigma_phi=0.3,
               dist_sigma_theta=0.3, dist_sigma_psi=0.3, dist_tau_x=0.5, dist_tau_y=0.5,
               dist_tau_z=0.5, dist_tau_phi=0.2, dist_tau_theta=0.2, dist_tau_psi=0.2,
               delay_samples=3, motor_tau=0.03, drag_lin=0.05, drag_quad=0.05,
               dropout_rate=2.0)
Q = P.replace(**EFFECTS)
REFS = np.array([[1.0, -0.5, -1.0, 0.3], [-0.8, 0.7, -1.4, -2.0], [0.2, 0.9, -0.6, 3.0]])
#: Per-run plants: a common delay and lag, a shorter delay without lag, another lag and mass.
PLIST = [Q, Q.replace(motor_tau=0.0, delay_samples=1), Q.replace(motor_tau=0.05, m=Q.m * 1.1)]
#: The runs of `_runs` as the code before the speed work (commit 1f52793) computed them, on
#: the machine that froze them (OpenBLAS's SkylakeX kernels; the compiled loops themselves
#: give the same bits with numba's generic CPU target). `FROZEN` is their sha256 (first 16
#: hex digits of x, y, u, r and the dropout marks): the file holds exactly those numbers.
BEFORE = Path(__file__).resolve().parent / "data" / "simulate_1f52793.npz"
FROZEN = {"lq": "fb3161ff76f2eabe", "pid": "3dac9ec788fe14e9", "ideal": "ef0956cbd43c47d6"}
#: Another CPU or BLAS kernel rounds the LQ design (LAPACK) and the products of the step
#: differently in the last bits; the stable loops carry that along without growing it.
#: Measured over OpenBLAS's Haswell, SkylakeX and Sandybridge kernels: at most 3e-10 of a
#: signal's range (the PID runs, which use no LAPACK, are bit-identical). Allowed: 1e-7 of
#: the range, 300 times that; a change of the simulator's equations moves them by 1e-4 and
#: more (`test_the_comparison_sees_a_change_of_the_plant`).
RANGE_RTOL = 1e-7


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for n in "xyur":
        h.update(np.ascontiguousarray(arrays[n]).tobytes())
    h.update(arrays["dropout"].tobytes() if arrays.get("dropout") is not None else b"")
    return h.hexdigest()[:16]


def _arrays(result) -> dict:
    return {n: getattr(result, n) for n in ("x", "y", "u", "r", "dropout")}


def _runs(plist=PLIST) -> dict:
    """Disturbed runs of both controllers (battery on, every third sample recorded) and an
    idealised LQ run, 3 s each from `REFS`."""
    out = {name: _arrays(simulate(ctrl, REFS, 3.0, params=plist, battery=True,
                                  record_every=3))
           for name, ctrl in (("lq", LQController(P, lq.design(P))),
                              ("pid", PIDController(P)))}
    out["ideal"] = _arrays(simulate(LQController(P, lq.design(P)), REFS, 3.0, params=P))
    return out


def _before() -> dict:
    with np.load(BEFORE) as f:
        return {name: {n: f[f"{name}_{n}"] if f"{name}_{n}" in f.files else None
                       for n in ("x", "y", "u", "r", "dropout")} for name in FROZEN}


def _differences(got: dict, want: dict) -> list[str]:
    """What differs beyond `RANGE_RTOL` (dropout marks and references exactly)."""
    problems = []
    for name in FROZEN:
        for n in "xyur":
            a, b = got[name][n], want[name][n]
            scale = np.max(np.abs(b), axis=(0, 1), keepdims=True)
            worst = float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))
            if a.shape != b.shape or not worst <= (0.0 if n == "r" else RANGE_RTOL):
                problems.append(f"{name}.{n}: {worst:.3g} of its range")
        if (got[name]["dropout"] is None) != (want[name]["dropout"] is None) or (
                want[name]["dropout"] is not None
                and not np.array_equal(got[name]["dropout"], want[name]["dropout"])):
            problems.append(f"{name}.dropout differs")
    return problems


def test_the_stored_runs_are_the_frozen_numbers():
    assert {name: _digest(a) for name, a in _before().items()} == FROZEN


def test_disturbed_and_idealised_runs_give_the_numbers_of_the_code_before():
    pytest.importorskip("numba")
    assert _differences(_runs(), _before()) == []


def test_the_comparison_sees_a_change_of_the_plant():
    """A motor lag 1 % longer is a change the comparison must not let through."""
    changed = _runs([q.replace(motor_tau=q.motor_tau * 1.01) for q in PLIST])
    found = _differences(changed, _before())
    assert any(f.startswith("lq.x") for f in found) and any(f.startswith("pid.u") for f in found)


def test_mixed_per_run_lags_and_delays_equal_each_run_alone():
    """Motor lags 0.03, 0, 0.05, 0.03 s and delays 3, 1, 3, 2 samples in one batch (the
    integrator's lag factors are cached per distinct tau, the delayed commands gathered per
    run): each run equals that run simulated alone, bit for bit."""
    plist = PLIST + [Q.replace(delay_samples=2)]
    refs = np.vstack([REFS, REFS[:1]])
    runs = np.array([4, 7, 1, 9])
    ctrl = LQController(P, lq.design(P))
    whole = simulate(ctrl, refs, 2.0, params=plist, runs=runs)
    for i in range(len(plist)):
        alone = simulate(ctrl, refs[i], 2.0, params=[plist[i]], runs=runs[i:i + 1])
        for n in "xyur":
            np.testing.assert_array_equal(getattr(alone, n)[0], getattr(whole, n)[i],
                                          err_msg=f"run {i}, {n}")
        np.testing.assert_array_equal(alone.dropout[0], whole.dropout[i])
    assert np.any(whole.dropout)                    # the dropout path was exercised
