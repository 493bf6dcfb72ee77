"""§6's Highway experiment (`fig:highway-eval`, `fig:te_vs_distance`): a DQN sweep over d.

Each (d, seed) trains a double DQN with reward `eq:highway-reward` + d · r_TE on highway-env,
evaluating it greedily at checkpoints (its learning curve) and at the end, on traffic that
every agent and three baselines (always IDLE, always SLOWER, uniformly random) share. r_TE at
evaluation marginalises over one common pool: the others' part of every observation the
baselines saw, so every agent's r_TE is read against the same p(s). Each run is written to
``OUT/highway-runs/`` as soon as it ends, so an interrupted sweep resumes where it stopped and
a finished run is never trained again; ``shard`` splits a sweep between machines and ``merge``
gathers their folders. The paper prints no numbers, only trends; we test each trend as the
sign of a least-squares slope (or of a quadratic term, where it describes a U) across every
(d, seed) point, with its p.

Training needs the deep-RL extra; reading and rendering finished runs does not.
"""

from __future__ import annotations

import json
import os
import platform
import queue
import shutil
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from importlib import metadata
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

from agents.experiments.common import Claim, claims_markdown, figure
from agents.training import json_safe

D_VALUES = (-10.0, -6.0, -2.0, 0.0, 2.0, 6.0, 10.0)
#: The six panels of `fig:highway-eval`, then the mean TE and the TE term's share: key,
#: label, unit.
METRICS = (
    ("reward", "episodic reward (no TE term)", ""),
    ("front_gap", "distance to the vehicle in front", "m"),
    ("speed", "ego speed", "m/s"),
    ("speed_diff", "v_target − v_ego", "m/s"),
    ("collision_rate", "collision rate", ""),
    ("right_lane_rate", "right-lane rate", ""),
    ("te", "mean r_TE", ""),
    ("te_share", "|d · r_TE| / task reward per step", ""),
)
#: What a learning curve follows at each checkpoint.
CURVE = ("reward", "collision_rate", "speed", "right_lane_rate", "te", "te_share")
BASELINES = ("idle", "slower", "random")
PACKAGES = ("numpy", "jax", "jaxlib", "optax", "gymnasium", "highway-env")
LOG_BIN = 1000  # training steps per row of a run's binned training log
RANDOM_SEEDS = 3  # the random baseline's seeds, whatever the sweep's


class SweepError(ValueError):
    """The output folder holds runs that do not fit the asked sweep."""


@dataclass(frozen=True)
class SweepConfig:
    """What makes a run: every (d, seed) of one sweep shares the rest."""

    d_values: tuple[float, ...] = D_VALUES
    seeds: int = 3
    steps: int = 20_000  # training steps per run (highway-env's recipe)
    eval_episodes: int = 30
    env_id: str = "highway-fast-v0"
    curve_every: int = 5_000  # training steps between the learning curve's evaluations

    def run_config(self) -> dict:
        """Everything a stored run must match to be reused (not the list of d or seeds), as JSON
        reads it back."""
        from agents.deep.dqn import DQNConfig

        dqn = asdict(DQNConfig(steps=self.steps))
        del dqn["te_coefficient"]
        run = {"env": self.env_id, "eval_episodes": self.eval_episodes, "dqn": dqn,
               "curve_every": self.curve_every, "te_pool": "baselines"}  # fmt: skip
        return json.loads(json.dumps(run))

    def baselines_config(self) -> dict:
        return {"env": self.env_id, "eval_episodes": self.eval_episodes}

    def evaluations(self) -> int:
        """Greedy evaluations per run: the learning curve's checkpoints before the last step,
        and the final one (a checkpoint at the last step would repeat it)."""
        return 1 + (self.steps - 1) // self.curve_every

    def runs(self) -> list[tuple[float, int]]:
        """Every (d, seed), seed by seed, so a sweep stopped early already covers every d."""
        return [(d, s) for s in range(self.seeds) for d in self.d_values]


def versions() -> dict:
    """The packages a run's numbers depend on, as installed."""
    found = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def run_path(out: Path, d: float, seed: int) -> Path:
    return out / "highway-runs" / f"d{d:+g}-seed{seed}.json"


def baselines_path(out: Path) -> Path:
    return out / "highway-runs" / "baselines.json"


