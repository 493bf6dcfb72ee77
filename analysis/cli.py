"""`corridor analyze`: the paper's analysis from the command line (glmm, survey, report, power)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def register(subparsers) -> None:
    analyze = subparsers.add_parser(
        "analyze", help="fit the paper's GLMM, test and contrast opponents, write reports"
    )
    commands = analyze.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")

    glmm = commands.add_parser("glmm", help="fit the GLMM and print an R-like summary")
    glmm.add_argument("--rounds", required=True, type=Path, help="round-level CSV (SPEC §4)")
    glmm.add_argument("--json", type=Path, help="also write every number as JSON here")
    _add_formula(glmm)
    _add_nagq(glmm)
    _add_strict(glmm)
    glmm.set_defaults(run=run_glmm)

    survey = commands.add_parser(
        "survey", help="within-subject tests of each survey item across opponents"
    )
    survey.add_argument("--surveys", required=True, type=Path, help="long-form survey CSV")
    survey.add_argument("--json", type=Path, help="also write every number as JSON here")
    survey.add_argument("--model", choices=["clmm"],
                        help="also fit this model per item: clmm, the ordinal mixed model "
                        "(ordinal::clmm, logit, random intercept per participant)")  # fmt: skip
    survey.set_defaults(run=run_survey)

    report = commands.add_parser("report", help="write an HTML and Markdown report with figures")
    source = report.add_mutually_exclusive_group(required=True)
    source.add_argument("--rounds", type=Path, help="round-level CSV (SPEC §4)")
    source.add_argument("--db", help="study database URL (SQLAlchemy)")
    report.add_argument("--surveys", type=Path, help="long-form survey CSV (with --rounds)")
    report.add_argument("--out", required=True, type=Path, help="directory for the report")
    report.add_argument("--title", default="Corridor study analysis", help="the report's title")
    report.add_argument("--funnel", type=Path,
                        help="the study's funnel CSV (step, reached, active, abandoned, withdrawn, "
                        "finished), as the study server's archive holds it")  # fmt: skip
    report.add_argument("--turns", type=Path,
                        help="the turns export (turns.csv): adds which agent type each "
                        "participant plays like (as `corridor analyze types`)")  # fmt: skip
    _add_formula(report)
    _add_nagq(report)
    _add_strict(report)
    report.set_defaults(run=run_report)

    types = commands.add_parser(
        "types",
        help="which agent type (Non-, Pos-, Neg-TE, random) each participant plays like",
        description="Posterior over agent types from each participant's moves (P1's seat, the "
        "opponent they faced), and the transfer entropy between the two players' moves both "
        "ways with a permutation test. Reads the rounds export beside the turns export for "
        "the objectives and opponents when there is one.",
    )
    types.add_argument("--turns", required=True, type=Path, help="turns export (turns.csv)")
    types.add_argument("--rounds", type=Path,
                       help="rounds export (default: rounds.csv beside the turns)")  # fmt: skip
    types.add_argument("--json", required=True, type=Path, help="write the results as JSON here")
    types.add_argument("--csv", type=Path, help="CSV per participant (default: beside --json)")
    types.add_argument("--figure", type=Path, help="posterior figure (default: beside --json)")
    types.add_argument("--lapse", type=float, default=0.05,
                       help="share of moves scored as random slips (default 0.05)")  # fmt: skip
    types.add_argument("--permutations", type=int, default=200,
                       help="permutations of the TE test (default 200)")  # fmt: skip
    types.add_argument("--p1-artefact", type=Path, action="append", default=[],
                       help="a further P1 Q-table (.npz) to compare with (repeatable)")  # fmt: skip
    types.add_argument("--seed", type=int, default=0)
    types.set_defaults(run=run_types)

    power = commands.add_parser(
        "power",
        help="simulation-based power: at 24, the smallest n for the target power, the effect 24 "
        "detect",
    )
    power.add_argument("--participants", type=_sizes,
                       help="also a table of these sample sizes, e.g. 12,18,24,30")  # fmt: skip
    power.add_argument("--sims", type=int, default=200, help="studies per design (default 200)")
    assumed = power.add_mutually_exclusive_group()
    assumed.add_argument("--effects", type=Path,
                         help="JSON of assumed effects (fields of analysis.synthetic.StudyEffects;"
                         " default: the paper's table, tab:human-agent-glmm)")  # fmt: skip
    assumed.add_argument("--pilot", type=Path, help="pilot round-level CSV to fit effects from")
    power.add_argument("--effect", action="append", default=[], metavar="STATEMENT",
                       help="state a contrast's effect, e.g. 'collaboration: neg_te - pos_te = "
                       "OR 0.80' or '... = log-odds -0.22' (repeatable; the others change as "
                       "little as possible); 'paper' for the paper's table as it is")  # fmt: skip
    power.add_argument("--tests", type=_tests,
                       help="the tests to search, comma-separated: 'omnibus' and contrasts "
                       "such as 'collaboration: neg_te - pos_te' (default: the omnibus test and "
                       "the largest contrast)")  # fmt: skip
    power.add_argument("--target-power", type=float, default=0.8,
                       help="the power the search looks for (default 0.8)")  # fmt: skip
    power.add_argument(
        "--detect-at",
        type=int,
        default=24,
        help="the size whose detectable effect is searched (default 24)",
    )
    power.add_argument("--max-participants", type=int, default=200,
                       help="the largest size the search simulates (default 200)")  # fmt: skip
    power.add_argument("--rounds", type=int, default=100, help="rounds per block (default 100)")
    power.add_argument("--alpha", type=float, default=0.05)
    power.add_argument("--seed", type=int, default=0)
    power.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                       help="worker processes (default: one per core)")  # fmt: skip
    power.add_argument("--out", type=Path, help="write power.json, power.md and power.png here")
    power.set_defaults(run=run_power)


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of counts: {text!r}"
        ) from None
    if any(n < 2 for n in sizes):
        raise argparse.ArgumentTypeError(f"each size must be at least 2 participants: {text!r}")
    return tuple(sorted(set(sizes)))


def _tests(text: str) -> tuple[str, ...]:
    from analysis.data import DataError
    from analysis.power import parse_test

    try:
        return tuple(dict.fromkeys(parse_test(part) for part in text.split(",")))
    except DataError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _add_formula(parser: argparse.ArgumentParser) -> None:
    from analysis.formula import DEFAULT_FORMULA

    parser.add_argument(
        "--formula",
        default=DEFAULT_FORMULA,
        help="the GLMM in lme4's syntax: any fixed effects of the rounds' columns (*, +, :, "
        "factor(block_order)), random intercepts and slopes, || for uncorrelated, crossed "
        f"(1 | participant_id) + (1 | partner_id) (default: {DEFAULT_FORMULA!r})",
    )


def _add_nagq(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--nagq",
        type=int,
        default=1,
        help="quadrature points: 1 = Laplace (lme4's default), more = adaptive Gauss-Hermite",
    )


def _add_strict(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--strict",
        action="store_true",
        help="refuse a fit that did not converge (default: report it, with a warning, as lme4)",
    )


def _analyse(rounds, surveys, nagq: int, strict: bool, formula=None, describe=False):
    """The analysis, or a one-line error; ``describe``: a model that cannot be fitted leaves the
    descriptive part (the report), unless ``strict``."""
    from analysis.data import DataError
    from analysis.formula import DEFAULT_FORMULA, FormulaError
    from analysis.pipeline import analyse
    from corridor import CommandError

    if nagq < 1:
        raise CommandError(f"--nagq must be at least 1, not {nagq}")
    try:
        analysis = analyse(
            rounds,
            surveys,
            nagq=nagq,
            formula=formula or DEFAULT_FORMULA,
            describe_if_unfit=describe and not strict,
        )
    except (DataError, FormulaError) as error:
        raise CommandError(str(error)) from error
    if strict and not analysis.results.converged:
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
    from analysis.pipeline import dropped_warning
    from analysis.report import glmm_text

    rounds = _load(load_rounds, args.rounds)
    analysis = _analyse(rounds, None, args.nagq, args.strict, args.formula)
    if analysis.n_dropped:
        print(f"corridor analyze glmm: {dropped_warning(analysis)}", file=sys.stderr)
    print(glmm_text(analysis))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(analysis.to_json(), indent=2) + "\n")
    return 0


def run_survey(args) -> int:
    from analysis.data import load_surveys
    from analysis.pipeline import survey_json
    from analysis.report import survey_text
    from analysis.survey import survey_tests

    tests = survey_tests(_load(load_surveys, args.surveys), model=args.model)
    print(survey_text(tests))
    follow_ups = _survey_follow_ups(tests)
    if follow_ups:
        print()
        print(follow_ups)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(survey_json(tests), indent=2) + "\n")
    return 0


def _survey_follow_ups(tests) -> str:
    """The paired t-tests (mean difference, its interval, d_z) beside each Wilcoxon test's r, and
    the ordinal model when it was fitted: what the report's survey tables do not show."""
    import pandas as pd
    from scipy import stats

    from analysis.figures import OPPONENT_LABELS, item_label
    from analysis.report import format_p
    from analysis.survey import is_paired

    rows = [
        {
            "Item": item_label(t.item),
            "Pair": f"{OPPONENT_LABELS[pair.a]} − {OPPONENT_LABELS[pair.b]}",
            "mean diff.": f"{pair.mean_difference:.2f}",
            "95 % CI": f"{pair.ci_low:.2f}, {pair.ci_high:.2f}",
            "t": f"{pair.t:.2f}",
            "df": pair.df,
            "p": format_p(pair.p),
            "p (Holm)": format_p(pair.p_holm),
            "d_z": f"{pair.d_z:.2f}",
            "Wilcoxon r": f"{rank.r:.2f}",
        }
        for t in tests
        for pair, rank in zip(t.paired_t, t.pairwise, strict=True)
    ]
    parts = [
        "Survey: paired t-tests between opponents (Holm within item): the mean difference of the "
        "answers with its 95 % interval, d_z (mean difference / SD of the differences), and the "
        "Wilcoxon tests' matched-pairs rank-biserial r:",
        pd.DataFrame(rows).to_string(index=False),
    ]
    if is_paired(tests):  # two opponents: the table above is already the paired comparison
        parts = []
    fitted = [t for t in tests if t.clmm is not None]
    if fitted:
        rows = []
        for t in fitted:
            for name, value in t.clmm.coef.items():
                z = value / t.clmm.se[name]
                effect = "|" not in name  # thresholds get no test, as clmm's summary
                rows.append({
                    "Item": item_label(t.item), "term": name, "estimate": f"{value:.4f}",
                    "SE": f"{t.clmm.se[name]:.4f}", "z": f"{z:.2f}" if effect else "",
                    "p": format_p(2 * stats.norm.sf(abs(z))) if effect else "",
                })  # fmt: skip
        summary = "; ".join(
            f"{item_label(t.item)}: SD participant {t.clmm.sd_participant:.4f}, logLik "
            f"{t.clmm.loglik:.4f}, {t.clmm.n_obs} answers of {t.clmm.n_participants}"
            + ("" if t.clmm.converged else ", NOT CONVERGED")
            for t in fitted
        )
        parts += [
            *([""] if parts else []),
            "Survey: cumulative link mixed model per item (ordinal::clmm; logit, flexible "
            "thresholds, random intercept per participant, Laplace; logit P(Y <= j) = "
            "threshold_j - effect):",
            pd.DataFrame(rows).to_string(index=False),
            f"({summary})",
        ]
    skipped = [item_label(t.item) for t in tests if t.clmm is None]
    if fitted and skipped:
        parts.append(
            f"(no ordinal model for {', '.join(skipped)}: it needs two response levels, "
            "opponents and participants)"
        )
    return "\n".join(parts)


