"""§6's Highway experiment (`fig:highway-eval`, `fig:te_vs_distance`): a DQN sweep over d.

Each (d, seed) trains a double DQN with reward `eq:highway-reward` + d · r_TE on highway-env,
then plays greedy evaluation episodes on traffic that every agent shares. Each run is written
to ``OUT/highway-runs/`` as soon as it ends, so an interrupted sweep resumes where it stopped
and a finished run is never trained again. The paper prints no numbers, only trends; we test
each trend as the sign of a least-squares slope across every (d, seed) point, with its p.

Training needs the deep-RL extra; reading and rendering finished runs does not.
"""

from __future__ import annotations

import json
import os
import queue
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

from agents.experiments.common import Claim, claims_markdown, figure
from agents.training import json_safe

D_VALUES = (-10.0, -6.0, -2.0, 0.0, 2.0, 6.0, 10.0)
#: The six panels of `fig:highway-eval`, then the mean TE: key, label, unit.
METRICS = (
    ("reward", "episodic reward (no TE term)", ""),
    ("front_gap", "distance to the vehicle in front", "m"),
    ("speed", "ego speed", "m/s"),
    ("speed_diff", "v_target − v_ego", "m/s"),
    ("collision_rate", "collision rate", ""),
    ("right_lane_rate", "right-lane rate", ""),
    ("te", "mean r_TE", ""),
)


class SweepError(ValueError):
    """The output folder holds runs that do not fit the asked sweep."""


@dataclass(frozen=True)
class SweepConfig:
    """What makes a run: every (d, seed) of one sweep shares the rest."""

    d_values: tuple[float, ...] = D_VALUES
    seeds: int = 3
    steps: int = 6_000  # training steps per run
    eval_episodes: int = 10
    env_id: str = "highway-fast-v0"

    def run_config(self) -> dict:
        """Everything a stored run must match to be reused (not the list of d or seeds), as JSON
        reads it back."""
        from agents.deep.dqn import DQNConfig

        dqn = asdict(DQNConfig(steps=self.steps))
        del dqn["te_coefficient"]
        run = {"env": self.env_id, "eval_episodes": self.eval_episodes, "dqn": dqn}
        return json.loads(json.dumps(run))


def run_path(out: Path, d: float, seed: int) -> Path:
    return out / "highway-runs" / f"d{d:+g}-seed{seed}.json"


