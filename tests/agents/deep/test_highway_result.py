"""The sweep's verdicts on made-up runs whose trends are known, so a flipped sign shows."""

import numpy as np
import pytest

from agents.experiments.highway import D_VALUES, HighwayResult, SweepConfig


def made_up_runs(speed_slope=0.2, seeds=3):
    """Runs that follow every trend the paper states (speed rises with d unless told)."""
    rng = np.random.default_rng(0)
    runs = []
    for seed in range(seeds):
        for d in D_VALUES:
            speed = 25 + speed_slope * d + rng.normal(0, 0.1)
            distance = rng.uniform(0.05, 0.5, 60)
            te = -0.5 * distance * (1 + 0.05 * d) + rng.normal(0, 0.01, 60)
            metrics = {
                "reward": 10 - 0.05 * d**2 + rng.normal(0, 0.05),
                "front_gap": 40 - d + rng.normal(0, 0.5),
                "speed": speed,
                "speed_diff": 25 - speed,
                "collision_rate": 0.3 + 0.02 * d + rng.normal(0, 0.01),
                "right_lane_rate": 0.5 - 0.02 * d + rng.normal(0, 0.01),
                "te": 0.001 * d + rng.normal(0, 1e-4),
            }
            runs.append({"d": d, "seed": seed, "metrics": metrics, "training": {},
                         "te_distance": np.column_stack([distance, te]).tolist(),
                         "wall_seconds": 1.0, "load_average": {}})  # fmt: skip
    return runs


def verdicts(runs):
    result = HighwayResult(SweepConfig(), runs, 0.0)
    return {c.claim: c.holds for c in result.claims()}


def test_every_stated_trend_holds_on_runs_made_to_follow_them():
    held = verdicts(made_up_runs())
    assert len(held) == 14 and all(held.values()), [k for k, v in held.items() if not v]


def test_a_reversed_trend_fails_and_only_its_own_claims_do():
    held = verdicts(made_up_runs(speed_slope=-0.2))
    failed = {k for k, v in held.items() if not v}
    assert failed == {
        "Pos-TE drives faster",
        "Pos-TE matches the others' speed less well (v_target − v_ego falls)",
        "Neg-TE is more conservative: slower as d falls below 0",
    }


def test_per_d_means_and_written_files(tmp_path):
    runs = made_up_runs()
    result = HighwayResult(SweepConfig(), runs, 0.0)
    row = result.per_d()[0]
    speeds = [r["metrics"]["speed"] for r in runs if r["d"] == -10]
    assert row["d"] == -10 and row["seeds"] == 3
    assert row["speed"] == pytest.approx(np.mean(speeds))
    assert row["speed_std"] == pytest.approx(np.std(speeds, ddof=1))
    names = [p.name for p in result.write(tmp_path)]
    assert names == ["highway.json", "highway.md", "highway.png", "highway-te-distance.png"]
    assert "| -10 | 3 |" in (tmp_path / "highway.md").read_text()
