"""Sub-commands of the agents package: `train`, `reproduce`, `opponents`."""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.deep import cli as deep_cli
from agents.experiments import NAMES as EXPERIMENT_NAMES
from agents.selfplay import AGENT_TYPES, AgentSpec, TrainConfig
from agents.te import TE_MARGINALS

#: How a social-force baseline predicts a column (TrainConfig.sf_walls): clamped, or literally.
SF_PREDICTIONS = ("clamped", "literal")
SF_TYPES = ("pure_sf", "ipk_sf", "pk_sf")


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {value}")
    return value


_TE_MARGINAL_HELP = ("TE's P−: reachable (Q averaged over reachable opponent histories, SPEC "
                     "§2, default), all (summed over them, divided by every possible history, "
                     "5^(n+1): the paper's margin_Q as written) or flat (uniform, TE = log2 3 − "
                     "H(P+)); docs/reproduction.md")  # fmt: skip


def register(subparsers) -> None:
    train = subparsers.add_parser(
        "train", help="train seeds of one pair in self-play, evaluate, write agents + summary"
    )
    train.add_argument("--p1", required=True, choices=AGENT_TYPES, metavar="TYPE",
                       help=f"P1's type: {', '.join(AGENT_TYPES)}")  # fmt: skip
    train.add_argument("--p2", required=True, choices=AGENT_TYPES, metavar="TYPE",
                       help="P2's type (same choices)")  # fmt: skip
    train.add_argument("--episodes", type=_positive, default=30_000)
    train.add_argument("--seeds", type=_positive, default=6, help="train seeds 0..K-1")
    train.add_argument("--out", type=Path, required=True, help="folder for agents and summary")
    train.add_argument("--history", type=int, default=5, choices=range(1, 6), metavar="N",
                       help="history length n, 1..5 (default 5)")  # fmt: skip
    train.add_argument("--phi1", type=float, help="override P1's TE scale φ")
    train.add_argument("--phi2", type=float, help="override P2's TE scale φ")
    train.add_argument("--eval-episodes", type=_positive, default=TrainConfig.eval_episodes)
    train.add_argument("--te-marginal", choices=TE_MARGINALS, default="reachable",
                       help=_TE_MARGINAL_HELP)  # fmt: skip
    train.add_argument("--sf-predict", choices=SF_PREDICTIONS, default="clamped",
                       help="a social-force seat's predicted columns: clamped at the walls (SPEC, "
                            "default) or literal, x + move as eqs. pureSF and IPKSF read, "
                            "possibly −1 or 5; docs/reproduction.md")  # fmt: skip
    train.set_defaults(run=_train)

    reproduce = subparsers.add_parser("reproduce", help="reproduce a table or figure of the paper")
    names = [*EXPERIMENT_NAMES, "sim-study", "highway", "all"]
    reproduce.add_argument("experiment", choices=names, metavar="EXPERIMENT",
                           help=f"one of: {', '.join(names)}")  # fmt: skip
    reproduce.add_argument("--seeds", type=_positive, help="seeds 0..K-1 (default 6; highway 3)")
    reproduce.add_argument("--episodes", type=_positive, default=30_000,
                           help="training episodes per run (default 30000)")  # fmt: skip
    reproduce.add_argument(
        "--eval-episodes", type=_positive, help="evaluation rounds per run, ε = 0 (default 5000)"
    )
    reproduce.add_argument("--out", type=Path, required=True, help="folder for JSON, MD and PNG")
    reproduce.add_argument("--participants", type=_positive, default=26,
                           help="sim-study: participants per variant (default 26)")  # fmt: skip
    reproduce.add_argument("--rounds", type=_positive, default=100,
                           help="sim-study: rounds per block (default 100)")  # fmt: skip
    reproduce.add_argument("--te-marginal", choices=TE_MARGINALS, nargs="+", default=["reachable"],
                           metavar="READING",
                           help=_TE_MARGINAL_HELP + ". `all` takes several, side by side: the "
                                "first into --out, each other into --out/READING")  # fmt: skip
    deep_cli.add_reproduce_options(reproduce)
    reproduce.set_defaults(run=_reproduce)

    opponents = subparsers.add_parser("opponents", help="the shipped study opponents")
    action = opponents.add_subparsers(dest="action", required=True, metavar="ACTION")
    build = action.add_parser("build", help="regenerate the shipped agents bit for bit")
    build.add_argument("--out", type=Path, help="folder (default: agents/pretrained)")
    build.set_defaults(run=_build_opponents)
    p1_types = action.add_parser(
        "build-p1-types",
        help="regenerate the Pos-/Neg-TE P1 agents trained against each shipped opponent "
        "(the type inference's hypotheses, simulated Pos-/Neg-TE participants)",
    )
    p1_types.set_defaults(run=_build_p1_types)
    verify = action.add_parser("verify", help="check the shipped files against their manifest")
    verify.add_argument("--dir", type=Path, help="folder (default: agents/pretrained)")
    verify.set_defaults(run=_verify_opponents)


