"""The sweep's verdicts on made-up runs whose trends are known, so a flipped sign shows."""

import json

import numpy as np
import pytest
from scipy import stats

from agents.experiments.highway import D_VALUES, HighwayResult, SweepConfig, fit_degree

EPISODES = 8


def metrics(rng, d, speed_slope):
    speed = 25 + speed_slope * d + rng.normal(0, 0.1)
    return {
        "reward": 10 - 0.05 * d**2 + rng.normal(0, 0.05),
        "front_gap": 40 - d + rng.normal(0, 0.5),
        "speed": speed,
        "speed_diff": 25 - speed,
        "collision_rate": 0.3 + 0.02 * d + 0.002 * d**2 + rng.normal(0, 0.01),
        "right_lane_rate": 0.5 - 0.02 * d - 0.002 * d**2 + rng.normal(0, 0.01),
        "te": 0.001 * d + rng.normal(0, 1e-4),
        "te_share": abs(0.001 * d**2) / 0.4,
    }


def made_up_runs(speed_slope=0.2, seeds=3):
    """Runs that follow every trend the paper states (speed rises with d unless told)."""
    rng = np.random.default_rng(0)
    runs = []
    for seed in range(seeds):
        for d in D_VALUES:
            distance = rng.uniform(0.05, 0.5, 60)
            te = -0.5 * distance * (1 + 0.05 * d) + rng.normal(0, 0.01, 60)
            episodes = {"reward": (12 - 0.05 * d**2 + rng.normal(0, 1, EPISODES)).tolist(),
                        "crashed": (rng.random(EPISODES) < 0.2).astype(float).tolist()}  # fmt: skip
            runs.append({"d": d, "seed": seed, "metrics": metrics(rng, d, speed_slope),
                         "episodes": episodes, "training": {"mean_te": 0.001 * d,
                                                            "te_share": 0.0025 * abs(d)},
                         "curve": [{"step": s, "reward": s / 1000, "collision_rate": 0.5,
                                    "speed": 25.0, "te": 0.0} for s in (500, 1000)],
                         "te_distance": np.column_stack([distance, te]).tolist(),
                         "versions": {"highway-env": "1.12.2"},
                "wall_seconds": 1.0, "load_average": {}})  # fmt: skip
    return runs


