"""The paper's Highway task (§6.2): highway-env, three lanes, the reward of `eq:highway-reward`.

    R = a (1 − |v_target − v_ego| / Δv_max) + b · collision
        + c (1 − |Lane_ego − Lane_right| / N_lane)  [+ d · r_TE, added by the DQN]

with a = 0.4, b = −1, c = 0.1 and N_lane = 3. highway-env 1.12 starts each other vehicle at
0.7–0.8 of the 30 m/s speed limit (21–24 m/s) and makes that its target speed; the paper says
they share one, so at every reset we set all of them to ``v_target`` (25 m/s, the middle of
the ego's three target speeds 20/25/30 m/s). Δv_max is the largest gap the ego's target speeds
allow (5 m/s); the speed term is clipped at 0 for a larger gap. The lane is the one the ego is
heading for, as highway-env's own reward reads it.

The Kinematics observation is computed with NumPy instead of highway-env's pandas tables: the
same numbers (tests/agents/deep/test_highway.py compares them), a quarter of a step's time
saved (benchmarks/results/highway.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-* environments)
import numpy as np
from highway_env.envs.common.observation import KinematicObservation
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.kinematics import Vehicle

from agents.deep import dqn
from agents.deep.dqn import Agent, Episode
from agents.deep.observation import ObservationSplit

LANES = 3
V_TARGET = 25.0
#: Evaluation episodes are seeded from here, the same for every agent (common traffic).
EVAL_SEED = 1_000_000
#: The policies an agent must beat to have learnt anything: highway-env's action names.
BASELINES = {"idle": "IDLE", "slower": "SLOWER", "random": None}


@dataclass(frozen=True)
class RewardCoefficients:
    a: float = 0.4  # speed matching
    b: float = -1.0  # collision
    c: float = 0.1  # right lane


class ArrayKinematics(KinematicObservation):
    """highway-env's Kinematics observation without pandas, for its default features."""

    SUPPORTED = ("presence", "x", "y", "vx", "vy")

    @classmethod
    def of(cls, observation: KinematicObservation) -> KinematicObservation:
        """The same observer, computed by NumPy where its features allow."""
        if type(observation) is not KinematicObservation or not set(observation.features) <= set(
            cls.SUPPORTED
        ):
            return observation
        fast = cls.__new__(cls)
        fast.__dict__.update(observation.__dict__)
        return fast

    def observe(self) -> np.ndarray:
        if not self.env.road:
            return np.zeros(self.space().shape)
        ego = self.observer_vehicle
        close = self.env.road.close_objects_to(
            ego,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=self.order == "sorted",
            vehicles_only=not self.include_obstacles,
        )
        rows = np.zeros((self.vehicles_count, 5))
        rows[0] = (1, *ego.position, *ego.velocity)
        for i, vehicle in enumerate(close[-self.vehicles_count + 1 :], start=1):
            rows[i] = (1, *vehicle.position, *vehicle.velocity)
            if not self.absolute:
                rows[i, 1:] -= rows[0, 1:]
        present = len(close[-self.vehicles_count + 1 :]) + 1
        if self.normalize:
            for column, (low, high) in self.ranges().items():
                values = -1 + (rows[:present, column] - low) * 2 / (high - low)  # utils.lmap
                rows[:present, column] = np.clip(values, -1, 1) if self.clip else values
        columns = [self.SUPPORTED.index(f) for f in self.features]
        observation = rows[:, columns]
        if self.order == "shuffled":
            self.env.np_random.shuffle(observation[1:])
        return observation.astype(self.space().dtype)

    def ranges(self) -> dict[int, tuple[float, float]]:
        """Column -> (low, high), as KinematicObservation.normalize_obs sets them."""
        if not self.features_range:
            lanes = len(self.env.road.network.all_side_lanes(self.observer_vehicle.lane_index))
            width, speed = AbstractLane.DEFAULT_WIDTH * lanes, Vehicle.MAX_SPEED
            self.features_range = {
                "x": [-5.0 * speed, 5.0 * speed],
                "y": [-width, width],
                "vx": [-2 * speed, 2 * speed],
                "vy": [-2 * speed, 2 * speed],
            }
        return {self.SUPPORTED.index(k): tuple(v) for k, v in self.features_range.items()
                if k in self.features}  # fmt: skip


class HighwayTask(gym.Wrapper):
    """highway-env with the paper's reward (no TE term) and, in ``info``, what the metrics need."""

    def __init__(self, env: gym.Env, v_target: float = V_TARGET,
                 coefficients: RewardCoefficients = RewardCoefficients()):  # fmt: skip
        super().__init__(env)
        self.v_target = v_target
        self.coefficients = coefficients

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        unwrapped = self.env.unwrapped
        for vehicle in unwrapped.road.vehicles:
            if vehicle is not unwrapped.vehicle:
                vehicle.target_speed = self.v_target
        # reset() makes a new observer each time: swap in the NumPy one for the steps to come
        unwrapped.observation_type = ArrayKinematics.of(unwrapped.observation_type)
        return unwrapped.observation_type.observe(), info

    def step(self, action):
        observation, _, terminated, truncated, info = self.env.step(action)
        state = self.measure()
        k = self.coefficients
        reward = (
            k.a * max(0.0, 1 - abs(self.v_target - state["speed"]) / self.dv_max)
            + k.b * state["crashed"]
            + k.c * (1 - abs(state["lane"] - state["right_lane"]) / state["lanes"])
        )
        return observation, reward, terminated, truncated, info | state

    @property
    def dv_max(self) -> float:
        speeds = self.env.unwrapped.vehicle.target_speeds
        return float(max(self.v_target - speeds.min(), speeds.max() - self.v_target))

    def measure(self) -> dict:
        """Forward speed, lane (target lane, 0 = leftmost), collision, gap to the car ahead."""
        ego = self.env.unwrapped.vehicle
        road = self.env.unwrapped.road
        lanes = len(road.network.all_side_lanes(ego.lane_index))
        front, _ = road.neighbour_vehicles(ego, ego.lane_index)
        lane = road.network.get_lane(ego.lane_index)
        gap = (
            lane.local_coordinates(front.position)[0] - lane.local_coordinates(ego.position)[0]
            if front is not None
            else np.nan
        )
        return {
            "speed": float(ego.speed * np.cos(ego.heading)),
            "lane": int(ego.target_lane_index[2]),
            "right_lane": lanes - 1,
            "lanes": lanes,
            "crashed": float(ego.crashed),
            "front_gap": float(gap),
        }