def pool_path(out: Path) -> Path:
    """The evaluation pool, kept so that a resumed sweep need not replay the baselines (it is
    not needed to report, and replaying them makes it again)."""
    return out / "highway-runs" / "pool.npy"


def _write(path: Path, record: dict) -> None:
    """Atomically, so a kill leaves no half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".part")
    partial.write_text(json.dumps(json_safe(record)) + "\n")
    partial.replace(path)


def play_baselines(config: SweepConfig) -> tuple[dict, np.ndarray]:
    """Every baseline on the common traffic (the random one with RANDOM_SEEDS seeds), and the
    evaluation pool: the others' part of every observation they saw."""
    from agents.deep import highway

    env = highway.make_env(config.env_id)
    split = highway.split_of(env)
    record, seen = {"config": config.baselines_config(), "versions": versions()}, []
    for name in BASELINES:
        runs = []
        for seed in range(RANDOM_SEEDS if name == "random" else 1):
            evaluation, observations = highway.evaluate_baseline(
                name, env, config.eval_episodes, seed
            )
            runs.append({"seed": seed, **{k: evaluation[k] for k in ("metrics", "episodes")}})
            seen.append(observations)
        record[name] = runs
    return record, split.others_of(np.concatenate(seen))


def train_and_evaluate(config: SweepConfig, d: float, seed: int, pool: np.ndarray,
                       progress) -> dict:  # fmt: skip
    """One (d, seed): train with its learning curve, evaluate, return the run's record."""
    os.environ.setdefault(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    )
    from agents.deep import dqn, highway

    start, load_before = time.perf_counter(), os.getloadavg()
    env = highway.make_env(config.env_id)
    eval_env = highway.make_env(config.env_id)  # checkpoints must not disturb training's env
    curve = []

    def checkpoint(step, agent):
        if step == config.steps:
            return  # the final evaluation below is this one
        measured = highway.evaluate(agent, eval_env, config.eval_episodes, pool, d)["metrics"]
        curve.append({"step": step, **{k: measured[k] for k in CURVE}})
        progress(config.eval_episodes)

    dqn_config = dqn.DQNConfig(steps=config.steps, te_coefficient=d)
    every = config.curve_every if config.curve_every < config.steps else 0
    agent = dqn.train(env, highway.split_of(env), dqn_config, seed, progress,
                      checkpoint_every=every, on_checkpoint=checkpoint)  # fmt: skip
    evaluation = highway.evaluate(agent, eval_env, config.eval_episodes, pool, d)
    progress(config.eval_episodes)
    log = agent.training["log"]
    curve.append({"step": config.steps, **{k: evaluation["metrics"][k] for k in CURVE}})
    return {
        "d": d,
        "seed": seed,
        "config": config.run_config(),
        "training": dqn.training_summary(log, d) | {"log": binned_log(log)},
        "curve": curve,
        **evaluation,
        "pool": {"size": len(pool), "checksum": round(float(pool.sum(dtype=np.float64)), 3)},
        "versions": versions(),
        "wall_seconds": round(time.perf_counter() - start, 1),
        "load_average": {"start": load_before, "end": os.getloadavg()},
    }


def binned_log(log: list[list[float]], every: int = LOG_BIN) -> list[dict]:
    """The training log per ``every`` steps: episodes ended, their mean task return, length
    and r_TE."""
    rows = []
    for end in range(every, int(log[-1][0]) + every, every) if log else []:
        inside = [row for row in log if end - every < row[0] <= end]
        if inside:
            _, returns, lengths, te = np.array(inside, float).T
            rows.append({"step": end, "episodes": len(inside), "return": float(returns.mean()),
                         "length": float(lengths.mean()), "te": float(te.mean())})  # fmt: skip
    return rows


def _worker(config, d, seed, pool, messages):
    return train_and_evaluate(config, d, seed, pool, messages.put)


def _read_run(path: Path, wanted: dict) -> dict:
    record = json.loads(path.read_text())
    if record["config"] != wanted:
        raise SweepError(
            f"{path} was trained with another configuration; use another --out "
            "(or delete that folder's highway-runs/ to retrain)"
        )
    return record


def finished_runs(config: SweepConfig, out: Path) -> dict[tuple[float, int], dict]:
    """The runs of this sweep already in ``out``; a run of another configuration is an error."""
    wanted = config.run_config()
    return {
        (d, seed): _read_run(run_path(out, d, seed), wanted)
        for d, seed in config.runs()
        if run_path(out, d, seed).exists()
    }


