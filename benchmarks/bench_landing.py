"""Wall time of the landing Monte Carlo of ch. 16 (`quadmodel.studies.landing_campaign`):
1,000 seeded landings at 0.3 m/s (`run_landings`, chunks of `CHUNK` runs) here, then the
same on a dask ``LocalCluster`` of two workers, once with worker processes
(``processes=True``, one thread each) and once with two worker threads in this process
(``processes=False``), each timed against the local path measured in the same run; then the
five-speed `sweep` here and on the process cluster. The dask tables must equal the local
ones (checked and printed).

    python benchmarks/bench_landing.py [--runs 1000] [--sweep-runs 1000] [--repeat 1]

The local path splits the compiled RK4 and LQ step of a chunk over
`quadmodel.model.threads.threads()` threads; a dask task runs on one thread of its worker
(`threads.split_rows`), so the speed-up measures the executor against that. Each cluster is
started, and every worker has flown one short landing at each speed (kernels loaded,
platform filters cached), before the clock runs; the start-up is printed on its own. With
``--repeat N`` each timing is the minimum of N (the machine is shared). Times are printed,
never asserted.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time

import pandas as pd

from quadmodel.model import threads
from quadmodel.studies import landing_campaign as lc


def _warm() -> None:
    """One short landing at every sweep speed: what a worker loads or caches once."""
    for v in lc.SPEEDS:
        lc.fly_landings(lc.LandingSetup(speed=v, duration=0.5), [0], 0)


def _sources() -> str:
    """Digest of the quadmodel modules this process has loaded, as their files read now:
    worker processes import the package afresh, so an edit of the tree during the run
    would make them fly other code than this process."""
    h = hashlib.sha256()
    for name, mod in sorted(sys.modules.items()):
        path = getattr(mod, "__file__", None)
        if name.startswith("quadmodel") and path:
            with open(path, "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()


def _best(fn, repeat: int):
    """(minimum wall time [s] over `repeat` calls, the last result)."""
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - start)
    return min(walls), out


def main() -> None:
    from dask.distributed import Client, LocalCluster

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="landings at 0.3 m/s")
    ap.add_argument("--sweep-runs", type=int, default=1000, help="landings per sweep speed")
    ap.add_argument("--repeat", type=int, default=1, help="timings are the min of this many")
    args = ap.parse_args()
    setup = lc.LandingSetup(speed=0.3)
    n = args.runs
    _warm()
    here = _sources()
    local_wall, local = _best(lambda: lc.run_landings(setup, n, 0), args.repeat)
    print(f"local: {n} landings at 0.3 m/s in {local_wall:.1f} s, {n / local_wall:.1f} "
          f"landings/s ({threads.threads()} threads per chunk, chunks of {lc.CHUNK})")

    walls, same = {}, {}
    for mode, processes in (("processes", True), ("threads", False)):
        start = time.perf_counter()
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                               dashboard_address=None)
        client = Client(cluster)
        client.run(_warm)
        startup = time.perf_counter() - start
        if set(client.run(_sources).values()) != {here}:
            print(f"note: the quadmodel sources changed during the run: the {mode} workers "
                  f"fly other code, so 'identical' below is not a test of the executor")
        try:
            walls[mode], remote = _best(lambda: lc.run_landings(setup, n, 0, executor=client),
                                        args.repeat)
            same[mode] = remote.table.equals(local.table)
            if mode == "processes":
                sweep_local, sl = _best(lambda: lc.sweep(runs=args.sweep_runs, seed=0),
                                        args.repeat)
                sweep_dask, sd = _best(lambda: lc.sweep(runs=args.sweep_runs, seed=0,
                                                        executor=client), args.repeat)
                sweep_same = sd.equals(sl)
        finally:
            client.close()
            cluster.close()
        print(f"dask LocalCluster, 2 worker {mode} (1 thread each; start-up and warm-up "
              f"{startup:.1f} s, not timed): {walls[mode]:.1f} s, {n / walls[mode]:.1f} "
              f"landings/s, {local_wall / walls[mode]:.2f} x the local path; identical to "
              f"local: {same[mode]}")
    speeds = ", ".join(f"{v:g}" for v in lc.SPEEDS)
    print(f"sweep over {speeds} m/s x {args.sweep_runs} runs: local {sweep_local:.1f} s, "
          f"dask 2 processes {sweep_dask:.1f} s ({sweep_local / sweep_dask:.2f} x); "
          f"identical: {sweep_same}")
    best = max(walls, key=lambda m: local_wall / walls[m])
    with pd.option_context("display.width", 160):
        print(sl.to_string(index=False))
    print(f"{n} landings at 0.3 m/s: local {local_wall:.1f} s ({n / local_wall:.1f}/s); dask "
          f"2 processes {local_wall / walls['processes']:.2f} x, 2 threads "
          f"{local_wall / walls['threads']:.2f} x (faster: {best}); sweep of "
          f"{len(lc.SPEEDS)} speeds x {args.sweep_runs}: local {sweep_local:.1f} s, dask "
          f"processes {sweep_dask:.1f} s; identical to local: "
          f"{all(same.values()) and sweep_same}")


if __name__ == "__main__":
    main()
