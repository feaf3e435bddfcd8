"""Command line: ``python -m quadmodel {scorecard,export,identify,land,report} ...``."""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import sys
import time

from quadmodel import files
from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import parse_assignments, with_overrides

__all__ = ["EPILOG", "pd_options", "build_parser", "one_line", "main"]

EPILOG = """exit codes (every command): 0 ok, 1 a check failed (scorecard --check),
2 a usage or input error (one line on stderr: error: <input>: <what is wrong>; <fix>).
--debug shows the traceback instead of the one line."""


def _parameters(args: argparse.Namespace):
    return with_overrides(parse_assignments(args.set or []))


def _cmd_scorecard(args: argparse.Namespace) -> int:
    """Exit 0, or with ``--check`` 1 when a verdict differs from its ``expected``; bad
    input (a malformed table, a bad --set) exits 2 through `main`."""
    from quadmodel import scorecard

    if args.flight:
        if args.published:
            raise scorecard.ScorecardError("--published does not apply to --flight (the "
                                           "flight values are data/flight_tables.csv)")
        table = scorecard.flight_comparison(_parameters(args))
        if args.json:
            print(files.dumps_json(table.to_dict(orient="records")))
        else:
            with pd_options():
                print(table.drop(columns=["source"]).to_string(index=False))
        return 0
    rows = scorecard.scorecard(_parameters(args), args.published)
    if args.check:
        wrong = scorecard.check(rows)
        print(scorecard.to_json(wrong) if args.json else scorecard.check_text(rows))
        return 1 if wrong else 0
    print(scorecard.to_json(rows) if args.json else scorecard.to_text(rows))
    return 0


def pd_options():
    import pandas as pd

    return pd.option_context("display.precision", 3, "display.width", 160)


def _cmd_export(args: argparse.Namespace) -> int:
    from quadmodel import export

    files.check_output(args.file, "export file")  # before computing: a typo fails at once
    document = export.model_document(_parameters(args))
    files.write_json(args.file, document)
    print(f"wrote {args.file}")
    return 0


def _delay(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--delay takes a whole number of samples or "
                                         f"'auto', got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--delay must be >= 0 samples, got {value}")
    return value


def _session(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"--session takes a session number 1, 2, ... (the "
                                         f"first flight in the file is 1), got {text!r}")
    return value


#: A delay search of more candidates than this says how far it is on stderr.
QUIET_SEARCH = 20


def _search_progress(label: str):
    """``progress(done, total)`` of `sysid.fit_oe`'s delay search: a line on stderr at every
    tenth of a search longer than `QUIET_SEARCH` candidates (each takes ~0.1-0.5 s)."""
    start = time.monotonic()

    def report(done: int, total: int) -> None:
        if total > QUIET_SEARCH and done * 10 // total > (done - 1) * 10 // total:
            print(f"{label}: delay search {done}/{total} candidates "
                  f"({time.monotonic() - start:.0f} s)", file=sys.stderr, flush=True)
    return report