def _train(args) -> int:
    from agents.training import train_command
    from corridor import CommandError

    if args.sf_predict != "clamped" and not {args.p1, args.p2} & set(SF_TYPES):
        raise CommandError(f"--sf-predict applies to a social-force seat ({', '.join(SF_TYPES)}); "
                           f"{args.p1} vs. {args.p2} has none")  # fmt: skip
    config = TrainConfig(
        episodes=args.episodes,
        eval_episodes=args.eval_episodes,
        history=args.history,
        te_marginal=args.te_marginal,
        sf_walls=args.sf_predict == "clamped",
    )
    p1 = AgentSpec(args.p1, phi=args.phi1)
    p2 = AgentSpec(args.p2, phi=args.phi2)
    summary = train_command(p1, p2, list(range(args.seeds)), config, args.out)
    mean, std = summary["mean"], summary["std"]
    print(f"{summary['pair']}: {args.seeds} seeds x {args.episodes} episodes -> {args.out}")
    for key in ("srcp_p1", "srcp_p2", "srcl", "cps"):
        print(f"  {key:8s} {mean[key]:.4f} ± {std[key]:.4f}")
    return 0


def _reproduce(args) -> int:
    from corridor import CommandError

    readings = list(dict.fromkeys(args.te_marginal))
    if len(readings) > 1 and args.experiment != "all":
        raise CommandError("several --te-marginal readings run side by side only in "
                           "`reproduce all`")  # fmt: skip
    if args.experiment == "sim-study":
        return _reproduce_sim_study(args)
    if args.experiment == "highway":
        return deep_cli.reproduce(args)
    seeds = args.seeds or 6
    configs = [
        TrainConfig(
            episodes=args.episodes,
            eval_episodes=args.eval_episodes or TrainConfig.eval_episodes,
            te_marginal=reading,
        )
        for reading in readings
    ]
    if args.experiment == "all":
        from agents.experiments.suite import index_markdown, run_all

        for summary in run_all(seeds, configs, args.out):
            print(index_markdown(summary))
        return 0
    from agents.experiments import EXPERIMENTS

    result = EXPERIMENTS[args.experiment](seeds=seeds, config=configs[0])
    paths = result.write(args.out)
    print(result.to_markdown())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _reproduce_sim_study(args) -> int:
    """Not among EXPERIMENTS (and `all`): it starts servers and plays them over HTTP."""
    from bots import sim_study
    from bots.cli import progress_bar
    from bots.driver import SimulationError
    from corridor import CommandError

    if args.te_marginal != ["reachable"]:
        raise CommandError("sim-study plays the shipped opponents: --te-marginal does not apply")

    def progress(total, description):
        return progress_bar(total, description)[1]

    try:
        result = sim_study.run(args.participants, args.rounds, progress=progress)
    except SimulationError as error:
        raise CommandError(str(error)) from None
    paths = result.write(args.out)
    print(result.to_markdown())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _build_opponents(args) -> int:
    from agents import shipped

    manifest = shipped.build(args.out or shipped.PRETRAINED)
    print(f"wrote {len(manifest['artefacts'])} artefacts and manifest.json")
    return 0


def _verify_opponents(args) -> int:
    from agents import shipped
    from corridor import CommandError

    directory = args.dir or shipped.PRETRAINED
    if not (directory / "manifest.json").exists():
        raise CommandError(f"no manifest.json in {directory}")
    problems = shipped.verify(directory)
    if args.dir is None:
        from agents import p1_types

        problems += p1_types.verify()
    if problems:
        raise CommandError("; ".join(problems))
    print(f"all artefacts in {directory} match their manifest hashes")
    return 0


def _build_p1_types(args) -> int:
    from agents import p1_types

    manifest = p1_types.build()
    print(
        f"wrote {len(manifest['artefacts'])} P1 artefacts and manifest.json in {p1_types.DIRECTORY}"
    )
    return 0
