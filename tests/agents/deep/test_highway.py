"""The paper's Highway task on the real highway-env, and `corridor reproduce highway` end to end."""

import json

import numpy as np
import pytest

from agents.deep.highway import V_TARGET, make_env, nearest_distance, split_of
from corridor import main


@pytest.fixture(scope="module")
def env():
    return make_env("highway-fast-v0")


def test_reward_is_eq_highway_reward_of_the_state_it_reports(env):
    env.reset(seed=1)
    road = env.unwrapped.road
    others = [v for v in road.vehicles if v is not env.unwrapped.vehicle]
    assert len(others) == 20 and {v.target_speed for v in others} == {V_TARGET}
    for action in (1, 1, 0, 2, 4, 3):  # faster, faster, left, idle, slower, right
        _, reward, terminated, _, info = env.step(action)
        assert info["lanes"] == 3 and info["right_lane"] == 2
        speed_term = max(0.0, 1 - abs(V_TARGET - info["speed"]) / 5.0)
        lane_term = 1 - abs(info["lane"] - 2) / 3
        assert reward == pytest.approx(0.4 * speed_term - info["crashed"] + 0.1 * lane_term)
        if terminated:
            break
    assert 0 < info["front_gap"] < 200 or np.isnan(info["front_gap"])


def test_others_part_is_every_row_but_the_ego_and_distance_reads_present_rows(env):
    split = split_of(env)
    assert split.size == 25 and split.others == tuple(range(5, 25))
    observation = np.zeros((5, 5))
    observation[0] = [1, 0.5, 0.2, 0.3, 0]  # the ego's own row never counts
    observation[1] = [1, 0.3, 0.4, 0, 0]
    observation[2] = [0, 0.01, 0, 0, 0]  # absent: highway-env pads with zeros
    observation[3] = [1, -0.6, 0.8, 0, 0]
    assert nearest_distance(observation) == pytest.approx(0.5)
    observation[1:, 0] = 0
    assert np.isnan(nearest_distance(observation))


def corridor(*args) -> int:
    """The `corridor` entry point, in this process (JAX and highway-env are loaded already)."""
    try:
        return main(list(args))
    except SystemExit as stop:
        return stop.code


@pytest.mark.slow
def test_reproduce_highway_trains_evaluates_writes_and_resumes(tmp_path, capsys):
    # 210 steps: past the first updates (learning starts at step 200), on the real task.
    args = ["reproduce", "highway", "--out", str(tmp_path), "--d", "-2,2", "--seeds", "1",
            "--steps", "210", "--eval-episodes", "1", "--workers", "1"]  # fmt: skip
    assert corridor(*args) == 0
    written = json.loads((tmp_path / "highway.json").read_text())
    assert [(r["d"], r["seed"]) for r in written["runs"]] == [(-2.0, 0), (2.0, 0)]
    for run in written["runs"]:
        metrics = run["metrics"]
        assert 0 <= metrics["collision_rate"] <= 1 and 0 <= metrics["right_lane_rate"] <= 1
        assert metrics["speed_diff"] == pytest.approx(V_TARGET - metrics["speed"])
        assert -1 <= metrics["te"] <= 1
    assert [row["d"] for row in written["per_d"]] == [-2.0, 2.0]
    assert len(written["claims"]) >= 10
    for name in ("highway.md", "highway.png", "highway-te-distance.png"):
        assert (tmp_path / name).stat().st_size > 0
    runs = sorted((tmp_path / "highway-runs").glob("*.json"))
    assert [p.name for p in runs] == ["d+2-seed0.json", "d-2-seed0.json"]

    # Again: nothing is retrained (the run files stay as they were), the summary is rewritten.
    stamps = [p.stat().st_mtime_ns for p in runs]
    assert corridor(*args) == 0
    assert [p.stat().st_mtime_ns for p in runs] == stamps

    # A look at a sweep in progress: a second seed is asked for, none is trained.
    assert corridor(*args, "--seeds", "2", "--no-train") == 0
    assert sorted((tmp_path / "highway-runs").glob("*.json")) == runs
    assert len(json.loads((tmp_path / "highway.json").read_text())["runs"]) == 2

    # Another configuration in the same folder is refused, naming the run in the way.
    capsys.readouterr()
    assert corridor(*[a if a != "210" else "300" for a in args]) == 2
    error = capsys.readouterr().err
    assert "trained with another configuration" in error and "seed0.json" in error


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "CartPole-v1"], "not a highway-env task"),
        (["--d", "1,x"], "not a comma-separated list"),
        (["--d", "2,2"], "repeats"),
        (["--no-train"], "no finished runs"),
        (["--te-marginal", "flat"], "does not apply"),
    ],
)
def test_reproduce_highway_names_bad_input(tmp_path, capsys, args, message):
    assert corridor("reproduce", "highway", "--out", str(tmp_path), *args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "highway-runs").exists()