def make_env(env_id: str = "highway-fast-v0", v_target: float = V_TARGET) -> HighwayTask:
    return HighwayTask(gym.make(env_id, config={"lanes_count": LANES}), v_target)


def split_of(env: gym.Env) -> ObservationSplit:
    """Kinematics observations: one row per vehicle, the ego's first; the rest are the others."""
    return ObservationSplit.leading_rows(env.observation_space.shape)


def nearest_distance(observation: np.ndarray) -> float:
    """Distance to the nearest observed vehicle in the observation's own (normalised) units."""
    others = np.asarray(observation)[1:]
    present = others[others[:, 0] > 0]
    return float(np.hypot(present[:, 1], present[:, 2]).min()) if len(present) else np.nan


def baseline_policy(
    name: str, env: HighwayTask
) -> Callable[[np.ndarray, np.random.Generator], int]:
    """A policy that never looks at the observation: always one action, or uniform at random."""
    if BASELINES[name] is None:
        n = int(env.action_space.n)
        return lambda observation, rng: int(rng.integers(n))
    action = env.unwrapped.action_type.actions_indexes[BASELINES[name]]
    return lambda observation, rng: action


def episodes_of(act, env: HighwayTask, episodes: int, seed: int = 0) -> list[Episode]:
    """``episodes`` plays of ``act`` on the common evaluation traffic (seeds EVAL_SEED + i);
    ``seed`` seeds the policy's own draws."""
    return dqn.evaluate(env, act, episodes, EVAL_SEED, np.random.default_rng(EVAL_SEED + seed))


def metrics(episodes: list[Episode], env: HighwayTask, te: np.ndarray | None = None,
            d: float = 0.0) -> dict:  # fmt: skip
    """The six metrics of `fig:highway-eval`, the mean r_TE and the TE term's share, and each
    episode's reward and collision (for paired comparisons on the common traffic).

    ``te`` holds r_TE at every step, episode after episode; None for a policy that ignores the
    others (a baseline), whose r_TE is 0. Also returns every step's (distance to the nearest
    vehicle, r_TE) for `fig:te_vs_distance`.
    """
    infos = [info for e in episodes for info in e.infos]
    gap = np.array([i["front_gap"] for i in infos], float)
    speed = np.array([i["speed"] for i in infos], float)
    right = np.array([i["lane"] == i["right_lane"] for i in infos], float)
    rewards = np.array([sum(e.rewards) for e in episodes])
    crashes = np.array([e.infos[-1]["crashed"] for e in episodes])
    te = np.zeros(len(infos)) if te is None else np.asarray(te, float)
    reward_per_step = rewards.sum() / len(infos)
    distance = [nearest_distance(o.reshape(env.observation_space.shape))
                for e in episodes for o in e.observations]  # fmt: skip
    return {
        "metrics": {
            "reward": float(rewards.mean()),
            "front_gap": float(np.nanmean(gap)) if np.isfinite(gap).any() else np.nan,
            "speed": float(speed.mean()),
            "speed_diff": float(env.v_target - speed.mean()),
            "collision_rate": float(crashes.mean()),
            "right_lane_rate": float(right.mean()),
            "te": float(te.mean()),
            "te_share": float(abs(d * te.mean()) / reward_per_step),
        },
        "episodes": {
            "reward": np.round(rewards, 4).tolist(),
            "crashed": crashes.tolist(),
            "steps": [len(e.rewards) for e in episodes],
        },
        "te_distance": np.round(np.column_stack([distance, te]), 5).tolist(),
    }


def evaluate(agent: Agent, env: HighwayTask, episodes: int, pool: np.ndarray | None = None,
             d: float = 0.0) -> dict:  # fmt: skip
    """The agent, greedy, on the common traffic; r_TE read against ``pool`` (one batched read
    of every step once the episodes are played)."""
    played = episodes_of(agent.act, env, episodes)
    observations = np.concatenate([e.observations for e in played])
    te = agent.te(observations, np.random.default_rng(EVAL_SEED), pool)
    return metrics(played, env, te, d)


def evaluate_baseline(name: str, env: HighwayTask, episodes: int,
                      seed: int = 0) -> tuple[dict, np.ndarray]:  # fmt: skip
    """A baseline's metrics on the common traffic, and the observations it saw (``seed``
    seeds the random baseline's choices)."""
    played = episodes_of(baseline_policy(name, env), env, episodes, seed)
    return metrics(played, env), np.concatenate([e.observations for e in played])
