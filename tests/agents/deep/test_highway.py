"""The paper's Highway task on the real highway-env, and `corridor reproduce highway` end to end."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
from highway_env.envs.common.observation import KinematicObservation

from agents.deep import highway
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
    for action in (3, 3, 0, 1, 4, 2):  # faster, faster, left, idle, slower, right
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


def test_numpy_observation_is_highway_envs_own_number_for_number(env):
    # Random driving through lane changes, crashes and empty rows: the NumPy observation must
    # be the pandas one exactly (normalised, clipped, zero-padded, nearest first).
    rng = np.random.default_rng(0)
    compared = 0
    for episode in range(4):
        observation, _ = env.reset(seed=episode)
        observer = env.unwrapped.observation_type
        assert type(observer) is highway.ArrayKinematics
        done = False
        while not done:
            expected = KinematicObservation.observe(observer)
            np.testing.assert_array_equal(observation, expected)
            assert observation.dtype == expected.dtype == np.float32
            observation, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
            done = terminated or truncated
            compared += 1
    assert compared > 20


def test_an_observation_numpy_does_not_cover_stays_highway_envs():
    features = ["presence", "x", "y", "cos_h"]
    config = {"lanes_count": 3, "observation": {"type": "Kinematics", "features": features}}
    task = highway.HighwayTask(gym.make("highway-fast-v0", config=config))
    observation, _ = task.reset(seed=0)
    assert type(task.unwrapped.observation_type) is KinematicObservation
    assert observation.shape == (5, 4)


def test_baselines_never_look_and_score_on_the_common_traffic(env):
    actions = env.unwrapped.action_type.actions_indexes
    rng = np.random.default_rng(0)
    assert highway.baseline_policy("idle", env)(None, rng) == actions["IDLE"]
    assert highway.baseline_policy("slower", env)(None, rng) == actions["SLOWER"]
    idle, seen = highway.evaluate_baseline("idle", env, 3)
    again, _ = highway.evaluate_baseline("idle", env, 3)
    assert idle == again  # seeded traffic: the same episodes
    assert idle["metrics"]["te"] == idle["metrics"]["te_share"] == 0.0
    assert len(idle["episodes"]["reward"]) == 3 and set(idle["episodes"]["crashed"]) <= {0, 1}
    assert len(seen) == sum(idle["episodes"]["steps"]) and seen.shape[1] == 25
    assert idle["metrics"]["reward"] == pytest.approx(np.mean(idle["episodes"]["reward"]))
    slower, _ = highway.evaluate_baseline("slower", env, 3)
    assert slower["metrics"]["speed"] < idle["metrics"]["speed"]
    random = [highway.evaluate_baseline("random", env, 3, seed)[0] for seed in (0, 1)]
    assert random[0]["episodes"] != random[1]["episodes"]


def corridor(*args) -> int:
    """The `corridor` entry point, in this process (JAX and highway-env are loaded already)."""
    try:
        return main(list(args))
    except SystemExit as stop:
        return stop.code


@pytest.mark.slow
def test_reproduce_highway_in_shards_merges_resumes_and_refuses_another_config(tmp_path, capsys):
    # 300 steps: past the first updates (learning starts at step 200), on the real task; two
    # shards of one run each, as two machines would train them, then gathered.
    sweep = ["--d", "-2,2", "--seeds", "1", "--steps", "300", "--curve-every", "100",
             "--eval-episodes", "1", "--workers", "1"]  # fmt: skip
    shards = [tmp_path / "shard1", tmp_path / "shard2"]
    for i, (folder, d) in enumerate(zip(shards, ("-2", "+2"), strict=True), start=1):
        assert corridor("reproduce", "highway", "--out", str(folder), *sweep, "--shard",
                        f"{i}/2") == 0  # fmt: skip
        # the log names each run as it is written, with its reward (stderr may be a file)
        log = capsys.readouterr().err
        assert f"run d = {d}, seed 0:" in log and "reward" in log and "1 runs to train" in log
    assert [p.name for p in sorted((shards[1] / "highway-runs").glob("d*.json"))] == [
        "d+2-seed0.json"
    ]  # the second of the sweep's order: d = -2, then d = +2
    out = tmp_path / "merged"
    args = ["reproduce", "highway", "--out", str(out), *sweep]
    assert corridor(*args, "--merge", *map(str, shards)) == 0
    written = json.loads((out / "highway.json").read_text())
    assert [(r["d"], r["seed"]) for r in written["runs"]] == [(-2.0, 0), (2.0, 0)]
    for run in written["runs"]:
        metrics = run["metrics"]
        assert 0 <= metrics["collision_rate"] <= 1 and 0 <= metrics["right_lane_rate"] <= 1
        assert metrics["speed_diff"] == pytest.approx(V_TARGET - metrics["speed"])
        assert -1 <= metrics["te"] <= 1
        # a checkpoint at the last step is the final evaluation, not a second one beside it
        assert [point["step"] for point in run["curve"]] == [100, 200, 300]
        assert run["training"]["episodes"] == sum(row["episodes"] for row in run["training"]["log"])
    assert [row["d"] for row in written["per_d"]] == [-2.0, 2.0]
    assert set(written["baselines"]) == {"idle", "slower", "random"}
    for row in written["baselines"].values():
        assert set(row) == set(written["per_d"][0]) - {"d"}
    assert [row["d"] for row in written["against_idle"]] == [-2.0, 2.0]
    assert len(written["claims"]) >= 10
    assert written["versions"][0]["highway-env"]
    for name in ("highway.md", "highway.png", "highway-curves.png", "highway-te-distance.png"):
        assert (out / name).stat().st_size > 0
    runs = sorted((out / "highway-runs").glob("d*.json"))
    assert [p.name for p in runs] == ["d+2-seed0.json", "d-2-seed0.json"]

    # Again: nothing is retrained (the run files stay as they were), the summary is rewritten.
    stamps = [p.stat().st_mtime_ns for p in runs]
    assert corridor(*args) == 0
    assert [p.stat().st_mtime_ns for p in runs] == stamps

    # A look at a sweep in progress: a second seed is asked for, none is trained.
    assert corridor(*args, "--seeds", "2", "--no-train") == 0
    assert sorted((out / "highway-runs").glob("d*.json")) == runs
    assert len(json.loads((out / "highway.json").read_text())["runs"]) == 2

    # Another configuration in the same folder is refused, naming the run in the way.
    capsys.readouterr()
    assert corridor(*[a if a != "300" else "400" for a in args]) == 2
    error = capsys.readouterr().err
    assert "trained with another configuration" in error and "seed0.json" in error

    # Two shards holding different runs of one (d, seed) are refused too.
    other = tmp_path / "other" / "highway-runs"
    other.mkdir(parents=True)
    record = json.loads(runs[0].read_text())
    record["metrics"]["reward"] += 1
    (other / runs[0].name).write_text(json.dumps(record))
    shutil.copy(out / "highway-runs" / "baselines.json", other)
    assert corridor(*args, "--merge", str(other.parent)) == 2
    assert "different runs of the same (d, seed)" in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_highway_on_a_local_dask_cluster(tmp_path):
    pytest.importorskip("distributed", reason="the cluster extra is not installed")
    sweep = ["--d", "2", "--seeds", "1", "--steps", "210", "--curve-every", "100",
             "--eval-episodes", "1", "--workers", "1", "--dask", "local"]  # fmt: skip
    assert corridor("reproduce", "highway", "--out", str(tmp_path), *sweep) == 0
    record = json.loads((tmp_path / "highway-runs" / "d+2-seed0.json").read_text())
    assert (record["d"], record["seed"]) == (2.0, 0)
    assert [point["step"] for point in record["curve"]] == [100, 200, 210]
    written = json.loads((tmp_path / "highway.json").read_text())
    assert [(r["d"], r["seed"]) for r in written["runs"]] == [(2.0, 0)]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "CartPole-v1"], "not a highway-env task"),
        (["--d", "1,x"], "not a comma-separated list"),
        (["--d", "2,2"], "repeats"),
        (["--no-train"], "no finished runs"),
        (["--te-marginal", "flat"], "does not apply"),
        (["--shard", "3/2"], "must lie in 1..N"),
        (["--shard", "two"], "--shard takes i/N"),
        (["--shard", "1/2", "--merge", "x"], "not both"),
        (["--merge", "nowhere"], "holds no highway-runs/ folder"),
    ],
)
def test_reproduce_highway_names_bad_input(tmp_path, capsys, args, message):
    assert corridor("reproduce", "highway", "--out", str(tmp_path), *args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "highway-runs").exists()