def read_baselines(config: SweepConfig, out: Path) -> dict | None:
    path = baselines_path(out)
    if not path.exists():
        return None
    record = json.loads(path.read_text())
    if record["config"] != config.baselines_config():
        raise SweepError(f"{path} was played with another configuration; use another --out")
    return record


def parse_shard(text: str) -> tuple[int, int]:
    """'i/N' (1 ≤ i ≤ N) -> (i, N)."""
    try:
        i, n = (int(part) for part in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard takes i/N, e.g. 1/4; got {text!r}") from None
    if not 1 <= i <= n:
        raise ValueError(f"--shard {text}: i must lie in 1..N")
    return i, n


def run(config: SweepConfig, out: Path, workers: int = 2, train: bool = True,
        shard: tuple[int, int] = (1, 1), dask: str | None = None) -> HighwayResult:  # fmt: skip
    """Play the baselines, train whatever (d, seed) is missing, ``workers`` at a time, then read
    every run. ``shard`` (i, N) trains only the i-th of every N runs of the sweep's order, so
    N machines can share a sweep (``merge`` gathers their folders). ``dask`` sends the runs to
    a Dask cluster instead: a scheduler's address, or "local" for ``workers`` processes here.

    ``train=False`` reads only the runs already there: a look at a sweep still running.
    """
    start = time.perf_counter()
    done = finished_runs(config, out)
    i, n = shard
    todo = [key for k, key in enumerate(config.runs()) if k % n == i - 1 and key not in done]
    todo = todo if train else []
    baselines = read_baselines(config, out)
    if train and todo and baselines is not None and pool_path(out).exists():
        pool = np.load(pool_path(out))
    elif train and (todo or baselines is None):
        baselines, pool = play_baselines(config)
        _write(baselines_path(out), baselines)
        np.save(pool_path(out), pool)
    per_run = config.steps + config.eval_episodes * config.evaluations()
    with tqdm(total=per_run * len(todo), desc=f"highway: {len(todo)} runs to train",
              unit="step", disable=False, smoothing=0.05,
              mininterval=1 if sys.stderr.isatty() else 60) as bar:  # fmt: skip

        def wrote(d, seed, record):
            _write(run_path(out, d, seed), record)
            bar.write(_finished_line(record), file=sys.stderr)

        if dask and todo:
            _run_dask(config, todo, pool, dask, workers, wrote, lambda: bar.update(per_run))
        elif workers == 1 or len(todo) <= 1:
            for d, seed in todo:
                wrote(d, seed, train_and_evaluate(config, d, seed, pool, bar.update))
        else:
            _run_parallel(config, todo, pool, workers, wrote, bar.update)
    runs = finished_runs(config, out)
    return HighwayResult(config, [runs[key] for key in sorted(runs)], baselines,
                         time.perf_counter() - start)  # fmt: skip


def _finished_line(record: dict) -> str:
    """One line for the log when a run is written: a sweep's progress readable in a file."""
    m = record["metrics"]
    return (f"run d = {record['d']:+g}, seed {record['seed']}: {record['wall_seconds']:.0f} s; "
            f"reward {m['reward']:.2f}, collisions {m['collision_rate']:.2f}, "
            f"speed {m['speed']:.1f}, mean r_TE {m['te']:.3g}")  # fmt: skip


def _run_parallel(config, todo, pool, workers, wrote, update) -> None:
    """Fresh (spawned) processes, since JAX is not fork-safe; steps come back on a queue."""
    context = get_context("spawn")
    with context.Manager() as manager, ProcessPoolExecutor(workers, mp_context=context) as pool_:
        messages = manager.Queue()
        pending = {
            pool_.submit(_worker, config, d, seed, pool, messages): (d, seed) for d, seed in todo
        }
        while pending:
            finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                wrote(*pending.pop(future), future.result())
            while True:
                try:
                    update(messages.get_nowait())
                except queue.Empty:
                    break


def _silent(steps: int) -> None:
    """A run's progress on a cluster: not reported back step by step."""


def _run_dask(config, todo, pool, address, workers, wrote, finished) -> None:
    """Each (d, seed) a task on a Dask cluster (the optional extra ``cluster``). The records
    come back here and are written as they arrive, so workers need no shared file system,
    only the project installed with its ``drl`` extra."""
    from distributed import Client, LocalCluster, as_completed

    cluster = (LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None)
               if address == "local" else None)  # fmt: skip
    with Client(cluster or address) as client:
        shared = client.scatter(pool, broadcast=True)
        futures = {client.submit(train_and_evaluate, config, d, seed, shared, _silent,
                                 key=f"highway-d{d:+g}-seed{seed}", pure=False): (d, seed)
                   for d, seed in todo}  # fmt: skip
        for future in as_completed(futures):
            wrote(*futures[future], future.result())
            finished()
    if cluster:
        cluster.close()