def _command(args) -> str:
    """The command line that reproduces this report (from the parsed options, so it is the same
    whether the command came from a shell or from corridor.main)."""
    import shlex

    words = ["corridor", "analyze", "report"]
    words += ["--db", args.db] if args.db else ["--rounds", str(args.rounds)]
    if args.surveys:
        words += ["--surveys", str(args.surveys)]
    words += ["--funnel", str(args.funnel)] if args.funnel else []
    words += ["--turns", str(args.turns)] if args.turns else []
    words += ["--out", str(args.out), "--title", args.title, "--formula", args.formula]
    words += ["--nagq", str(args.nagq)]
    words += ["--strict"] if args.strict else []
    return shlex.join(words)


def run_report(args) -> int:
    from datetime import UTC, datetime

    from analysis.data import DataError, load_from_db, load_rounds, load_surveys
    from analysis.report import ReportMeta, build_report, file_sha256, frame_sha256, write_report
    from corridor import CommandError

    if args.db:
        if args.surveys:
            raise CommandError("--surveys goes with --rounds; --db reads surveys from the database")
        rounds, surveys = _load(load_from_db, args.db)
        inputs = {"rounds (database)": frame_sha256(rounds)}
        if surveys is not None:
            inputs["surveys (database)"] = frame_sha256(surveys)
    else:
        rounds = _load(load_rounds, args.rounds)
        surveys = _load(load_surveys, args.surveys) if args.surveys else None
        inputs = {str(args.rounds): file_sha256(args.rounds)}
        if args.surveys:
            inputs[str(args.surveys)] = file_sha256(args.surveys)
    funnel = None
    if args.funnel:
        import pandas as pd

        try:
            funnel = pd.read_csv(args.funnel)
        except (OSError, ValueError) as error:
            raise CommandError(f"cannot read the funnel {args.funnel}: {error}") from None
        inputs[str(args.funnel)] = file_sha256(args.funnel)
    types = None
    if args.turns:
        from analysis.types import infer_types, load_turns

        try:
            types = infer_types(load_turns(args.turns, None if args.db else args.rounds))
        except DataError as error:
            raise CommandError(str(error)) from None
        inputs[str(args.turns)] = file_sha256(args.turns)
    analysis = _analyse(rounds, surveys, args.nagq, args.strict, args.formula, describe=True)
    meta = ReportMeta(
        title=args.title,
        command=_command(args),
        inputs=inputs,
        generated_at=datetime.now(UTC).isoformat(timespec="seconds"),
        funnel=funnel,
        types=types,
    )
    try:
        report = build_report(analysis, meta)
    except DataError as error:
        raise CommandError(str(error)) from None
    paths = write_report(report, args.out)
    for warning in analysis.warnings:
        print(f"WARNING: {warning}")
    if analysis.model_error:
        print(f"WARNING: no model, the report is descriptive only: {analysis.model_error}")
    print(f"wrote {paths['html']} and {paths['markdown']} ({len(paths) - 2} more files)")
    return 0