def _cmd_identify(args: argparse.Namespace) -> int:
    from quadmodel.identification import blackbox, logs, sysid

    if args.plot:
        files.check_figure_path(args.plot)  # before the fit: a bad name fails at once
    warnings: list[str] = []
    if blackbox.is_blackbox(args.log):
        bbl = blackbox.read_blackbox(args.log, session=args.session)
        frame, pairs, warnings = bbl.frame, blackbox.PAIRS, list(bbl.warnings)
        what = "rate command -> gyro rate"
    else:
        if args.session is not None:
            raise logs.LogError(f"--session applies to Betaflight .bbl/.bfl files only, not "
                                f"to {args.log}")
        log = logs.load_log(args.log)           # its messages start with the path
        try:
            frame, pairs = logs.body_rate_frame(log), logs.AXIS_STICK
        except logs.LogError as exc:
            raise logs.LogError(f"{args.log}: {exc}") from None
        what = "stick -> body rate"
    for line in warnings:
        print(f"warning: {line}", file=sys.stderr)
    if args.max_delay is not None and args.delay != "auto":
        raise logs.LogError(f"--max-delay bounds the search of --delay auto; with --delay "
                            f"{args.delay} it would be ignored: add --delay auto or drop it")
    max_delay = 10 if args.max_delay is None else args.max_delay
    axes = list(pairs) if args.axis == "all" else [args.axis]
    bounds = {k: tuple(v) for k, v in (("wn", args.wn), ("zeta", args.zeta)) if v} or None
    fits = {}
    for a in axes:
        try:
            fits[a] = sysid.fit_columns(
                frame, *pairs[a], start=args.start, stop=args.stop,
                validate=tuple(args.validate) if args.validate else None, order=args.order,
                delay=args.delay, max_delay=max_delay, covariance=args.covariance,
                bounds=bounds, model_axis=None if pairs is blackbox.PAIRS else a,
                progress=_search_progress(f"{args.log}, {a} axis"))
        except logs.LogError as exc:            # name the file and the axis
            raise logs.LogError(f"{args.log}, {a} axis: {exc}") from None
        for line in fits[a].warnings:
            print(f"warning: {args.log}, {a} axis: {line}", file=sys.stderr)
    out = [{**sysid.summary(fit, a), "warnings": warnings + list(fit.warnings)}
           for a, fit in fits.items()]
    if args.plot:
        fig = sysid.plot_fits(fits, title=f"{what}: model vs measured (cf. Fig. 8.4)")
        files.save_figure(fig, args.plot)
    if args.json:
        print(files.dumps_json(out))
        return 0
    for s in out:
        p, e = s["params"], s["stderr"]
        den = f"s^2 + {p['a1']:.4g} s + {p['a0']:.4g}" if s["order"] == 2 else f"s + {p['a0']:.4g}"
        print(f"{s['axis']} ({what}): H(s) = {p['b0']:.4g} / ({den}), delay {s['delay']} "
              f"samples ({1e3 * s['delay_s']:.3g} ms), {s['samples']} samples at "
              f"{1 / s['T']:.4g} Hz")
        for k in p:
            lo, hi = s["ci95"][k]
            print(f"    {k:3s} = {p[k]:10.4g}  +- {e[k]:.3g}   95 % [{lo:.4g}, {hi:.4g}]")
        poles = ", ".join(f"{q['re']:.4g}{q['im']:+.4g}j" for q in s["poles"])
        validation = ("" if s["validation_fit_percent"] is None
                      else f", validation fit {s['validation_fit_percent']:.1f} %")
        print(f"    poles {poles}; wn {s['natural_frequency']:.4g} rad/s, zeta "
              f"{s['damping']:.3g}, DC gain {s['dc_gain']:.4g}")
        print(f"    fit {s['fit_percent']:.1f} %{validation}; residuals white: "
              f"{s['residuals_white']}, independent of input: {s['residuals_independent']}; "
              f"intervals: {s['covariance']}"
              + (f" (lag {s['lag']})" if s["covariance"] == "hac" else ""))
        if s["at_bound"]:
            print(f"    on a bound: {', '.join(s['at_bound'])} (its interval means little; "
                  "the data do not pin it down inside the bounds)")
        x = s["excitation"]
        if x and x["band"]:
            print(f"    excitation: input RMS {x['rms']:.3g}, {x['in_band_rms']:.3g} in the "
                  f"band {x['band'][0]:.3g}-{x['band'][1]:.3g} rad/s of the model's poles; "
                  f"active in ~{x['active_samples']:.0f} samples; rate/model gain "
                  f"{x['gain_ratio']:.3g}")
    if args.plot is not None:
        print(f"wrote {args.plot}")
    return 0


def _stop(executor) -> None:
    """Ctrl-C: drop the chunks not started and end the local workers now (they ignore
    SIGINT, `landing_campaign.worker_pool`), rather than wait for the ones running."""
    if executor is None or not hasattr(executor, "shutdown"):
        return
    # concurrent.futures has no public way to stop a running task: end its processes
    # (taken before shutdown, which forgets them).
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(OSError, AttributeError):
            process.terminate()


