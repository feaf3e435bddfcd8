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
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
