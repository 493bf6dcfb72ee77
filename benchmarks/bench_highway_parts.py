"""Where a Highway training step's time goes, part by part, before and after issue 33's changes.

One process, one core, CPU time per part (``time.process_time``, which counts JAX's own threads
too, and which other engineers' jobs on the shared cores inflate less than wall time), every
part measured in the same run:

- the environment, on highway-fast-v0 with random actions: highway-env's simulation (IDM/MOBIL,
  5 frames per step), its Kinematics observation as highway-env computes it (pandas) and as
  ``ArrayKinematics`` does (NumPy), the rest of highway-env's step (its reward and info), and
  our wrapper (the paper's reward and the metrics' state);
- the DQN: acting (before: one Monte-Carlo read of N + 1 = 33 rows at every step, for the
  action and the r_TE frozen into the buffer; after: the Q-values of one row, and r_TE for the
  log read once per episode in one batch), and the update (before: the stored reward; after:
  r_TE recomputed for the batch, 32 x 33 rows, whenever d ≠ 0).

Writes results/highway_parts.json and results/highway_parts.md. Needs the deep-RL extra.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import time
from pathlib import Path

import numpy as np
from harness import sized, write_json, write_markdown

HERE = Path(__file__).parent
#: Random environment steps timed, and calls of each DQN part.
STEPS, CALLS = sized(1500, 40), sized(300, 3)
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)


class Timed:
    """Wraps a callable and adds up the CPU time of its calls."""

    def __init__(self, function):
        self.function, self.seconds, self.calls = function, 0.0, 0

    def __call__(self, *args, **kwargs):
        start = time.process_time()
        try:
            return self.function(*args, **kwargs)
        finally:
            self.seconds += time.process_time() - start
            self.calls += 1


def environment_parts(steps: int) -> dict:
    """ms of CPU per environment step of each part, over ``steps`` random steps."""
    from highway_env.envs.common.observation import KinematicObservation

    from agents.deep import highway

    env = highway.make_env("highway-fast-v0")
    unwrapped = env.unwrapped
    rng = np.random.default_rng(0)
    simulate, measure = Timed(unwrapped._simulate), Timed(env.measure)
    unwrapped._simulate, env.measure = simulate, measure
    pandas, array, whole = Timed(KinematicObservation.observe), Timed(None), Timed(env.step)
    episode_steps, episodes = 0, 0
    while whole.calls < steps:
        env.reset(seed=episodes)
        episodes += 1
        array.function = unwrapped.observation_type.observe
        unwrapped.observation_type.observe = array
        done = False
        while not done and whole.calls < steps:
            _, _, terminated, truncated, _ = whole(int(rng.integers(5)))
            pandas(unwrapped.observation_type)  # the same state, as highway-env observes it
            done = terminated or truncated
            episode_steps += 1
    per_step = {name: 1e3 * part.seconds / whole.calls for name, part in
                (("simulation", simulate), ("observation_pandas", pandas),
                 ("observation_numpy", array), ("ours", measure), ("step", whole))}  # fmt: skip
    per_step["highway_env_rest"] = (per_step["step"] - per_step["simulation"]
                                    - per_step["observation_numpy"] - per_step["ours"])  # fmt: skip
    return per_step | {"steps": whole.calls, "mean_episode_steps": episode_steps / episodes}


def dqn_parts(episode_steps: float, repeats: int) -> dict:
    """ms of CPU per call of each DQN part, at highway-fast's sizes (25 inputs, 5 actions)."""
    import jax

    from agents.deep import dqn

    network, n, samples = dqn.MLP((256, 256)), 32, 32
    params = network.init(jax.random.PRNGKey(0), 25, 5)
    optimizer, update = dqn._updater(network, 5e-4, 0.8, 10.0)
    state = optimizer.init(params)
    rng = np.random.default_rng(0)
    others = np.arange(5, 25)
    pool = rng.random((1000, 20)).astype(np.float32)
    agent = dqn.Agent(params, dqn.ObservationSplit(25, tuple(others)), 1.0, samples, pool)
    observation = rng.random(25).astype(np.float32)
    episode = rng.random((round(episode_steps), 25)).astype(np.float32)
    actions = rng.integers(5, size=n).astype(np.int32)
    batch = (rng.random((n, 25), np.float32), actions, rng.random(n, np.float32),
             rng.random((n, 25), np.float32), np.zeros(n, np.float32))  # fmt: skip
    batch_samples = rng.random((n, samples, 20), np.float32)
    none = np.zeros((1, 1, 20), np.float32)

    def timed(call) -> float:
        jax.block_until_ready(call())  # compiled before timing
        start = time.process_time()
        for _ in range(repeats):
            jax.block_until_ready(call())
        return 1e3 * (time.process_time() - start) / repeats

    return {
        "read_one_step": timed(lambda: agent.te([observation], rng)),
        "q_one_row": timed(lambda: agent.act(observation, rng)),
        "read_episode": timed(lambda: agent.te(episode, rng)),
        "update_stored_reward": timed(
            lambda: update(params, params, state, batch, none, others, 0.0, 1.0, with_te=False)
        ),
        "update_te_recomputed": timed(
            lambda: update(
                params, params, state, batch, batch_samples, others, 2.0, 1.0, with_te=True
            )
        ),
    }


