"""`corridor reproduce highway`: its options and its run (the sweep of `fig:highway-eval`).

Kept apart from ``agents.cli`` so that command stays light: nothing here imports the deep-RL
extra until the highway experiment is asked for.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

EXTRA = ("jax", "optax", "gymnasium", "highway_env")


def _d_values(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from None
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"a value of d repeats: {text!r}")
    return values


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {value}")
    return value


def _shard(text: str) -> tuple[int, int]:
    from agents.experiments.highway import parse_shard

    try:
        return parse_shard(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_reproduce_options(reproduce: argparse.ArgumentParser) -> None:
    """highway's own options (it reads --seeds and --eval-episodes too: default 3 and 30)."""
    add = reproduce.add_argument
    add("--d", type=_d_values, metavar="D,D,...",
        help="highway: TE coefficients (default -10,-6,-2,0,2,6,10)")  # fmt: skip
    add("--steps", type=_positive, help="highway: training steps per run (default 20000)")
    add("--curve-every", type=_positive, metavar="STEPS",
        help="highway: training steps between learning-curve evaluations "
             "(default 5000)")  # fmt: skip
    add("--env", default="highway-fast-v0", metavar="ID",
        help="highway: highway-env id (default highway-fast-v0)")  # fmt: skip
    add("--workers", type=_positive, default=2, help="highway: runs trained at once (default 2)")
    add("--no-train", action="store_true",
        help="highway: report on the runs already in --out, train none")  # fmt: skip
    add("--shard", type=_shard, default=(1, 1), metavar="I/N",
        help="highway: train only the I-th of every N runs (N machines share a sweep; "
             "gather their --out folders with --merge)")  # fmt: skip
    add("--merge", type=Path, nargs="+", metavar="DIR",
        help="highway: copy the runs of these --out folders (shards) into --out, "
             "and report")  # fmt: skip
    add("--dask", metavar="ADDRESS",
        help="highway: train on a Dask cluster (a scheduler's address, or 'local' for --workers "
             "processes here); needs the extra: pip install -e '.[cluster]'")  # fmt: skip
    # So that `--d -10,-6,0` reads as a value, not as an option (argparse only knows "-10").
    reproduce._negative_number_matcher = re.compile(r"^-\d[\d.,-]*$")


def reproduce(args) -> int:
    from corridor import CommandError

    missing = [name for name in EXTRA if importlib.util.find_spec(name) is None]
    if missing:
        raise CommandError(f"reproduce highway needs the deep-RL extra ({', '.join(missing)} "
                           "missing): pip install -e '.[drl]', or make drl")  # fmt: skip
    import gymnasium
    import highway_env  # noqa: F401  (registers the highway-* environments)

    from agents.experiments import highway

    if args.te_marginal != ["reachable"]:
        raise CommandError(
            "highway's r_TE is the Monte-Carlo marginal: --te-marginal does not apply"
        )
    if not args.env.startswith("highway") or args.env not in gymnasium.envs.registry:
        raise CommandError(f"--env {args.env}: not a highway-env task (try highway-fast-v0 or "
                           "highway-v0)")  # fmt: skip
    defaults = highway.SweepConfig()
    config = highway.SweepConfig(
        d_values=args.d or defaults.d_values,
        seeds=args.seeds or defaults.seeds,
        steps=args.steps or defaults.steps,
        eval_episodes=args.eval_episodes or defaults.eval_episodes,
        env_id=args.env,
        curve_every=args.curve_every or defaults.curve_every,
    )
    if args.dask and importlib.util.find_spec("distributed") is None:
        raise CommandError("--dask needs the cluster extra (distributed missing): "
                           "pip install -e '.[cluster]'")  # fmt: skip
    sharded = args.shard != (1, 1)
    if sharded and args.merge:
        raise CommandError("--shard trains a part of a sweep, --merge gathers parts: not both")
    try:
        if args.merge:
            result = highway.merge(config, args.merge, args.out)
        else:
            result = highway.run(config, args.out, workers=args.workers,
                                 train=not args.no_train, shard=args.shard,
                                 dask=args.dask)  # fmt: skip
    except highway.SweepError as error:
        raise CommandError(str(error)) from None
    if not result.runs:
        raise CommandError(f"no finished runs of this sweep in {args.out}")
    if sharded:
        i, n = args.shard
        print(f"shard {i}/{n}: {len(result.runs)} runs of the sweep in {args.out}; gather the "
              f"shards with: corridor reproduce highway --merge DIR... --out OUT")  # fmt: skip
        return 0
    paths = result.write(args.out)
    print(result.to_markdown())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