def _positive_seconds(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--timeout takes a whole number of seconds, got "
                                         f"{text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"--timeout must be > 0 s (a limit per notebook "
                                         f"cell), got {value}; e.g. --timeout 600")
    return value


def _whole(name: str, lo: int, hi: int, example: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{name} takes a whole number from {lo} to "
                                             f"{hi}, got {text!r}; e.g. {name} {example}")
        return value
    return parse


def _speed(text: str) -> float:
    from quadmodel.studies.landing_campaign import AREA, MAX_SPEED, MIN_SPEED

    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not MIN_SPEED <= value <= MAX_SPEED:
        raise argparse.ArgumentTypeError(
            f"--speed takes the platform speed in [{MIN_SPEED:g}, {MAX_SPEED:g}] m/s (Test 8 "
            f"drives 0.3; slower, no path of the predictor's statistics reaches a wall of the "
            f"{AREA:g} m arena), got {text!r}")
    return value


def _recompute_twin(args: argparse.Namespace) -> None:
    """Fly the twin's grid, folds, ablation and ensemble and write the committed files."""
    from quadmodel.studies import twin
    from quadmodel.studies.landing_campaign import worker_pool

    for path in twin.RESULT_FILES:
        files.check_output(path, "twin result", probe=True)
    start = time.monotonic()
    executor = worker_pool(args.workers) if args.workers else None
    try:
        twin.recompute(executor=executor, progress=not args.json)
    except KeyboardInterrupt:
        _stop(executor)
        raise
    finally:
        if executor is not None:
            executor.shutdown()
    if not args.json:
        print(f"wrote {', '.join(map(str, twin.RESULT_FILES))} in "
              f"{time.monotonic() - start:.0f} s")


def _cmd_validate(args: argparse.Namespace) -> int:
    from quadmodel.studies import twin

    if args.workers and not args.recompute:
        raise twin.TwinError("--workers flies the grid: it needs --recompute")
    if args.recompute:
        _recompute_twin(args)
    results = twin.load_results(twin.FOLDS_FILE)
    ablated = twin.load_ablation(twin.FOLDS_FILE)
    if args.fold:
        results = [r for r in results if r.fold == args.fold]
    rows = ablated.astype(object).where(ablated.notna(), None).to_dict("records")
    members = twin.load_ensemble_table(twin.ENSEMBLE_FILE)
    fields = [k for k in (*twin.ENSEMBLE_BOX, "dist_sigma_x", "dist_sigma_y", "dist_sigma_z")
              if k in members.columns]
    spread = {k: [float(members[k].min()), float(members[k].median()),
                  float(members[k].max())] for k in fields}
    if args.json:
        print(files.dumps_json({"folds": [
            {"fold": r.fold, "fit": twin.fit_labels(r.fold),
             "judged": r.judged, "within": r.within, "within_mean": r.within_mean,
             "within_range": list(r.within_range), "reachable": r.reachable,
             "plant": r.plant} for r in results], "ablation": rows,
            "ensemble": {"plants": len(members), "spread": spread}}))
        return 0
    for r in results:
        fit = ", ".join(twin.fit_labels(r.fold))
        physics = ", ".join(f"{k} = {v:g}" for k, v in r.plant.items())
        print(f"{r.fold}: fitted to {fit} ({r.fitted} cells); {r.within} of {r.judged} judged "
              f"cells within tolerance (replicates {r.within_mean:.1f}, range "
              f"{r.within_range[0]}-{r.within_range[1]}), {r.reachable} reachable; "
              f"plant {physics}")
    if not args.fold:
        print(f"ensemble: {len(members)} plants the flights cannot tell apart "
              "(min / median / max): " + "; ".join(
                  f"{k} {lo:.3g} / {mid:.3g} / {hi:.3g}" for k, (lo, mid, hi) in spread.items()))
        print("ablation of the all fold's plant (disturbances re-fitted to Table 14.1):")
        for row in rows:
            what = ("nothing removed" if row["removed"] == "none"
                    else f"without {row['removed']} (= {row['value']:g})")
            print(f"  {what}: Table 14.1 {row['14.1 within']}/12, held-out PID "
                  f"{row['PID within']}/25, LQ {row['LQ within']}/25")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from quadmodel.studies import calibrate

    out = files.check_output(calibrate.CALIBRATED if args.out is None else args.out,
                             "calibration file", probe=True)   # before the minute of fitting
    start = time.monotonic()
    result = calibrate.fit()
    calibrate.write(result, out)
    print(f"wrote {out} in {time.monotonic() - start:.0f} s: "
          + ", ".join(f"{n} = {result.estimates[n]:.4g}" for n in calibrate.FITTED))
    print(result.cells[["controller", "axis", "metric", "flown", "simulated", "ratio"]]
          .to_string(index=False))
    return 0


def _cmd_land(args: argparse.Namespace) -> int:
    from quadmodel.studies import landing_campaign as lc, twin

    if args.one and (args.workers or args.scheduler):
        raise lc.LandingCampaignError("--one flies a single landing here; drop --workers "
                                      "and --scheduler")
    if args.plot is not None and not args.one:
        raise lc.LandingCampaignError("--plot draws one landing: add --one")
    if args.plot is not None:
        # Before flying: an empty name, a missing extension or type and an unwritable
        # folder fail at once, as `identify --plot` does.
        files.check_figure_path(args.plot, probe=True)
    if args.take_off and args.baseline:
        raise lc.LandingCampaignError("--baseline is the ch. 15 descent; it has no take-off")
    if args.baseline and (args.no_feedforward or args.no_thrust_compensation):
        raise lc.LandingCampaignError("--baseline is the ch. 15 descent; --no-feedforward "
                                      "and --no-thrust-compensation are the ch. 16 system's")
    if args.ensemble and args.one:
        raise lc.LandingCampaignError("--one flies a single landing; --ensemble flies --runs "
                                      "on every plant: drop one")
    setup = lc.LandingSetup(speed=args.speed, controller=args.controller,
                            supervised=not args.baseline, compensate=not args.no_compensation,
                            model=args.ground_effect, task="take-off" if args.take_off else "land",
                            feedforward=not args.no_feedforward,
                            thrust_compensation=not args.no_thrust_compensation,
                            arena=args.arena)
    if args.ensemble:
        return _land_ensemble(args, setup)
    base = twin.load_twin() if args.plant is None else twin.ensemble_plant(args.plant)
    params = (with_overrides(parse_assignments(args.set), base=base) if args.set
              else None if args.plant is None else base)
    if args.latency:
        params = lc.with_latency(base if params is None else params, args.latency)
    if args.one:
        result = lc.fly_landings(setup, [0], args.seed, params=params, record=[0])
        if args.plot is not None:
            files.save_figure(lc.figure_landing(result, 0), args.plot, dpi=120)
    else:
        with _landing_executor(args) as executor:
            result = lc.run_landings(setup, args.runs, args.seed, params=params,
                                     executor=executor, progress=not args.json)
    out = lc.summary(result)
    if args.one:
        row = result.table.iloc[0]
        out["time"] = None if row["time"] != row["time"] else float(row["time"])
        out["failure"] = row["failure"]
    if args.json:
        print(files.dumps_json(out))
        return 0
    print(f"{out['task']} at {out['speed']:g} m/s, {out['controller']} "
          f"{'with the ch. 16 supervisor' if out['supervised'] else 'without landing logic'}:"
          f" {out['successes']} of {out['runs']} succeeded, {100 * out['rate']:.1f} % "
          f"(Wilson 95 %: {100 * out['wilson_low']:.1f}-{100 * out['wilson_high']:.1f} %)")
    failed = {k: v for k, v in out["failures"].items() if v}
    if failed:
        print("failures: " + ", ".join(f"{k} {v}" for k, v in failed.items()))
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


@contextlib.contextmanager
def _landing_executor(args: argparse.Namespace):
    """`_executor` of `args` (None: in this process), stopped on Ctrl-C and shut down."""
    executor = _executor(args)
    try:
        yield executor
    except KeyboardInterrupt:
        _stop(executor)
        raise
    finally:
        if executor is not None:
            executor.shutdown() if hasattr(executor, "shutdown") else executor.close()


def _land_ensemble(args: argparse.Namespace, setup) -> int:
    """`land --ensemble`: `landing_results.ensemble_summary` of --runs on every plant."""
    from quadmodel.studies import landing_results, twin

    from quadmodel.studies.landing_campaign import with_latency

    plants = twin.load_ensemble()
    if args.set:
        plants = [with_overrides(parse_assignments(args.set), base=q) for q in plants]
    if args.latency:
        plants = [with_latency(q, args.latency) for q in plants]
    with _landing_executor(args) as executor:
        rates, out = landing_results.ensemble_summary(
            setup, args.runs, args.seed, plants=plants, executor=executor,
            progress=None if args.json else lambda k, r: print(
                f"plant {k}: {r.successes} of {r.runs}", file=sys.stderr, flush=True))
    if args.json:
        print(files.dumps_json(out))
        return 0
    p10 = out["p10"]
    print(f"{setup.task} at {setup.speed:g} m/s over the {len(plants)} plants of the flight "
          f"twin's ensemble, {args.runs} runs each: pooled {100 * out['rate']:.1f} %; per "
          f"plant {100 * rates['rate'].min():.1f}-{100 * rates['rate'].max():.1f} %; "
          f"10th-percentile plant ({p10['plant']}) {100 * p10['rate']:.1f} % (Wilson "
          f"95 %: {100 * p10['wilson_low']:.1f}-{100 * p10['wilson_high']:.1f} %)")
    return 0


def _executor(args: argparse.Namespace):
    if args.scheduler:
        from dask.distributed import Client

        from quadmodel.studies.landing_campaign import LandingCampaignError
        try:
            return Client(args.scheduler, timeout=10)
        except (OSError, ValueError, TypeError) as exc:
            raise LandingCampaignError(f"--scheduler {args.scheduler}: cannot reach the dask "
                                       f"scheduler ({exc}); start one or drop --scheduler"
                                       ) from None
    if args.workers:
        from quadmodel.studies.landing_campaign import worker_pool
        return worker_pool(args.workers)
    return None


def _cmd_report(args: argparse.Namespace) -> int:
    from quadmodel import report

    return report.main(args)


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a parameter (repeatable), e.g. --set m=0.62 --set If=-0.30")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m quadmodel", description=__doc__,
                                     epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error instead of one line")
    sub = parser.add_subparsers(dest="command", required=True)

    sc = sub.add_parser("scorecard", help="published vs computed for every printed number")
    sc.add_argument("--json", action="store_true", help="print a JSON list of entries")
    mode = sc.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true",
                      help="print only the entries whose verdict differs from its expected "
                           "one and exit 1 if there are any (the command for CI)")
    mode.add_argument("--flight", action="store_true",
                      help="instead: Tables 14.1-14.4 and the ch. 14.3 lags, simulated "
                           "campaign next to the flight values (reported, not judged; ~1 min)")
    sc.add_argument("--published", metavar="PATH",
                    help="judge against this table instead of data/published.toml")
    _add_set(sc)
    sc.set_defaults(func=_cmd_scorecard)

    ex = sub.add_parser("export", help="write parameters and A, B, C, Phi, Gamma, H as JSON")
    ex.add_argument("file", help="output JSON file")
    _add_set(ex)
    ex.set_defaults(func=_cmd_export)

    cal = sub.add_parser("calibrate", help="refit the plant additions (disturbances, delay) "
                         "on Table 14.1 and write them as TOML (seeded, ~1 min on 2 cores)")
    cal.add_argument("out", nargs="?", metavar="OUT",
                     help="output TOML (default data/calibrated/table_14_1_fit.toml, the "
                          "plant every study flies)")
    cal.set_defaults(func=_cmd_calibrate)

    val = sub.add_parser("validate", help="the flight twin's folds: physics fitted to some "
                         "ch. 14 cells, judged on the others (data/calibrated/twin_*.*)")
    val.add_argument("--fold", choices=["pid-lq", "lq-pid", "tables", "all"],
                     help="one fold only (default: every fold)")
    val.add_argument("--json", action="store_true", help="print one strict JSON object")
    val.add_argument("--recompute", action="store_true",
                     help="fly the grid, the replicates and the ensemble again and rewrite "
                          "the committed results (about 15 minutes on 2 cores)")
    val.add_argument("--workers", type=_whole("--workers", 1, 64, "2"),
                     help="with --recompute: fly the grid's plants on N local processes")
    val.set_defaults(func=_cmd_validate)

    idf = sub.add_parser("identify", help="fit eq. 4.1 per axis from a tidy CSV/Parquet log "
                         "(stick -> body rate) or a Betaflight .BBL/.BFL (rate command -> "
                         "gyro rate)")
    idf.add_argument("log", help="flight log: .csv/.parquet (columns t, x, y, z, phi, theta, "
                     "psi, sticks) or a Betaflight blackbox .bbl/.bfl")
    idf.add_argument("--axis", choices=["roll", "pitch", "yaw", "all"], default="all")
    idf.add_argument("--start", type=float, help="segment start [s from the first sample]")
    idf.add_argument("--stop", type=float, help="segment end [s from the first sample]")
    idf.add_argument("--validate", type=float, nargs=2, metavar=("S", "E"),
                     help="held-out validation segment [s from the first sample]")
    idf.add_argument("--delay", type=_delay, default=0,
                     help="input delay [samples] or 'auto' (search 0..--max-delay)")
    idf.add_argument("--max-delay", type=int,
                     help="largest delay [samples] --delay auto tries (default 10)")
    idf.add_argument("--order", type=int, choices=[1, 2], default=2,
                     help="model order: 2 is eq. 4.1, 1 the first-order alternative")
    idf.add_argument("--covariance", choices=["hac", "white"], default="hac",
                     help="interval type: Newey-West (coloured residuals) or s^2 (J'J)^-1")
    idf.add_argument("--wn", type=float, nargs=2, metavar=("LO", "HI"),
                     help="bound the natural frequency [rad/s] (order 1: the pole)")
    idf.add_argument("--zeta", type=float, nargs=2, metavar=("LO", "HI"),
                     help="bound the damping ratio (order 2)")
    idf.add_argument("--json", action="store_true", help="print a JSON list, one per axis")
    idf.add_argument("--plot", metavar="FILE",
                     help="save model vs measured rate per axis (as Fig. 8.4) to FILE")
    idf.add_argument("--session", type=_session, metavar="N",
                     help="blackbox files: the session (flight) to fit, numbered from 1; a "
                          "file holding several is refused without it, with their list")
    idf.set_defaults(func=_cmd_identify)

    land = sub.add_parser("land", help="seeded landings on the moving platform (ch. 16): "
                          "success rate, Wilson 95 %% interval, failure breakdown")
    land.add_argument("--speed", type=_speed, default=0.3, help="platform speed [m/s]")
    land.add_argument("--runs", type=_whole("--runs", 1, 100_000, "1000"), default=1000,
                      help="number of seeded landings (default 1000)")
    land.add_argument("--seed", type=_whole("--seed", 0, 2**31 - 1, "0"), default=0,
                      help="base seed (a run's numbers depend on the seed and its index)")
    land.add_argument("--controller", choices=["LQ", "PID"], default="LQ")
    land.add_argument("--baseline", action="store_true",
                      help="ch. 15's descent without landing logic (Test 8 reference)")
    land.add_argument("--take-off", action="store_true", help="take off from the pad instead")
    land.add_argument("--no-compensation", action="store_true",
                      help="no ground-effect feed-forward in the supervised descent")
    land.add_argument("--ground-effect", default="cheeseman_bennett",
                      choices=["cheeseman_bennett", "sanchez_cuevas", "none"])
    land.add_argument("--arena", type=float, default=2.0, metavar="METRES",
                      help="side of the square the platform drives in (the report's: 2 m)")
    land.add_argument("--latency", type=float, default=0.0, metavar="S",
                      help="seconds of stick latency added to the plant's (whole samples)")
    land.add_argument("--no-feedforward", action="store_true",
                      help="no platform velocity fed forward to the controller")
    land.add_argument("--no-thrust-compensation", action="store_true",
                      help="the collective at the model's thrust slope, not the identified one")
    plant = land.add_mutually_exclusive_group()
    plant.add_argument("--plant", type=_whole("--plant", 0, 10_000, "5"),
                       help="fly plant K of the flight twin's ensemble instead of the default "
                            "plant")
    plant.add_argument("--ensemble", action="store_true",
                       help="fly --runs landings on every plant of the flight twin's ensemble "
                            "(53 plants: 53 x --runs landings) and report the pooled rate, "
                            "each plant's and the 10th-percentile plant's")
    land.add_argument("--one", action="store_true", help="fly a single landing (run 0 of "
                      "--seed) and print its verdict")
    land.add_argument("--plot", metavar="FILE", help="with --one: draw the landing to FILE")
    land.add_argument("--json", action="store_true", help="print one strict JSON object")
    where = land.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_whole("--workers", 1, 64, "2"),
                       help="fly the chunks on N local processes")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="fly the chunks on a dask scheduler, e.g. tcp://127.0.0.1:8786")
    _add_set(land)
    land.set_defaults(func=_cmd_land)

    rep = sub.add_parser("report", help="execute every notebook and build HTML + PDF")
    rep.add_argument("--notebooks", default="notebooks", help="folder of chapter notebooks")
    rep.add_argument("--out", default="build", help="output folder for HTML and PDF")
    rep.add_argument("--timeout", type=_positive_seconds, default=600,
                     help="per-cell timeout in s (> 0)")
    rep.add_argument("--no-pdf", action="store_true", help="build the HTML only")
    rep.add_argument("--with-code", action="store_true",
                     help="print the code cells in the PDF too (left out by default)")
    rep.set_defaults(func=_cmd_report)
    for command in sub.choices.values():  # --debug also after the command name
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help=argparse.SUPPRESS)
    return parser


