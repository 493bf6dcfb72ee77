"""What the monitor's live types and the adaptive opponent's decision cost (issue 32).

- **Live types** (``server/services/live_types.py``): a study of N finished participants (3
  blocks of R rounds, seeded into SQLite by ``bots.seed``, shipped opponents) is scored by the
  monitor's request: the first poll with an empty cache (no budget: everything), a poll with
  nothing new, and the polls the default budget needs to catch up from cold (at most
  ``BUDGET_SECONDS`` of scoring each).
- **Beside moves**: a participant's moves through the app in process (TestClient), alone and
  while another thread polls the types with a cold cache over and over (the worst case: a
  catching-up poll every time), to show what the shared GIL costs a move.
- **The adaptive decision** (``server/play/adaptive.py``): the one move per adaptive block that
  ends its warm-up reads those rounds and scores them; its time for k = 10, 25, 50 beside the
  median move.

    nice -n 19 python benchmarks/bench_types_live.py     # -> benchmarks/results/types_live.*
"""

from __future__ import annotations

import statistics
import tempfile
import threading
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient
from harness import sized, write_json, write_markdown

from bots.seed import seed_finished_participants
from server.app import create_app
from server.play import adaptive
from server.services import live_types, studies
from server.settings import Settings

ADMIN_TOKEN = "bench-admin-token-0123456789"
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
PARTICIPANTS, ROUNDS = sized(100, 2), sized(100, 4)
MOVES = sized(200, 10)
WARMUPS = sized((10, 25, 50), (2,))
BASE = {"practice": {"rounds": 0}, "completion": {"code": "BENCH"},
        "timing": {"turn_seconds": 5.0, "outcome_seconds": 0.0},
        "participation": {"id_parameter": None, "id_required": False}}  # fmt: skip


class Clock:
    def __init__(self):
        self.now = datetime(2026, 12, 1, 12, 0, tzinfo=UTC)

    def __call__(self):
        return self.now


def app_on(folder: Path):
    app = create_app(
        Settings(
            database_url=f"sqlite:///{folder / 'study.sqlite'}",
            admin_token=ADMIN_TOKEN,
            move_rate_limit=10**9,
            enrol_rate_limit=10**9,
        )
    )
    app.state.clock = Clock()
    return app


def new_study(client, **sections) -> str:
    body = {"protocol": {"name": "bench", **BASE, **sections}}
    r = client.post("/api/admin/studies", json=body, headers=ADMIN)
    assert r.status_code == 201, r.text
    return r.json()["code"]


def enrol(client, code):
    r = client.post(f"/api/studies/{code}/participants", json={"consent": True, "url_params": {}})
    assert r.status_code == 201, r.text
    headers = {"Authorization": f"Bearer {r.json()['token']}"}
    for path, body in (("demographics", {"age": 30, "gender": "Female"}), ("instructions", None)):
        r = client.post(f"/api/participant/{path}", json=body, headers=headers)
        assert r.status_code == 200, r.text
    state = client.post("/api/game/start", headers=headers).json()
    return headers, state


def moves(client, app, headers, state, n: int, rng) -> list[float]:
    """``n`` moves (random keys), each timed; the clock moves on past each round's outcome."""
    times = []
    while len(times) < n and state["stage"] == "play":
        game = state["game"]
        if game["status"] != "turn":
            app.state.clock.now += timedelta(seconds=(game.get("opens_in") or 0) + 0.01)
            state = client.get("/api/participant", headers=headers).json()
            continue
        body = {"block": game["block"], "round": game["round"]["index"], "turn": game["turn"],
                "action": str(rng.choice(["left", "straight", "right"])),
                "client_reaction_ms": 400.0}  # fmt: skip
        start = time.perf_counter()
        r = client.post("/api/game/moves", json=body, headers=headers)
        times.append(time.perf_counter() - start)
        assert r.status_code == 200, r.text
        state = r.json()["state"]
    return times


def poll(app, code, cache, budget):
    with app.state.sessions.read() as session:
        study = studies.study_by_code(session, code)
        start = time.perf_counter()
        answer = live_types.study_types(
            session, study, cache, app.state.clock(), include_simulated=True, budget=budget
        )
        return time.perf_counter() - start, answer


def live(folder: Path) -> dict:
    app = app_on(folder)
    with TestClient(app) as client:
        code = new_study(client, blocks={"rounds": ROUNDS})
        seed_finished_participants(f"sqlite:///{folder / 'study.sqlite'}", code, PARTICIPANTS)
        rounds = PARTICIPANTS * 3 * ROUNDS
        # The process's first poll also loads the P1 tables of each type for each opponent.
        fresh, _ = poll(app, code, live_types.TypeCache(), float("inf"))
        cold, first = poll(app, code, live_types.TypeCache(), float("inf"))
        assert first.scored_rounds == rounds, (first.scored_rounds, rounds)
        cache = live_types.TypeCache()
        poll(app, code, cache, float("inf"))
        warm = [poll(app, code, cache, float("inf"))[0] for _ in range(5)]
        budgeted, catching = live_types.TypeCache(), []
        while True:
            seconds, answer = poll(app, code, budgeted, None)
            catching.append(seconds)
            if answer.pending_rounds == 0:
                break
        # Moves of one participant, alone and beside a thread polling with a cold cache.
        rng = np.random.default_rng(0)
        headers, state = enrol(client, code)
        alone = moves(client, app, headers, state, MOVES, rng)
        stop = threading.Event()
        polls = [0]

        def hammer():
            while not stop.is_set():
                poll(app, code, live_types.TypeCache(), None)
                polls[0] += 1

        thread = threading.Thread(target=hammer)
        thread.start()
        try:
            state = client.get("/api/participant", headers=headers).json()
            beside = moves(client, app, headers, state, MOVES, rng)
        finally:
            stop.set()
            thread.join()
    return {
        "participants": PARTICIPANTS,
        "rounds_per_block": ROUNDS,
        "rounds": rounds,
        "first_poll_in_process_s": fresh,
        "cold_poll_s": cold,
        "ms_per_round": 1000 * cold / rounds,
        "ms_per_participant": 1000 * cold / PARTICIPANTS,
        "warm_poll_ms": 1000 * statistics.median(warm),
        "budget_s": live_types.BUDGET_SECONDS,
        "polls_to_catch_up": len(catching),
        "longest_budgeted_poll_s": max(catching),
        "move_ms_alone": _percentiles(alone),
        "move_ms_beside_cold_polls": _percentiles(beside),
        "cold_polls_meanwhile": polls[0],
    }