def train_and_evaluate(config: SweepConfig, d: float, seed: int, path: Path, progress) -> None:
    """One (d, seed): train, evaluate, write ``path`` (atomically, so a kill leaves no half)."""
    os.environ.setdefault(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    )
    from agents.deep import dqn, highway

    start, load_before = time.perf_counter(), os.getloadavg()
    env = highway.make_env(config.env_id)
    dqn_config = dqn.DQNConfig(steps=config.steps, te_coefficient=d)
    agent = dqn.train(env, highway.split_of(env), dqn_config, seed, progress)
    evaluation = highway.evaluate(agent, env, config.eval_episodes)
    progress(config.eval_episodes)
    record = {
        "d": d,
        "seed": seed,
        "config": config.run_config(),
        "training": agent.training,
        **evaluation,
        "wall_seconds": round(time.perf_counter() - start, 1),
        "load_average": {"start": load_before, "end": os.getloadavg()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".part")
    partial.write_text(json.dumps(json_safe(record)) + "\n")
    partial.replace(path)


def _worker(config, d, seed, path, messages):
    train_and_evaluate(config, d, seed, path, messages.put)


def finished_runs(config: SweepConfig, out: Path) -> dict[tuple[float, int], dict]:
    """The runs of this sweep already in ``out``; a run of another configuration is an error."""
    wanted = config.run_config()
    runs = {}
    for d in config.d_values:
        for seed in range(config.seeds):
            path = run_path(out, d, seed)
            if not path.exists():
                continue
            record = json.loads(path.read_text())
            if record["config"] != wanted:
                raise SweepError(
                    f"{path} was trained with another configuration; use another --out "
                    "(or delete that folder's highway-runs/ to retrain)"
                )
            runs[(d, seed)] = record
    return runs


def run(config: SweepConfig, out: Path, workers: int = 2, train: bool = True) -> HighwayResult:
    """Train whatever (d, seed) is missing, ``workers`` at a time, then read every run.

    ``train=False`` reads only the runs already there: a look at a sweep still running.
    """
    start = time.perf_counter()
    done = finished_runs(config, out)
    # Seed by seed, so a sweep stopped early already covers every d.
    todo = [(d, s) for s in range(config.seeds) for d in config.d_values if (d, s) not in done]
    todo = todo if train else []
    per_run = config.steps + config.eval_episodes
    with tqdm(total=per_run * len(todo), desc=f"highway: {len(todo)} runs to train",
              unit="step", disable=None, smoothing=0.05) as bar:  # fmt: skip
        if workers == 1 or len(todo) <= 1:
            for d, seed in todo:
                train_and_evaluate(config, d, seed, run_path(out, d, seed), bar.update)
        else:
            _run_parallel(config, out, todo, workers, bar.update)
    runs = finished_runs(config, out)
    return HighwayResult(config, [runs[key] for key in sorted(runs)], time.perf_counter() - start)


def _run_parallel(config, out, todo, workers, update) -> None:
    """Fresh (spawned) processes, since JAX is not fork-safe; steps come back on a queue."""
    context = get_context("spawn")
    with context.Manager() as manager, ProcessPoolExecutor(workers, mp_context=context) as pool:
        messages = manager.Queue()
        pending = {
            pool.submit(_worker, config, d, seed, run_path(out, d, seed), messages)
            for d, seed in todo
        }
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for future in finished:
                future.result()  # a failed run stops the sweep with its error
            while True:
                try:
                    update(messages.get_nowait())
                except queue.Empty:
                    break


@dataclass
class HighwayResult:
    config: SweepConfig
    runs: list[dict]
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
        rows = []
        for d in sorted({r["d"] for r in self.runs}):
            row = {"d": d, "seeds": sum(r["d"] == d for r in self.runs)}
            for key, *_ in METRICS:
                xs, ys = self.values(key)
                ys = ys[xs == d]
                row[key] = float(ys.mean()) if len(ys) else None
                row[key + "_std"] = float(ys.std(ddof=1)) if len(ys) > 1 else None
            rows.append(row)
        return rows

    def te_distance_slopes(self) -> np.ndarray:
        """Per run: the slope of r_TE on the distance to the nearest vehicle, and its d."""
        out = []
        for r in self.runs:
            points = np.array(r["te_distance"], float)
            points = points[np.isfinite(points).all(axis=1)]
            if len(points) > 2 and np.ptp(points[:, 0]) > 0:
                out.append((r["d"], stats.linregress(points[:, 0], points[:, 1]).slope))
        return np.array(out).reshape(-1, 2)

    def claims(self) -> list[Claim]:
        d_all = None
        neg, pos = (-np.inf, 0.0), (0.0, np.inf)
        checks = [
            ("Pos-TE keeps a shorter gap to the vehicle in front", "front_gap", d_all, -1),
            ("Pos-TE drives faster", "speed", d_all, +1),
            ("Pos-TE matches the others' speed less well (v_target − v_ego falls)",
             "speed_diff", d_all, -1),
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
        claims += [self._flat_reward(), self._reward_peak()]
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
        """Holds when the least-squares slope has ``sign`` and differs from 0 at p < 0.05."""
        if len(np.unique(x)) < 2 or np.ptp(y) == 0:
            return Claim(text, False, f"{what}: too few distinct points, or flat")
        fit = stats.linregress(x, y)
        holds = bool(np.sign(fit.slope) == sign and fit.pvalue < 0.05)
        return Claim(text, holds, f"{what}: slope {fit.slope:+.3g} per unit d "
                                  f"(p = {fit.pvalue:.2g}, n = {len(x)})")  # fmt: skip

    def _flat_reward(self) -> Claim:
        d, y = self.values("reward")
        keep = np.abs(d) <= 2
        text = "The episodic reward is flat for −2 ≤ d ≤ 2"
        if len(np.unique(d[keep])) < 2:
            return Claim(text, False, "fewer than two values of d in −2..2")
        fit = stats.linregress(d[keep], y[keep])
        return Claim(text, bool(fit.pvalue >= 0.05),
                     f"reward on −2 ≤ d ≤ 2: slope {fit.slope:+.3g} per unit d "
                     f"(p = {fit.pvalue:.2g}, "
                     f"n = {keep.sum()}); no slope found is weak evidence of none")  # fmt: skip

    def _reward_peak(self) -> Claim:
        """The reward falls outside −2 ≤ d ≤ 2: a negative d² term of a quadratic fit."""
        d, y = self.values("reward")
        text = "The episodic reward falls for d beyond ±2 (a negative quadratic term)"
        if len(np.unique(d)) < 4:
            return Claim(text, False, "fewer than four values of d")
        x = np.column_stack([np.ones_like(d), d, d**2])
        params, rss, *_ = np.linalg.lstsq(x, y, rcond=None)
        dof = len(y) - 3
        se = np.sqrt(rss[0] / dof * np.linalg.inv(x.T @ x)[2, 2])
        c2 = params[2]
        p2 = 2 * stats.t.sf(abs(c2 / se), dof)
        return Claim(text, bool(c2 < 0 and p2 < 0.05),
                     f"reward ≈ {params[0]:.3g} {params[1]:+.3g} d {c2:+.3g} d² "
                     f"(p of d² = {p2:.2g})")  # fmt: skip

    def to_json(self) -> dict:
        return json_safe({
            "experiment": self.name,
            "labels": ["fig:highway-eval", "fig:te_vs_distance"],
            "config": asdict(self.config) | {"run": self.config.run_config()},
            "invocation_seconds": round(self.invocation_seconds, 1),
            "train_seconds": round(sum(r["wall_seconds"] for r in self.runs), 1),
            "per_d": self.per_d(),
            "claims": [c.to_json() for c in self.claims()],
            "runs": [{k: r[k] for k in ("d", "seed", "metrics", "training", "wall_seconds",
                                         "load_average")} for r in self.runs],
        })  # fmt: skip

    def to_markdown(self) -> str:
        c = self.config
        header = ["d", "seeds"] + [f"{label}" + (f" ({unit})" if unit else "")
                                   for _, label, unit in METRICS]  # fmt: skip
        lines = [
            "# Highway: the TE reward in deep Q-learning (`fig:highway-eval`)",
            "",
            f"{len(self.runs)} runs ({len({r['d'] for r in self.runs})} values of d x up to "
            f"{c.seeds} seeds) on {c.env_id}, three lanes, {c.steps} training steps each; "
            f"each agent evaluated greedily on the same {c.eval_episodes} episodes of traffic. "
            "Mean ± std across seeds. Training took "
            f"{sum(r['wall_seconds'] for r in self.runs) / 60:.0f} min of run time in all.",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
        ]
        for row in self.per_d():
            cells = [f"{row['d']:+g}", str(row["seeds"])]
            for key, *_ in METRICS:
                mean, std = row[key], row[key + "_std"]
                cells.append("–" if mean is None else f"{mean:.3g}"
                             + ("" if std is None else f" ± {std:.2g}"))  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        lines += ["", "## The paper's trends at this scale", "", claims_markdown(self.claims())]
        lines += [
            f"![highway]({self.name}.png)",
            "",
            f"![te vs distance]({self.name}-te-distance.png)",
            "",
        ]
        return "\n".join(lines)

    def write(self, out: Path) -> list[Path]:
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / f"{self.name}.json", out / f"{self.name}.md",
                 out / f"{self.name}.png", out / f"{self.name}-te-distance.png"]  # fmt: skip
        paths[0].write_text(json.dumps(self.to_json(), indent=2, ensure_ascii=False) + "\n")
        paths[1].write_text(self.to_markdown())
        self.draw_metrics(paths[2])
        self.draw_te_distance(paths[3])
        return paths

    def draw_metrics(self, path: Path) -> None:
        """Six panels as `fig:highway-eval`: every seed's point, and a quadratic fit in red."""
        plt = figure()
        fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), dpi=110)
        for ax, (key, label, unit) in zip(axes.flat, METRICS[:6], strict=True):
            d, y = self.values(key)
            ax.scatter(d, y, s=16, color="tab:blue", alpha=0.6, label="one seed")
            levels = np.unique(d)
            ax.plot(levels, [y[d == x].mean() for x in levels], "D", color="black",
                    markersize=4, label="mean")  # fmt: skip
            _quadratic(ax, d, y)
            ax.set_title(label, fontsize=10)
            ax.set_xlabel("TE coefficient d")
            if unit:
                ax.set_ylabel(unit)
            ax.set_xticks(sorted(set(d.tolist())))
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=8)
        fig.suptitle(f"Highway ({self.config.env_id}, {self.config.steps} steps per run, "
                     f"{len(self.runs)} runs): quadratic fits in red", fontsize=11)  # fmt: skip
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


def _quadratic(ax, x, y) -> None:
    """The red least-squares curve: quadratic, or a line where x takes only two values."""
    degree = min(2, len(np.unique(x)) - 1)
    if degree < 1:
        return
    grid = np.linspace(x.min(), x.max(), 100)
    ax.plot(grid, np.polyval(np.polyfit(x, y, degree), grid), color="red", linewidth=1.5)