def one_line(message: str) -> str:
    """`message` on one line: the command line prints every refusal as a single line."""
    return " ".join(str(message).split())


def _stdout_closed() -> int:
    """The reader of stdout went away (``| head -1``, ``| true``): stop quietly. stdout is
    pointed at /dev/null so the interpreter's final flush cannot raise again."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 141  # 128 + SIGPIPE, what the shell reports for `yes | head -1`


_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO}


def main(argv: list[str] | None = None) -> int:
    """Run one command; return its exit code: 0 ok, 1 a check failed, 2 a usage or input
    error (one line on stderr: ``error: <input>: <what is wrong>; <fix>``), 141 when stdout
    was closed early. ``--debug`` re-raises instead, for the traceback."""
    args = build_parser().parse_args(argv)  # usage errors: argparse exits 2
    debug = getattr(args, "debug", False)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows up here at the latest
        return code
    except BrokenPipeError:
        return _stdout_closed()
    except KeyboardInterrupt:
        if debug:
            raise
        print("error: interrupted; no output file was left half-written", file=sys.stderr)
        return 130
    # QuadmodelError: every error the package raises on purpose; ValueError: a library's
    # complaint about a value passed through to it.
    except (QuadmodelError, ValueError) as exc:
        if debug:
            raise
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        if debug:
            raise
        if exc.filename is None and exc.errno in _WRITE_ERRNOS:  # e.g. `> /dev/full`
            # quadmodel.files names every file it writes, so a nameless write error is stdout
            exc = OSError(exc.errno, exc.strerror, "standard output")
            _stdout_closed()  # the interpreter's final flush would fail again
        print(f"error: {one_line(files.describe_os_error(exc))}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the boundary: a bug, said as one
        if debug:
            raise
        print(f"error: internal error, a bug in quadmodel: {type(exc).__name__}: "
              f"{one_line(exc)[:300]}; rerun with --debug for the traceback and report it",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