def _percentiles(seconds: list[float]) -> dict:
    ms = np.array(seconds) * 1000
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
            "p99": float(np.percentile(ms, 99)), "moves": len(ms)}  # fmt: skip


def decision(folder: Path, warmup: int) -> dict:
    app = app_on(folder)
    timed: list[float] = []
    decide = adaptive.decide

    def timed_decide(*args):
        start = time.perf_counter()
        try:
            return decide(*args)
        finally:
            timed.append(time.perf_counter() - start)

    adaptive.decide = timed_decide
    try:
        with TestClient(app) as client:
            code = new_study(
                client,
                blocks={"rounds": warmup + 1, "opponents": ["adaptive"]},
                adaptive={"warmup_rounds": warmup},
            )
            headers, state = enrol(client, code)
            times = moves(client, app, headers, state, 5 * warmup, np.random.default_rng(warmup))
    finally:
        adaptive.decide = decide
    (seconds,) = timed
    return {"warmup_rounds": warmup, "decision_ms": 1000 * seconds,
            "median_move_ms": 1000 * statistics.median(times),
            "move_ending_warmup_ms": 1000 * times[-1]}  # fmt: skip


def markdown(data: dict) -> str:
    a = data["live"]
    alone, beside = a["move_ms_alone"], a["move_ms_beside_cold_polls"]
    lines = [
        "# The monitor's live types and the adaptive opponent: their cost",
        "",
        f"`benchmarks/bench_types_live.py` at nice 19 on 2 shared cores, SQLite, in process "
        f"({data['seconds']:.0f} s; load average at the end {data['load']:.1f}).",
        "",
        f"## Live types: {a['participants']} finished participants, 3 blocks of "
        f"{a['rounds_per_block']} rounds ({a['rounds']} rounds)",
        "",
        "| | |",
        "|---|---:|",
        f"| the process's first poll (loads the P1 tables), no budget | "
        f"{a['first_poll_in_process_s']:.2f} s |",
        f"| first poll, empty cache, tables loaded, no budget | {a['cold_poll_s']:.2f} s |",
        f"| per round scored | {a['ms_per_round']:.3f} ms |",
        f"| per participant of {3 * a['rounds_per_block']} rounds | "
        f"{a['ms_per_participant']:.0f} ms |",
        f"| poll with nothing new (median of 5) | {a['warm_poll_ms']:.1f} ms |",
        f"| polls to catch up from cold, budget {a['budget_s']} s each | "
        f"{a['polls_to_catch_up']} |",
        f"| longest of those polls | {a['longest_budgeted_poll_s']:.2f} s |",
        "",
        f"A move (in process, {alone['moves']} moves, ms): alone median {alone['median']:.1f}, "
        f"p95 {alone['p95']:.1f}, p99 {alone['p99']:.1f}; while another thread polled the types "
        f"with a cold cache without pause ({a['cold_polls_meanwhile']} polls) median "
        f"{beside['median']:.1f}, p95 {beside['p95']:.1f}, p99 {beside['p99']:.1f}. The move "
        "path itself does no type inference: what a poll costs a move is the GIL it holds "
        "while scoring (handed over after every round, `time.sleep(0)`), at most the budget "
        "per poll, and only while catching up (the monitor polls every 3 s; a poll with "
        "nothing new takes the time above). The polls here ran back to back, a worse case "
        "than the monitor's one every 3 s.",
        "",
        "## The adaptive decision (once per adaptive block, in the move that ends the warm-up)",
        "",
        "| warm-up rounds | decision | that move | median move |",
        "|---:|---:|---:|---:|",
    ]
    for d in data["decisions"]:
        lines.append(
            f"| {d['warmup_rounds']} | {d['decision_ms']:.1f} ms | "
            f"{d['move_ending_warmup_ms']:.1f} ms | {d['median_move_ms']:.1f} ms |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    import os

    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "live").mkdir()
        data = {"live": live(folder / "live"), "decisions": []}
        for k in WARMUPS:
            (folder / f"k{k}").mkdir()
            data["decisions"].append(decision(folder / f"k{k}", k))
    data["seconds"] = time.perf_counter() - start
    data["load"] = os.getloadavg()[0]
    write_json("types_live", data)
    write_markdown("types_live", markdown(data))
    print(markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