def merge(config: SweepConfig, sources: list[Path], out: Path) -> HighwayResult:
    """Gather the run files of shards (each folder an --out of ``run``) into ``out``; a run
    found twice must be the same run, and every run must be of this sweep's configuration."""
    start = time.perf_counter()
    wanted = config.run_config()
    for source in sources:
        if not (source / "highway-runs").is_dir():
            raise SweepError(f"{source} holds no highway-runs/ folder")
        found = read_baselines(config, source)
        if found and read_baselines(config, out) is None:
            _write(baselines_path(out), found)
        for d, seed in config.runs():
            path, target = run_path(source, d, seed), run_path(out, d, seed)
            if not path.exists() or path.resolve() == target.resolve():
                continue
            record = _read_run(path, wanted)
            if target.exists():
                if json.loads(target.read_text())["metrics"] != record["metrics"]:
                    raise SweepError(f"{path} and {target} are different runs of the same "
                                     "(d, seed)")  # fmt: skip
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
    runs = finished_runs(config, out)
    return HighwayResult(config, [runs[key] for key in sorted(runs)],
                         read_baselines(config, out), time.perf_counter() - start)  # fmt: skip


def _summary(runs: list[dict]) -> dict:
    """Mean and std across runs (seeds) of every metric: a row of the table."""
    row = {"seeds": len(runs)}
    for key, *_ in METRICS:
        ys = np.array([r["metrics"][key] for r in runs], float)
        ys = ys[np.isfinite(ys)]
        row[key] = float(ys.mean()) if len(ys) else None
        row[key + "_std"] = float(ys.std(ddof=1)) if len(ys) > 1 else None
    return row


