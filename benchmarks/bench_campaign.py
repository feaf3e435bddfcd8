"""Wall time of the simulated ch. 14 campaign (Tests 1-8 of Appendix A.4, PID and LQ), once
serially (one `simulate` call per duration, PID and LQ runs together) and once on a pool of
two processes (one call per duration and controller).

    python benchmarks/bench_campaign.py [--workers 2]

Prints one summary line; times are not asserted anywhere.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

from quadmodel.control import lq
from quadmodel.studies import campaign
from quadmodel.model.parameters import Parameters


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    p = Parameters()
    design = lq.design(p)
    flown = None
    parts = []
    for label, make in (("serial", lambda: None),
                        (f"{args.workers} processes",
                         lambda: ProcessPoolExecutor(max_workers=args.workers))):
        pool = make()
        start = time.perf_counter()
        camp = campaign.run_campaign(params=p, design=design, executor=pool)
        wall = time.perf_counter() - start
        if pool is not None:
            pool.shutdown()
        flown = sum(r.t[-1] for r in camp.runs.values())
        parts.append(f"{label} {wall:.1f} s")
    print(f"ch. 14 campaign ({len(camp.runs)} flights, {flown:.0f} s flown): "
          + "; ".join(parts))


if __name__ == "__main__":
    main()
