"""Cost of the plant additions (quadmodel.simulation.disturbances): the same batch of LQ runs
(1000 x 60 s, random steps from hover, Vicon noise at ch. 1.3's precision as the campaigns
use it, RK4 substeps 10) on the idealised
plant and with every effect on (coloured disturbances on all six channels, a 3-sample delay,
the motor lag, linear and quadratic drag, Vicon dropouts), in this process, timed in the same
run; prints the disturbed/idealised ratio. The local path splits each sample's compiled
RK4 and LQ step over `quadmodel.model.threads.threads()` threads; the disturbed batch is
flown once more on one thread (``threads.THREADS = 1``, as ``QUADMODEL_THREADS=1``) and
as two chunks on a two-thread ``concurrent.futures`` executor (the compiled loops release
the GIL). The numbers of both must be the local path's (checked).

    python benchmarks/bench_disturbances.py [--seconds 60] [--runs 1000]

The effect sizes are illustrative (the calibration on Table 14.1 sets them); the cost does
not depend on them. Times are printed, never asserted.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from quadmodel.control import lq
from quadmodel.control.lq_controller import LQController
from quadmodel.model import threads
from quadmodel.model.parameters import VICON_PRECISION_VARIANCE, Parameters
from quadmodel.simulation.simulate import simulate

EVERY_EFFECT = dict(dist_sigma_x=0.02, dist_sigma_y=0.02, dist_sigma_z=0.02,
                    dist_sigma_phi=0.3, dist_sigma_theta=0.3, dist_sigma_psi=0.3,
                    dist_tau_x=0.5, dist_tau_y=0.5, dist_tau_z=0.5, dist_tau_phi=0.2,
                    dist_tau_theta=0.2, dist_tau_psi=0.2, delay_samples=3, motor_tau=0.03,
                    drag_lin=0.05, drag_quad=0.05, dropout_rate=0.1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=1000)
    args = ap.parse_args()
    # ch. 5.2's variance (the default) drives LQ runs into saturation and off (see
    # VICON_PRECISION_VARIANCE); the campaigns fly with the ch. 1.3 precision.
    p = Parameters().replace(vicon_variance=VICON_PRECISION_VARIANCE)
    disturbed = p.replace(**EVERY_EFFECT)
    ctrl = LQController(p, lq.design(p))
    B = args.runs
    rng = np.random.default_rng(0)
    refs = np.column_stack([rng.uniform(-1, 1, (B, 2)), rng.uniform(-1.5, -0.5, B),
                            np.zeros(B)])
    kw = dict(record_every=100, substeps=10)
    for q in (p, disturbed):
        simulate(ctrl, refs[:2], 0.1, params=q, **kw)        # compile / load the kernels

    walls, results = {}, {}
    for name, q in (("idealised", p), ("every effect on", disturbed)):
        start = time.perf_counter()
        r = results[name] = simulate(ctrl, refs, args.seconds, params=q, **kw)
        walls[name] = time.perf_counter() - start
        err = np.linalg.norm(r.x[:, -1, :3] - refs[:, :3], axis=1)
        print(f"{name}: {B} x {args.seconds:g} s in {walls[name]:.1f} s wall, "
              f"{B * args.seconds / walls[name]:,.0f} sim-s/s; final |r| median "
              f"{np.median(err) * 1e3:.2f} mm")
    threads.THREADS = 1
    start = time.perf_counter()
    serial = simulate(ctrl, refs, args.seconds, params=disturbed, **kw)
    wall_one = time.perf_counter() - start
    threads.THREADS = None
    same_one = all(np.array_equal(getattr(serial, n), getattr(results["every effect on"], n))
                   for n in "xyur")
    print(f"every effect on, one thread (QUADMODEL_THREADS=1): {wall_one:.1f} s wall; "
          f"identical to local: {same_one}")
    with ThreadPoolExecutor(2) as pool:
        start = time.perf_counter()
        threaded = simulate(ctrl, refs, args.seconds, params=disturbed, executor=pool, **kw)
        wall_threads = time.perf_counter() - start
    same = all(np.array_equal(getattr(threaded, n), getattr(results["every effect on"], n))
               for n in "xyur")
    print(f"every effect on, 2 threads (executor=ThreadPoolExecutor(2)): {wall_threads:.1f} s "
          f"wall; identical to local: {same}")
    ratio = walls["every effect on"] / walls["idealised"]
    print(f"disturbed plant {B} LQ runs x {args.seconds:g} s: {walls['every effect on']:.1f} s "
          f"local on {threads.threads()} threads, {ratio:.2f} x the idealised plant "
          f"({walls['idealised']:.1f} s) in the same run; {wall_one / walls['every effect on']:.2f}"
          f" x faster than one thread ({wall_one:.1f} s); {wall_threads:.1f} s on a 2-thread "
          f"executor (identical: {same and same_one})")


if __name__ == "__main__":
    main()