def main() -> None:
    if importlib.util.find_spec("jax") is None:
        print("bench_highway_parts: skipped, the deep-RL extra is not installed (make drl)")
        return
    env = environment_parts(STEPS)
    net = dqn_parts(env["mean_episode_steps"], CALLS)
    common = env["simulation"] + env["highway_env_rest"] + env["ours"]
    before = common + env["observation_pandas"] + net["read_one_step"] + net["update_stored_reward"]
    acting = net["q_one_row"] + net["read_episode"] / env["mean_episode_steps"]
    after_d0 = common + env["observation_numpy"] + acting + net["update_stored_reward"]
    after = after_d0 - net["update_stored_reward"] + net["update_te_recomputed"]
    rows = [
        ("highway-env simulation (IDM/MOBIL, 5 frames)", env["simulation"], env["simulation"]),
        ("highway-env Kinematics observation (pandas -> NumPy)", env["observation_pandas"],
         env["observation_numpy"]),
        ("highway-env reward and info", env["highway_env_rest"], env["highway_env_rest"]),
        ("our wrapper (the paper's reward, the metrics' state)", env["ours"], env["ours"]),
        ("acting: 33-row read per step -> Q of 1 row + per-episode batched read",
         net["read_one_step"], acting),
        ("update (d ≠ 0: r_TE recomputed for the batch, 32 x 33 rows)",
         net["update_stored_reward"], net["update_te_recomputed"]),
    ]  # fmt: skip
    results = {
        "machine": {
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_1min": os.getloadavg()[0],
        },
        "environment_ms_per_step": env,
        "dqn_ms_per_call": net,
        "parts": [
            {"part": p, "before_ms": round(b, 3), "after_ms": round(a, 3)} for p, b, a in rows
        ],
        "training_step_ms": {"before": before, "after_d0": after_d0, "after": after},
    }
    write_json("highway_parts", results)
    lines = [
        "# Highway: a training step's CPU time, part by part",
        "",
        f"One core, CPU time per part (`time.process_time`), highway-fast-v0 with random actions "
        f"({env['steps']} steps, {env['mean_episode_steps']:.1f} per episode); the DQN parts at "
        f"highway-fast's sizes (256-256 MLP, batch 32, N = 32), {CALLS} calls each. "
        f"1-min load average at the end: {results['machine']['load_average_1min']:.1f} on "
        f"{os.cpu_count()} cores shared with other work. Every number is from this one run.",
        "",
        "| part | before: ms / step | steps/s | after: ms / step | steps/s |",
        "|---|---|---|---|---|",
    ]
    for part, b, a in rows:
        lines.append(f"| {part} | {b:.2f} | {1e3 / b:.0f} | {a:.2f} | {1e3 / a:.0f} |")
    lines += [
        f"| **a training step, d ≠ 0** | **{before:.1f}** | **{1e3 / before:.0f}** | "
        f"**{after:.1f}** | **{1e3 / after:.0f}** |",
        f"| a training step, d = 0 (no r_TE in the update) | {before:.1f} | {1e3 / before:.0f} | "
        f"{after_d0:.1f} | {1e3 / after_d0:.0f} |",
        "",
        f"After the changes the simulation is {env['simulation'] / after:.0%} of a d ≠ 0 step "
        f"(it was {env['simulation'] / before:.0%}): what is left to cut is highway-env's own.",
        "",
    ]  # fmt: skip
    write_markdown("highway_parts", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