def made_up_baselines():
    rng = np.random.default_rng(1)
    idle = {"reward": [8.0] * EPISODES, "crashed": [1.0, 0.0] * (EPISODES // 2)}
    return {
        name: [
            {
                "seed": 0,
                "metrics": metrics(rng, 0, 0) | {"te": 0.0, "te_share": 0.0},
                "episodes": idle,
            }
        ]
        for name in ("idle", "slower", "random")
    }


def verdicts(runs):
    result = HighwayResult(SweepConfig(), runs, None, 0.0)
    return {c.claim: c.holds for c in result.claims()}


def test_every_stated_trend_holds_on_runs_made_to_follow_them():
    held = verdicts(made_up_runs())
    assert len(held) == 15 and all(held.values()), [k for k, v in held.items() if not v]


def test_a_reversed_trend_fails_and_only_its_own_claims_do():
    held = verdicts(made_up_runs(speed_slope=-0.2))
    failed = {k for k, v in held.items() if not v}
    assert failed == {
        "Pos-TE drives faster, so matches the others' speed less well (v_target − v_ego is 25 "
        "− speed: the same test)",
        "Neg-TE is more conservative: slower as d falls below 0",
    }


def test_a_straight_line_is_no_u_shape():
    runs = made_up_runs()
    for run in runs:  # collisions rise with d, with no curvature
        run["metrics"]["collision_rate"] = 0.3 + 0.02 * run["d"] + 0.001 * (run["seed"] - 1)
    held = verdicts(runs)
    assert not held["The collision rate is U-shaped: it rises again for d < −4 (a positive "
                    "quadratic term)"]  # fmt: skip
    assert held["Pos-TE collides more"]


def test_per_d_means_baselines_with_the_same_keys_and_the_paired_comparison(tmp_path):
    runs = made_up_runs()
    result = HighwayResult(SweepConfig(), runs, made_up_baselines(), 0.0)
    row = result.per_d()[0]
    speeds = [r["metrics"]["speed"] for r in runs if r["d"] == -10]
    assert row["d"] == -10 and row["seeds"] == 3
    assert row["speed"] == pytest.approx(np.mean(speeds))
    assert row["speed_std"] == pytest.approx(np.std(speeds, ddof=1))
    baselines = result.baseline_rows()
    assert list(baselines) == ["idle", "slower", "random"]
    assert all(set(b) == set(row) - {"d"} for b in baselines.values())
    assert baselines["idle"]["seeds"] == 1 and baselines["idle"]["reward_std"] is None
    zero = next(r for r in result.against("idle") if r["d"] == 0)
    ours = np.mean([r["episodes"]["reward"] for r in runs if r["d"] == 0], axis=0)
    assert zero["reward"] == pytest.approx(ours.mean() - 8.0)
    assert zero["reward_p"] < 0.05  # made up to beat IDLE by about 4 per episode
    shares = {r["d"]: r["training_te_share"] for r in result.training_shares()}
    assert shares[10.0] == pytest.approx(0.025)
    names = [p.name for p in result.write(tmp_path)]
    assert names == ["highway.json", "highway.md", "highway.png", "highway-curves.png",
                     "highway-te-distance.png"]  # fmt: skip
    page = (tmp_path / "highway.md").read_text()
    assert "| d = -10 | 3 |" in page and "| IDLE | 1 |" in page


def test_against_d0_pairs_each_d_with_d0_on_the_same_episodes(tmp_path):
    runs = made_up_runs()
    crashes = {0.0: [0.0, 0.0, 1.0, 0.0] * 2, 10.0: [1.0, 0.0, 1.0, 1.0] * 2}
    for run in runs:  # every seed alike, so the per-episode mean over seeds is these
        if run["d"] in crashes:
            run["episodes"]["crashed"] = crashes[run["d"]]
    result = HighwayResult(SweepConfig(), runs, made_up_baselines(), 0.0)
    rows = {row["d"]: row for row in result.against_d(0.0)}
    assert 0.0 not in rows and set(rows) == set(D_VALUES) - {0}
    assert rows[10.0]["collisions"] == pytest.approx(0.5)  # d = 10 minus d = 0, not reversed
    assert rows[10.0]["collisions_p"] < 0.05
    zero = np.mean([r["episodes"]["reward"] for r in runs if r["d"] == 0], axis=0)
    ten = np.mean([r["episodes"]["reward"] for r in runs if r["d"] == 10], axis=0)
    assert rows[10.0]["reward"] == pytest.approx((ten - zero).mean())
    assert rows[10.0]["reward_p"] == pytest.approx(stats.ttest_rel(ten, zero).pvalue)
    assert (
        HighwayResult(SweepConfig(), [r for r in runs if r["d"] != 0], None, 0.0).against_d(0.0)
        == []
    )
    result.write(tmp_path)
    assert "| +10 | " in (tmp_path / "highway.md").read_text().split("## Against d = 0")[1]
    assert len(json.loads((tmp_path / "highway.json").read_text())["against_d0"]) == 6


@pytest.mark.parametrize(("steps", "every", "evaluations"),
                         [(20_000, 5_000, 4), (210, 100, 3), (100, 5_000, 1)])  # fmt: skip
def test_a_run_evaluates_at_each_checkpoint_before_its_last_step_and_once_at_the_end(
    steps, every, evaluations
):
    assert SweepConfig(steps=steps, curve_every=every).evaluations() == evaluations


def test_too_few_runs_leave_a_trend_untested_not_held_nor_refuted(tmp_path):
    # one seed at d = -10, 0, 10: two points on each side of 0, where a line fits exactly and
    # scipy's p is 0, so a slope "holds" at p < 0.05 unless the claim is left untested
    runs = [r for r in made_up_runs(seeds=1) if r["d"] in (-10, 0, 10)]
    result = HighwayResult(SweepConfig(), runs, None, 0.0)
    held = {c.claim: c.holds for c in result.claims()}
    assert held["The reward falls as d rises above 0 (faster than below 0)"] is None
    assert held["Neg-TE is more conservative: a larger front gap as d falls below 0"] is None
    assert held["The episodic reward is flat for −2 ≤ d ≤ 2"] is None
    assert held["The episodic reward falls for d beyond ±2 (a negative quadratic term)"] is None
    # three points over the whole range: tested (here the made-up r_TE rises tightly with d)
    assert held["(not a claim of the paper) the TE term raises the TE it rewards"] is True
    result.write(tmp_path)
    assert "| not tested |" in (tmp_path / "highway.md").read_text()


def test_the_red_curve_is_a_quadratic_only_where_it_is_not_an_exact_fit():
    assert fit_degree([-10, 0, 10, -10, 0, 10]) == 1  # 3 values of d: a quadratic interpolates
    assert fit_degree([-10, -2, 2, 10]) == 2
    assert fit_degree(np.linspace(0, 0.5, 50)) == 2  # r_TE against distance
    assert fit_degree([0, 0]) == 0
