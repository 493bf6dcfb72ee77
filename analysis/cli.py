"""`corridor analyze`: the paper's analysis from the command line (sub-commands glmm and report)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    analyze = subparsers.add_parser(
        "analyze", help="fit the paper's GLMM, test and contrast opponents, write reports"
    )
    commands = analyze.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")

    glmm = commands.add_parser("glmm", help="fit the GLMM and print an R-like summary")
    glmm.add_argument("--rounds", required=True, type=Path, help="round-level CSV (SPEC §4)")
    glmm.add_argument("--json", type=Path, help="also write every number as JSON here")
    _add_nagq(glmm)
    glmm.set_defaults(run=run_glmm)

    report = commands.add_parser("report", help="write an HTML and Markdown report with figures")
    source = report.add_mutually_exclusive_group(required=True)
    source.add_argument("--rounds", type=Path, help="round-level CSV (SPEC §4)")
    source.add_argument("--db", help="study database URL (SQLAlchemy)")
    report.add_argument("--surveys", type=Path, help="long-form survey CSV (with --rounds)")
    report.add_argument("--out", required=True, type=Path, help="directory for the report")
    _add_nagq(report)
    report.set_defaults(run=run_report)


def _add_nagq(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--nagq",
        type=int,
        default=1,
        help="quadrature points: 1 = Laplace (lme4's default), more = adaptive Gauss-Hermite",
    )


def _analyse(rounds, surveys, nagq: int):
    from analysis.data import DataError
    from analysis.pipeline import analyse
    from corridor import CommandError

    if nagq < 1:
        raise CommandError(f"--nagq must be at least 1, not {nagq}")
    try:
        analysis = analyse(rounds, surveys, nagq=nagq)
    except DataError as error:
        raise CommandError(str(error)) from error
    if not analysis.results.converged:
        raise CommandError(f"the GLMM did not converge: {analysis.results.convergence_message}")
    return analysis


def _load(loader, path):
    from analysis.data import DataError
    from corridor import CommandError

    try:
        return loader(path)
    except DataError as error:
        raise CommandError(str(error)) from error


def run_glmm(args) -> int:
    from analysis.data import load_rounds
    from analysis.report import glmm_text

    analysis = _analyse(_load(load_rounds, args.rounds), None, args.nagq)
    print(glmm_text(analysis))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(analysis.to_json(), indent=2) + "\n")
    return 0


def run_report(args) -> int:
    from analysis.data import load_from_db, load_rounds, load_surveys
    from analysis.report import write_report
    from corridor import CommandError

    if args.db:
        if args.surveys:
            raise CommandError("--surveys goes with --rounds; --db reads surveys from the database")
        rounds, surveys = _load(load_from_db, args.db)
    else:
        rounds = _load(load_rounds, args.rounds)
        surveys = _load(load_surveys, args.surveys) if args.surveys else None
    analysis = _analyse(rounds, surveys, args.nagq)
    paths = write_report(analysis, args.out)
    print(f"wrote {paths['html']} and {paths['markdown']} ({len(paths) - 2} more files)")
    return 0
