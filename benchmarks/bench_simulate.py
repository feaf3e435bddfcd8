"""Throughput of `quadmodel.simulate.simulate` with the LQ controller: batches of 100 and
1000 runs of 60 s (noise on, RK4 substeps 10), in simulated seconds per wall-clock second.

    python benchmarks/bench_simulate.py [--seconds 60] [--batches 100 1000]

Prints one summary line; times are not asserted anywhere.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from quadmodel import lq
from quadmodel.controllers import LQController
from quadmodel.parameters import Parameters
from quadmodel.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--batches", type=int, nargs="+", default=[100, 1000])
    args = ap.parse_args()
    p = Parameters()
    ctrl = LQController(p, lq.design(p))
    parts = []
    for B in args.batches:
        rng = np.random.default_rng(0)
        refs = np.column_stack([rng.uniform(-1, 1, (B, 2)), rng.uniform(-1.5, -0.5, B),
                                np.zeros(B)])
        start = time.perf_counter()
        simulate(ctrl, refs, args.seconds, params=p, record_every=100)
        wall = time.perf_counter() - start
        parts.append(f"B={B}: {B * args.seconds / wall:,.0f} sim-s/s ({wall:.1f} s wall)")
    print(f"simulate LQ, {args.seconds:g}-s runs, substeps 10: " + "; ".join(parts))


if __name__ == "__main__":
    main()
