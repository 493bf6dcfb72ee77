"""The paper's Highway task (§6.2): highway-env, three lanes, the reward of `eq:highway-reward`.

    R = a (1 − |v_target − v_ego| / Δv_max) + b · collision
        + c (1 − |Lane_ego − Lane_right| / N_lane)  [+ d · r_TE, added by the DQN]

with a = 0.4, b = −1, c = 0.1 and N_lane = 3. highway-env gives each other vehicle its own
target speed (its initial speed, drawn from 23–25 m/s); the paper says they share one, so at
every reset we set all of them to ``v_target`` (25 m/s, the middle of the ego's three target
speeds 20/25/30 m/s). Δv_max is the largest gap the ego's target speeds allow (5 m/s); the speed
term is clipped at 0 for a larger gap. The lane is the one the ego is heading for, as
highway-env's own reward reads it.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import highway_env  # noqa: F401  (registers the highway-* environments)
import numpy as np

from agents.deep.dqn import Agent
from agents.deep.observation import ObservationSplit

LANES = 3
V_TARGET = 25.0
#: Evaluation episodes are seeded from here, the same for every agent (common traffic).
EVAL_SEED = 1_000_000


@dataclass(frozen=True)
class RewardCoefficients:
    a: float = 0.4  # speed matching
    b: float = -1.0  # collision
    c: float = 0.1  # right lane


class HighwayTask(gym.Wrapper):
    """highway-env with the paper's reward (no TE term) and, in ``info``, what the metrics need."""

    def __init__(self, env: gym.Env, v_target: float = V_TARGET,
                 coefficients: RewardCoefficients = RewardCoefficients()):  # fmt: skip
        super().__init__(env)
        self.v_target = v_target
        self.coefficients = coefficients

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        road = self.env.unwrapped.road
        for vehicle in road.vehicles:
            if vehicle is not self.env.unwrapped.vehicle:
                vehicle.target_speed = self.v_target
        return observation, info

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


def evaluate(agent: Agent, env: HighwayTask, episodes: int) -> dict:
    """The six metrics of `fig:highway-eval` and the mean r_TE, greedy, on common traffic.

    Also returns every step's (distance to the nearest vehicle, r_TE) for `fig:te_vs_distance`.
    """
    rng = np.random.default_rng(EVAL_SEED)
    rewards, crashes, steps = [], [], []
    for episode in range(episodes):
        observation, _ = env.reset(seed=EVAL_SEED + episode)
        total, done = 0.0, False
        while not done:
            action, r_te = agent.decide(observation, rng)
            distance = nearest_distance(observation)
            observation, reward, terminated, truncated, info = env.step(action)
            total += reward
            steps.append((info["front_gap"], info["speed"], info["lane"] == info["right_lane"],
                          r_te, distance))  # fmt: skip
            done = terminated or truncated
        rewards.append(total)
        crashes.append(info["crashed"])
    gap, speed, right, te, distance = (
        np.array(column, float) for column in zip(*steps, strict=True)
    )
    return {
        "metrics": {
            "reward": float(np.mean(rewards)),
            "front_gap": float(np.nanmean(gap)) if np.isfinite(gap).any() else np.nan,
            "speed": float(speed.mean()),
            "speed_diff": float(env.v_target - speed.mean()),
            "collision_rate": float(np.mean(crashes)),
            "right_lane_rate": float(right.mean()),
            "te": float(te.mean()),
        },
        "te_distance": np.round(np.column_stack([distance, te]), 5).tolist(),
    }