@dataclass
class HighwayResult:
    config: SweepConfig
    runs: list[dict]
    baselines: dict | None
    invocation_seconds: float  # of this invocation (runs trained before it cost nothing)
    name: str = field(default="highway")

    def values(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(d, metric) of every run with a finite value."""
        d = np.array([r["d"] for r in self.runs], float)
        y = np.array([np.nan if r["metrics"][key] is None else r["metrics"][key]
                      for r in self.runs], float)  # fmt: skip
        keep = np.isfinite(y)
        return d[keep], y[keep]

    def per_d(self) -> list[dict]:
        ds = sorted({r["d"] for r in self.runs})
        return [{"d": d} | _summary([r for r in self.runs if r["d"] == d]) for d in ds]

    def baseline_rows(self) -> dict[str, dict]:
        """Each baseline's row, with the same keys as a row of ``per_d`` but d."""
        if not self.baselines:
            return {}
        return {name: _summary(self.baselines[name]) for name in BASELINES}

    def against(self, baseline: str = "idle") -> list[dict]:
        """Per d: the mean per-episode difference from ``baseline`` on the same episodes (each
        episode's value averaged over seeds first), with a paired t-test's p over episodes."""
        if not self.baselines:
            return []
        reference = self.baselines[baseline][0]["episodes"]
        return [self._paired(d, reference) for d in sorted({r["d"] for r in self.runs})]

    def against_d(self, reference: float = 0.0) -> list[dict]:
        """Per d other than ``reference``: as ``against``, but the reference is d = ``reference``'s
        agents on the same episodes (their per-episode mean over seeds). A within-traffic test of
        the paper's "Pos-TE collides more" and "the reward falls": with one seed it compares
        two agents, not the spread of agents a d trains. Empty without a run at ``reference``."""
        if not any(r["d"] == reference for r in self.runs):
            return []
        ours = self._episodes(reference)
        return [self._paired(d, ours) for d in sorted({r["d"] for r in self.runs})
                if d != reference]  # fmt: skip

    def _episodes(self, d: float) -> dict[str, np.ndarray]:
        """d's per-episode reward and collision, each episode's mean over seeds."""
        mine = [r for r in self.runs if r["d"] == d]
        return {key: np.mean([r["episodes"][key] for r in mine], axis=0)
                for key in ("reward", "crashed")}  # fmt: skip

    def _paired(self, d: float, reference: dict) -> dict:
        row, ours = {"d": d}, self._episodes(d)
        for key, column in (("reward", "reward"), ("crashed", "collisions")):
            theirs = np.asarray(reference[key], float)
            diff = ours[key] - theirs
            p = stats.ttest_rel(ours[key], theirs).pvalue if np.ptp(diff) else np.nan
            row[column], row[column + "_p"] = float(diff.mean()), float(p)
        return row

    def te_distance_slopes(self) -> np.ndarray:
        """Per run: the slope of r_TE on the distance to the nearest vehicle, and its d."""
        out = []
        for r in self.runs:
            points = np.array(r["te_distance"], float)
            points = points[np.isfinite(points).all(axis=1)]
            if len(points) > 2 and np.ptp(points[:, 0]) > 0 and np.ptp(points[:, 1]) > 0:
                out.append((r["d"], stats.linregress(points[:, 0], points[:, 1]).slope))
        return np.array(out).reshape(-1, 2)

    def claims(self) -> list[Claim]:
        d_all = None
        neg, pos = (-np.inf, 0.0), (0.0, np.inf)
        checks = [
            ("Pos-TE keeps a shorter gap to the vehicle in front", "front_gap", d_all, -1),
            ("Pos-TE drives faster, so matches the others' speed less well (v_target − v_ego "
             "is 25 − speed: the same test)", "speed", d_all, +1),
            ("Pos-TE collides more", "collision_rate", d_all, +1),
            ("Pos-TE uses the right lane less", "right_lane_rate", d_all, -1),
            ("Neg-TE is more conservative: slower as d falls below 0", "speed", neg, +1),
            ("Neg-TE is more conservative: a larger front gap as d falls below 0",
             "front_gap", neg, -1),
            ("(not a claim of the paper) the TE term raises the TE it rewards", "te", d_all, +1),
            ("The reward falls as d rises above 0 (faster than below 0)", "reward", pos, -1),
            ("The reward falls as d falls below 0", "reward", neg, +1),
        ]  # fmt: skip
        claims = [self._trend(text, key, span, sign) for text, key, span, sign in checks]
        claims += [
            self._flat_reward(),
            self._u_shape("The episodic reward falls for d beyond ±2 (a negative quadratic term)",
                          "reward", -1),
            self._u_shape("The collision rate is U-shaped: it rises again for d < −4 (a positive "
                          "quadratic term)", "collision_rate", +1),
            self._u_shape("The right-lane rate falls again for d < −4 (a negative quadratic term)",
                          "right_lane_rate", -1),
        ]  # fmt: skip
        slopes = self.te_distance_slopes()
        if len(slopes) > 2:
            t = stats.ttest_1samp(slopes[:, 1], 0.0)
            claims.append(Claim(
                "TE is higher when the gap to the other vehicles is short (`fig:te_vs_distance`)",
                bool(t.statistic < 0 and t.pvalue < 0.05),
                f"slope of r_TE on distance, mean over {len(slopes)} runs "
                f"{slopes[:, 1].mean():+.3g} (t-test p = {t.pvalue:.2g})",
            ))  # fmt: skip
            claims.append(self._fit_claim(
                "Positive d amplifies it (the TE-distance slope falls as d rises)",
                slopes[:, 0], slopes[:, 1], -1, "TE-distance slope"))  # fmt: skip
        return claims

    def _trend(self, text, key, span, sign) -> Claim:
        d, y = self.values(key)
        if span is not None:
            keep = (d >= span[0]) & (d <= span[1])
            d, y = d[keep], y[keep]
        return self._fit_claim(text, d, y, sign, key)

    @staticmethod
    def _fit_claim(text, x, y, sign, what) -> Claim:
        """Holds when the least-squares slope has ``sign`` and differs from 0 at p < 0.05; not
        tested (None) on fewer than 3 points, where a line fits exactly and scipy's p is 0."""
        if len(x) < 3 or len(np.unique(x)) < 2:
            return Claim(text, None, f"{what}: {len(x)} points over {len(np.unique(x))} values "
                                     "of d, too few to test a slope")  # fmt: skip
        if np.ptp(y) == 0:
            return Claim(text, False, f"{what}: the same at every d")
        fit = stats.linregress(x, y)
        holds = bool(np.sign(fit.slope) == sign and fit.pvalue < 0.05)
        return Claim(text, holds, f"{what}: slope {fit.slope:+.3g} per unit d "
                                  f"(p = {fit.pvalue:.2g}, n = {len(x)})")  # fmt: skip

    def _flat_reward(self) -> Claim:
        d, y = self.values("reward")
        keep = np.abs(d) <= 2
        text = "The episodic reward is flat for −2 ≤ d ≤ 2"
        if len(np.unique(d[keep])) < 2 or keep.sum() < 3:
            return Claim(text, None, f"{keep.sum()} runs over {len(np.unique(d[keep]))} values "
                                     "of d in −2..2, too few to test a slope")  # fmt: skip
        fit = stats.linregress(d[keep], y[keep])
        return Claim(text, bool(fit.pvalue >= 0.05),
                     f"reward on −2 ≤ d ≤ 2: slope {fit.slope:+.3g} per unit d "
                     f"(p = {fit.pvalue:.2g}, "
                     f"n = {keep.sum()}); no slope found is weak evidence of none")  # fmt: skip

    def _u_shape(self, text: str, key: str, sign: int) -> Claim:
        """Holds when the d² term of a least-squares quadratic has ``sign`` at p < 0.05."""
        d, y = self.values(key)
        if len(np.unique(d)) < 4:
            return Claim(text, None, f"{len(np.unique(d))} values of d, fewer than the four "
                                     "a quadratic term needs to be tested")  # fmt: skip
        x = np.column_stack([np.ones_like(d), d, d**2])
        params, rss, *_ = np.linalg.lstsq(x, y, rcond=None)
        dof = len(y) - 3
        if not len(rss) or rss[0] == 0:
            return Claim(text, None, f"{key}: a perfect fit, no test")
        se = np.sqrt(rss[0] / dof * np.linalg.inv(x.T @ x)[2, 2])
        c2 = params[2]
        p2 = 2 * stats.t.sf(abs(c2 / se), dof)
        return Claim(text, bool(np.sign(c2) == sign and p2 < 0.05),
                     f"{key} ≈ {params[0]:.3g} {params[1]:+.3g} d {c2:+.3g} d² "
                     f"(p of d² = {p2:.2g})")  # fmt: skip

    def to_json(self) -> dict:
        return json_safe({
            "experiment": self.name,
            "labels": ["fig:highway-eval", "fig:te_vs_distance"],
            "config": asdict(self.config) | {"run": self.config.run_config()},
            "invocation_seconds": round(self.invocation_seconds, 1),
            "train_seconds": round(sum(r["wall_seconds"] for r in self.runs), 1),
            "per_d": self.per_d(),
            "baselines": self.baseline_rows(),
            "against_idle": self.against("idle"),
            "against_d0": self.against_d(0.0),
            "training_te_share": self.training_shares(),
            "claims": [c.to_json() for c in self.claims()],
            "versions": self.versions(),
            "runs": [{k: r[k] for k in ("d", "seed", "metrics", "training", "curve",
                                        "wall_seconds", "load_average")} for r in self.runs],
        })  # fmt: skip

    def versions(self) -> list[dict]:
        """The distinct package versions the runs were made with (one, unless mixed)."""
        seen = {json.dumps(r["versions"], sort_keys=True) for r in self.runs}
        return [json.loads(v) for v in sorted(seen)]

    def training_shares(self) -> list[dict]:
        """Per d: mean r_TE and the TE term's share of the reward in training (every episode,
        ε-greedy) beside the greedy evaluation's."""
        rows = []
        for row in self.per_d():
            mine = [r for r in self.runs if r["d"] == row["d"]]
            rows.append({
                "d": row["d"],
                "training_te": float(np.mean([r["training"]["mean_te"] for r in mine])),
                "training_te_share": float(np.mean([r["training"]["te_share"] for r in mine])),
                "greedy_te": row["te"],
                "greedy_te_share": row["te_share"],
            })  # fmt: skip
        return rows

    def to_markdown(self) -> str:
        c = self.config
        header = ["policy", "seeds"] + [f"{label}" + (f" ({unit})" if unit else "")
                                        for _, label, unit in METRICS]  # fmt: skip
        lines = [
            "# Highway: the TE reward in deep Q-learning (`fig:highway-eval`)",
            "",
            f"{len(self.runs)} runs ({len({r['d'] for r in self.runs})} values of d x up to "
            f"{c.seeds} seeds) on {c.env_id}, three lanes, {c.steps} training steps each; "
            f"each agent evaluated greedily on the same {c.eval_episodes} episodes of traffic "
            "as the three baselines below it. Mean ± std across seeds (the random baseline: "
            "across its seeds). r_TE is read against one pool for every agent: the others' "
            "part of every observation the baselines saw. Training took "
            f"{sum(r['wall_seconds'] for r in self.runs) / 60:.0f} min of run time in all.",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        named = [(f"d = {row['d']:+g}", row) for row in self.per_d()]
        named += [(name.upper(), row) for name, row in self.baseline_rows().items()]
        for label, row in named:
            cells = [label, str(row["seeds"])]
            for key, *_ in METRICS:
                mean, std = row[key], row[key + "_std"]
                cells.append("–" if mean is None else f"{mean:.3g}"
                             + ("" if std is None else f" ± {std:.2g}"))  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        if self.baselines:
            lines += ["", "## Against always-IDLE, on the same episodes", "",
                      "Each episode's value averaged over the seeds of a d, minus IDLE's on that "
                      "episode; p of a paired t-test over the episodes.", "",
                      "| d | reward − IDLE's | p | collisions − IDLE's | p |",
                      "|---|---|---|---|---|"]  # fmt: skip
            for row in self.against("idle"):
                lines.append(f"| {row['d']:+g} | {row['reward']:+.3g} | {row['reward_p']:.2g} | "
                             f"{row['collisions']:+.3g} | {row['collisions_p']:.2g} |")  # fmt: skip
        if self.against_d(0.0):
            lines += ["", "## Against d = 0, on the same episodes", "",
                      "As above, with d = 0's agents in IDLE's place: does the TE term change "
                      "what an agent does on the same traffic? (With one seed per d this compares "
                      "single agents; the seed-to-seed spread is not in the p.)", "",
                      "| d | reward − d = 0's | p | collisions − d = 0's | p |",
                      "|---|---|---|---|---|"]  # fmt: skip
            for row in self.against_d(0.0):
                lines.append(f"| {row['d']:+g} | {row['reward']:+.3g} | {row['reward_p']:.2g} | "
                             f"{row['collisions']:+.3g} | {row['collisions_p']:.2g} |")  # fmt: skip
        lines += ["", "## The TE term's share of the reward", "",
                  "Mean |d · r_TE| per step over the mean task reward per step: in training (every "
                  "episode, ε-greedy, r_TE from the buffer's samples) and in the greedy "
                  "evaluation (the common pool).", "",
                  "| d | mean r_TE, training | share, training | mean r_TE, greedy | "
                  "share, greedy |", "|---|---|---|---|---|"]  # fmt: skip
        for row in self.training_shares():
            lines.append(f"| {row['d']:+g} | {row['training_te']:.3g} | "
                         f"{row['training_te_share']:.3g} | {row['greedy_te']:.3g} | "
                         f"{row['greedy_te_share']:.3g} |")  # fmt: skip
        lines += ["", "## The paper's trends at this scale", "", claims_markdown(self.claims())]
        lines += [f"![highway]({self.name}.png)", "",
                  f"![learning curves]({self.name}-curves.png)", "",
                  f"![te vs distance]({self.name}-te-distance.png)", ""]  # fmt: skip
        return "\n".join(lines)

    def write(self, out: Path) -> list[Path]:
        out.mkdir(parents=True, exist_ok=True)
        tails = (".json", ".md", ".png", "-curves.png", "-te-distance.png")
        paths = [out / f"{self.name}{tail}" for tail in tails]
        paths[0].write_text(json.dumps(self.to_json(), indent=2, ensure_ascii=False) + "\n")
        paths[1].write_text(self.to_markdown())
        self.draw_metrics(paths[2])
        self.draw_curves(paths[3])
        self.draw_te_distance(paths[4])
        return paths

    def _draw_baselines(self, ax, key) -> None:
        styles = {"idle": ("tab:green", "--"), "slower": ("tab:orange", ":"),
                  "random": ("tab:gray", "-.")}  # fmt: skip
        for name, row in self.baseline_rows().items():
            if row[key] is not None:
                color, style = styles[name]
                ax.axhline(row[key], color=color, linestyle=style, linewidth=1.2,
                           label=name.upper())  # fmt: skip

    def draw_metrics(self, path: Path) -> None:
        """Six panels as `fig:highway-eval`: every seed's point, a quadratic fit in red, and
        the baselines as horizontal lines."""
        plt = figure()
        fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), dpi=110)
        for ax, (key, label, unit) in zip(axes.flat, METRICS[:6], strict=True):
            d, y = self.values(key)
            ax.scatter(d, y, s=16, color="tab:blue", alpha=0.6, label="one seed")
            levels = np.unique(d)
            ax.plot(levels, [y[d == x].mean() for x in levels], "D", color="black",
                    markersize=4, label="mean")  # fmt: skip
            _quadratic(ax, d, y)
            self._draw_baselines(ax, key)
            ax.set_title(label, fontsize=10)
            ax.set_xlabel("TE coefficient d")
            if unit:
                ax.set_ylabel(unit)
            ax.set_xticks(sorted(set(d.tolist())))
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"Highway ({self.config.env_id}, {self.config.steps} steps per run, "
                     f"{len(self.runs)} runs): least-squares fits in red (quadratic on 4+ values "
                     "of d, else a line), baselines as lines",
                     fontsize=11)  # fmt: skip
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    def draw_curves(self, path: Path) -> None:
        """Learning curves: each d's mean over seeds at every checkpoint, baselines as lines."""
        plt = figure()
        keys = ("reward", "collision_rate", "speed", "te")
        fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.6), dpi=110)
        ds = sorted({r["d"] for r in self.runs})
        colors = plt.get_cmap("coolwarm")(np.linspace(0, 1, max(2, len(ds))))
        for ax, key in zip(axes, keys, strict=True):
            for d, color in zip(ds, colors, strict=False):
                curves = [r["curve"] for r in self.runs if r["d"] == d]
                steps = sorted({p["step"] for c in curves for p in c})
                means = [np.mean([p[key] for c in curves for p in c if p["step"] == s])
                         for s in steps]  # fmt: skip
                ax.plot(steps, means, "o-", color=color, markersize=3, label=f"d = {d:+g}")
            self._draw_baselines(ax, key)
            ax.set_title(dict((k, label) for k, label, _ in METRICS)[key], fontsize=10)
            ax.set_xlabel("training steps")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle("Learning curves: greedy evaluation on the common episodes, mean over seeds",
                     fontsize=11)  # fmt: skip
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)

    def draw_te_distance(self, path: Path) -> None:
        """`fig:te_vs_distance`: r_TE against the nearest vehicle's distance, five values of d."""
        plt = figure()
        ds = sorted({r["d"] for r in self.runs})
        shown = [ds[i] for i in sorted({round(i) for i in np.linspace(0, len(ds) - 1, 5)})]
        fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.4), dpi=110,
                                 sharey=True, squeeze=False)  # fmt: skip
        rng = np.random.default_rng(0)
        for ax, d in zip(axes[0], shown, strict=True):
            points = np.concatenate([np.array(r["te_distance"], float).reshape(-1, 2)
                                     for r in self.runs if r["d"] == d])  # fmt: skip
            points = points[np.isfinite(points).all(axis=1)]
            half = points[rng.random(len(points)) < 0.5]  # half of the points, as the paper
            ax.scatter(half[:, 0], half[:, 1], s=5, color="tab:blue", alpha=0.4)
            _quadratic(ax, points[:, 0], points[:, 1])
            ax.set_title(f"d = {d:g}", fontsize=10)
            ax.set_xlabel("distance to nearest vehicle\n(observation units)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("r_TE (normalised)")
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)


def fit_degree(x) -> int:
    """The red curve's degree: quadratic on 4 or more distinct x, else a line (a quadratic
    through 3 values would pass through their means exactly and read as a trend); 0 for none."""
    distinct = len(np.unique(x))
    return 2 if distinct >= 4 else 1 if distinct >= 2 else 0


def _quadratic(ax, x, y) -> None:
    """The red least-squares curve (``fit_degree``)."""
    degree = fit_degree(x)
    if degree < 1:
        return
    grid = np.linspace(x.min(), x.max(), 100)
    ax.plot(grid, np.polyval(np.polyfit(x, y, degree), grid), color="red", linewidth=1.5)