def run_power(args) -> int:
    from tqdm import tqdm

    from analysis.data import DataError, load_rounds
    from analysis.power import (
        OMNIBUS_TEST,
        PAPER_SOURCE,
        effects_from_file,
        effects_from_fit,
        largest_contrast,
        paper_caveat,
        parse_effect,
        pilot_caveat,
        power_analysis,
        set_contrasts,
    )
    from corridor import CommandError

    if args.sims < 1:
        raise CommandError(f"--sims must be at least 1, not {args.sims}")
    if args.rounds < 4:
        raise CommandError(f"--rounds must be at least 4 (one objective group), not {args.rounds}")
    if not 0 < args.alpha < 1:
        raise CommandError(f"--alpha must be between 0 and 1, not {args.alpha}")
    if not args.alpha < args.target_power < 1:
        raise CommandError(
            f"--target-power must be between --alpha ({args.alpha}) and 1, not {args.target_power}"
        )
    if args.detect_at < 2:
        raise CommandError(f"--detect-at must be at least 2 participants, not {args.detect_at}")
    if args.max_participants <= args.detect_at:
        raise CommandError(
            f"--max-participants must exceed --detect-at ({args.detect_at}), not "
            f"{args.max_participants}"
        )
    if args.jobs < 1:
        raise CommandError(f"--jobs must be at least 1, not {args.jobs}")
    try:
        stated = [parse_effect(text) for text in args.effect if text.strip().lower() != "paper"]
        if args.pilot:
            # Effects read off a fit that did not converge would be noise: refuse it.
            rounds = load_rounds(args.pilot)
            if rounds["opponent"].nunique() == 2:
                from analysis.paper import opponents_in

                raise CommandError(
                    f"--pilot {args.pilot.name} has the opponents "
                    f"{', '.join(opponents_in(rounds))}: power simulates the web study's design "
                    "of three opponents (Neg-, Non- and Pos-TE) only; a design of two (the "
                    "in-person study) is not simulated yet"
                )
            pilot = _analyse(rounds, None, 1, strict=True)
            effects = effects_from_fit(pilot.results)
            source = f"fitted to the pilot {args.pilot.name}"
        elif args.effects:
            effects = effects_from_file(args.effects)
            source = f"assumed in {args.effects.name}"
        else:
            from analysis.synthetic import StudyEffects

            effects, source = StudyEffects(), PAPER_SOURCE + " (tab:human-agent-glmm)"
        effects = set_contrasts(effects, stated)
    except (DataError, TypeError) as error:
        raise CommandError(str(error)) from None
    if stated:
        source += "; stated: " + ", ".join(f"{t} = log-odds {v:+.3f}" for t, v in stated)
    tests = args.tests or None
    # Effects that are a study's own estimates get the warning, unless every searched contrast
    # was stated (the omnibus test uses them all).
    searched = tests or (OMNIBUS_TEST, largest_contrast(effects))
    own = {t for t, _ in stated}
    estimated = any(t not in own for t in searched)  # the omnibus test is never stated
    caveat = None
    if estimated and args.pilot:
        unstated = [t for t in searched if t != OMNIBUS_TEST and t not in own]
        contrast = unstated[0] if unstated else largest_contrast(effects)
        caveat = pilot_caveat(pilot.results, contrast)
    elif estimated and not args.effects:
        caveat = paper_caveat(alpha=args.alpha)
    with tqdm(desc="power", unit="fit") as bar:
        result = power_analysis(
            args.participants or (), args.sims, effects, args.rounds, args.alpha, args.seed,
            target_power=args.target_power, detect_at=args.detect_at, tests=tests,
            source=source, caveat=caveat, jobs=args.jobs, on_fits=bar.update,
            max_participants=args.max_participants,
        )  # fmt: skip
    print(result.summary())
    if len(result.table):
        print()
        print(result.table_markdown())
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "power.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
        (args.out / "power.md").write_text(result.to_markdown())
        result.plot(args.out / "power.png")
        print(f"wrote power.json, power.md and power.png in {args.out}")
    return 0


