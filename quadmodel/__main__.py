"""Command line: ``python -m quadmodel {scorecard,export,report} ...``."""

from __future__ import annotations

import argparse
import json
import sys

from quadmodel.parameters import ParameterError, parse_assignments, with_overrides


def _parameters(args: argparse.Namespace):
    return with_overrides(parse_assignments(args.set or []))


def _cmd_scorecard(args: argparse.Namespace) -> int:
    from quadmodel import scorecard

    rows = scorecard.scorecard(_parameters(args))
    print(scorecard.to_json(rows) if args.json else scorecard.to_text(rows))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from quadmodel import export

    document = export.model_document(_parameters(args))
    with open(args.file, "w", encoding="utf-8") as fh:
        json.dump(document, fh, indent=2)
        fh.write("\n")
    print(f"wrote {args.file}")
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    from quadmodel import sysid

    log = sysid.load_log(args.log)
    axes = list(sysid.AXIS_STICK) if args.axis == "all" else [args.axis]
    out = [sysid.summary(sysid.identify(log, a, args.start, args.stop, delay=args.delay), a)
           for a in axes]
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for s in out:
        p, e = s["params"], s["stderr"]
        print(f"{s['axis']}: H(s) = {p['b0']:.4g} / (s^2 + {p['a1']:.4g} s + {p['a0']:.4g})")
        for k in p:
            lo, hi = s["ci95"][k]
            print(f"    {k:3s} = {p[k]:10.4g}  +- {e[k]:.3g}   95 % [{lo:.4g}, {hi:.4g}]")
        poles = ", ".join(f"{q['re']:.3g}{q['im']:+.3g}j" for q in s["poles"])
        print(f"    poles {poles}; wn {s['natural_frequency']:.3g} rad/s, zeta "
              f"{s['damping']:.3g}, DC gain {s['dc_gain']:.4g}; fit {s['fit_percent']:.1f} %;"
              f" residuals white: {s['residuals_white']}, independent of input: "
              f"{s['residuals_independent']}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from quadmodel import report

    return report.main(args)


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a parameter (repeatable), e.g. --set m=0.62 --set If=-0.30")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m quadmodel", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    sc = sub.add_parser("scorecard", help="published vs computed for every printed number")
    sc.add_argument("--json", action="store_true", help="print a JSON list of entries")
    _add_set(sc)
    sc.set_defaults(func=_cmd_scorecard)

    ex = sub.add_parser("export", help="write parameters and A, B, C, Phi, Gamma, H as JSON")
    ex.add_argument("file", help="output JSON file")
    _add_set(ex)
    ex.set_defaults(func=_cmd_export)

    idf = sub.add_parser("identify", help="fit eq. 4.1 per axis from a tidy CSV/Parquet log")
    idf.add_argument("log", help="flight log (columns t, x, y, z, phi, theta, psi, sticks)")
    idf.add_argument("--axis", choices=["roll", "pitch", "yaw", "all"], default="all")
    idf.add_argument("--start", type=float, help="segment start [s from the first sample]")
    idf.add_argument("--stop", type=float, help="segment end [s from the first sample]")
    idf.add_argument("--delay", type=int, default=0, help="input delay [samples]")
    idf.add_argument("--json", action="store_true", help="print a JSON list, one per axis")
    idf.set_defaults(func=_cmd_identify)

    rep = sub.add_parser("report", help="execute every notebook and build HTML + PDF")
    rep.add_argument("--notebooks", default="notebooks", help="folder of chapter notebooks")
    rep.add_argument("--out", default="build", help="output folder for HTML and PDF")
    rep.add_argument("--timeout", type=int, default=600, help="per-cell timeout in s")
    rep.add_argument("--no-pdf", action="store_true", help="build the HTML only")
    rep.set_defaults(func=_cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
