"""Command line: ``python -m quadmodel {scorecard,export,report} ...``."""

from __future__ import annotations

import argparse
import sys


def _cmd_report(args: argparse.Namespace) -> int:
    from quadmodel import report

    return report.main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m quadmodel", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    rep = sub.add_parser("report", help="execute every notebook and build HTML + PDF")
    rep.add_argument("--notebooks", default="notebooks", help="folder of chapter notebooks")
    rep.add_argument("--out", default="build", help="output folder for HTML and PDF")
    rep.add_argument("--timeout", type=int, default=600, help="per-cell timeout in s")
    rep.add_argument("--no-pdf", action="store_true", help="build the HTML only")
    rep.set_defaults(func=_cmd_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