def run_types(args) -> int:
    from agents.p1_types import load_p1_artefact
    from analysis.data import DataError
    from analysis.types import infer_types, load_turns, plot_posteriors, to_frame
    from corridor import CommandError

    if args.permutations < 0:
        raise CommandError(f"--permutations must be 0 or more, not {args.permutations}")
    extra = {}
    for path in args.p1_artefact:
        try:
            extra[path.stem] = load_p1_artefact(str(path))
        except (OSError, ValueError, KeyError) as error:
            raise CommandError(f"cannot read the P1 artefact {path}: {error}") from None
    try:
        result = infer_types(
            load_turns(args.turns, args.rounds),
            lapse=args.lapse,
            permutations=args.permutations,
            seed=args.seed,
            extra=extra,
        )
    except DataError as error:
        raise CommandError(str(error)) from None
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    csv = args.csv or args.json.with_suffix(".csv")
    to_frame(result).to_csv(csv, index=False)
    figure = plot_posteriors(result, args.figure or args.json.with_suffix(".png"))
    shares = result["share_closest"]
    print(
        f"{len(result['participants'])} participants; closest type: "
        + ", ".join(
            f"{name} {v['count']} ({100 * v['share']:.0f} %, 95 % CI {100 * v['ci95'][0]:.0f}-"
            f"{100 * v['ci95'][1]:.0f} %)"
            for name, v in shares.items()
        )
    )
    print(f"wrote {args.json}, {csv} and {figure}")
    return 0
