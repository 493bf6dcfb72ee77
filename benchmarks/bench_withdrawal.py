"""How long a withdrawal holds the database, on a study of realistic size.

A study of the default protocol (3 blocks of 100 rounds, 4 practice rounds; 1520 turns a
participant) with 100 finished participants: one plays it through the API in-process (the
server's clock injected, no waiting), and 99 copies of their rows are inserted round by round,
interleaved as people playing at the same time leave them. Then participants are withdrawn
through the API one after another (DELETE, as the experimenter's page does): on SQLite that
deletes, zeroes (secure_delete), gives the freed pages back (incremental vacuum) and empties
the WAL file; the server's lock is held throughout, so every move waits that long. For
comparison: one move on the same database, and a full VACUUM (what erasing every stale byte
at once would cost). PostgreSQL (a throwaway cluster of Debian's binaries) deletes only.

Writes results/withdrawal.json and results/withdrawal.md.
A smoke run (harness.smoke): 12 participants of 4-round blocks, 2 withdrawn.
"""

from __future__ import annotations

import itertools
import json
import os
import platform
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent))

from fastapi.testclient import TestClient  # noqa: E402
from harness import postgres, sized, smoke, write_json, write_markdown  # noqa: E402
from sqlalchemy import insert, select  # noqa: E402
from tqdm import tqdm  # noqa: E402

from server.app import create_app  # noqa: E402
from server.cli import ensure_study  # noqa: E402
from server.models import Block, Participant, Round, SurveyResponse, Turn  # noqa: E402
from server.services import erasure  # noqa: E402
from server.settings import Settings  # noqa: E402
from study_protocol.loader import DEFAULT_PROTOCOL, load_protocol, parse_protocol  # noqa: E402
from tests.server.conftest import Clock, Player  # noqa: E402

PARTICIPANTS = sized(100, 12)
WITHDRAWN = sized(10, 3)  # a smoke run: 2 (every 4th from the 5th, the last one the template)
MOVES_BETWEEN = sized(100, 5)  # moves before each withdrawal
#: Rounds per block, practice rounds: the default protocol's, or a smoke run's few.
ROUNDS, PRACTICE = sized((100, 4), (4, 1))
TURNS = (3 * ROUNDS + PRACTICE) * 5  # a participant's: 1520 in the default protocol
TOKEN = "bench-admin-token"
ADMIN = {"Authorization": f"Bearer {TOKEN}"}


def moves(player: Player, clock: Clock):
    """Play on as the browser does, yielding each move's time; ends with the debrief."""
    while player.state["stage"] in ("play", "survey"):
        if player.state["stage"] == "survey":
            player.survey()
            continue
        block = player.state["block"]
        player.start()
        while player.state["stage"] == "play" and player.state["block"] == block:
            if player.state["game"]["status"] == "outcome":
                clock.advance(player.state["game"]["opens_in"])
                player.refresh()
                continue
            started = time.perf_counter()
            player.move("left")
            yield time.perf_counter() - started
    player.post("/api/participant/debrief")


def new_player(client, code: str, recruitment_id: str) -> Player:
    player = Player(client, code, url_params={"PROLIFIC_PID": recruitment_id})
    player.to_play()
    return player


def copy_participant(session, copies: int) -> None:
    """``copies`` more participants with the first one's rows, inserted round by round."""

    def rows(model, *where):
        return [
            {c.key: getattr(r, c.key) for c in model.__table__.columns}
            for r in session.scalars(select(model).where(*where).order_by(model.id))
        ]

    (person,) = rows(Participant)
    blocks = rows(Block)
    rounds = rows(Round)
    turns: dict[int, list[dict]] = {}
    for t in rows(Turn):
        turns.setdefault(t["round_id"], []).append(t)
    answers = rows(SurveyResponse)
    step = 10**6  # id offset per copy: ids stay unique, ordered as arrivals
    for k in range(1, copies + 1):
        session.execute(
            insert(Participant),
            [{**person, "id": person["id"] + k * step, "public_id": f"c{k:08x}",
              "token_sha256": f"{k:064x}", "arrival_index": person["arrival_index"] + k,
              "url_params": {"PROLIFIC_PID": f"copy{k:020d}"},
              "recruitment_id": f"copy{k:020d}", "request_id": None}],
        )  # fmt: skip
        session.execute(
            insert(Block),
            [{**b, "id": b["id"] + k * step, "participant_id": person["id"] + k * step}
             for b in blocks],
        )  # fmt: skip
    for r in tqdm(rounds, desc=f"{copies} copies", unit="round"):
        session.execute(
            insert(Round),
            [{**r, "id": r["id"] + k * step, "block_id": r["block_id"] + k * step}
             for k in range(1, copies + 1)],
        )  # fmt: skip
        session.execute(
            insert(Turn),
            [{**t, "id": t["id"] + k * step, "round_id": t["round_id"] + k * step}
             for k in range(1, copies + 1) for t in turns[r["id"]]],
        )  # fmt: skip
    session.execute(
        insert(SurveyResponse),
        [{**a, "id": a["id"] + k * step, "participant_id": a["participant_id"] + k * step,
          "block_id": a["block_id"] + k * step}
         for k in range(1, copies + 1) for a in answers],
    )  # fmt: skip
    session.commit()


def protocol():
    """The default protocol (in a smoke run with few rounds)."""
    if not smoke():
        return load_protocol(None)
    data = json.loads(DEFAULT_PROTOCOL.read_text())
    data["blocks"]["rounds"], data["practice"]["rounds"] = ROUNDS, PRACTICE
    return parse_protocol(data, base=DEFAULT_PROTOCOL.parent)


def measure(url: str, folder: Path) -> dict:
    clock = Clock()
    app = create_app(Settings(database_url=url, admin_token=TOKEN))
    app.state.clock = clock
    study = ensure_study(app.state.sessions, protocol())
    result: dict = {}
    with TestClient(app) as client:
        template = new_player(client, study.code, "5f0c7e2a9b1d3e4f6a7b8c9d")
        for _ in tqdm(moves(template, clock), total=TURNS, desc="template participant"):
            pass
        with app.state.sessions() as session:
            copy_participant(session, PARTICIPANTS - 1)
        erasure.empty_wal(app.state.sessions)  # the bulk copy's WAL is no study's
        if url.startswith("sqlite"):
            database = Path(url.removeprefix("sqlite:///"))
            result["database_mb"] = round(database.stat().st_size / 2**20, 1)
        # Someone plays on meanwhile: their moves are timed, and they fill the WAL between
        # withdrawals as a live study does (SQLite checkpoints it every 1000 pages, ~4 MB).
        playing = moves(new_player(client, study.code, "still-playing"), clock)
        ids = [f"c{k:08x}" for k in range(5, PARTICIPANTS, PARTICIPANTS // WITHDRAWN)]
        ids[-1] = template.state["participant_id"]
        took, moved, wal = [], [], []
        for pid in tqdm(ids, desc="withdrawals"):
            moved += list(itertools.islice(playing, MOVES_BETWEEN))
            if url.startswith("sqlite"):
                wal.append(database.with_name(database.name + "-wal").stat().st_size)
            started = time.perf_counter()
            r = client.delete(f"/api/admin/studies/{study.code}/participants/{pid}", headers=ADMIN)
            took.append(time.perf_counter() - started)
            assert r.status_code == 200, r.text
            assert r.json()["rows_deleted"]["turns"] == TURNS, r.json()
    app.state.engine.dispose()
    result["withdrawal_ms"] = summary(took)
    result["move_ms"] = summary(moved)
    if url.startswith("sqlite"):
        result["wal_mb_before_withdrawal"] = round(statistics.median(wal) / 2**20, 1)
        with sqlite3.connect(database, isolation_level=None) as db:
            started = time.perf_counter()
            db.execute("VACUUM")
            result["full_vacuum_ms"] = round((time.perf_counter() - started) * 1000, 1)
    return result


def summary(seconds: list[float]) -> dict:
    ms = sorted(s * 1000 for s in seconds)
    return {"n": len(ms), "median": round(statistics.median(ms), 1), "max": round(ms[-1], 1)}


def main() -> None:
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, SQLite {sqlite3.sqlite_version}",
        "participants": PARTICIPANTS,
        "turns_per_participant": TURNS,
        "load_average_1min_before": round(os.getloadavg()[0], 2),
    }
    cluster = postgres(durable=False)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for backend in ("sqlite", "postgresql"):
                url = (
                    cluster.new_database()
                    if backend == "postgresql"
                    else f"sqlite:///{Path(tmp) / 'study.sqlite'}"
                )
                results[backend] = measure(url, Path(tmp))
                print(backend, results[backend], flush=True)
    finally:
        cluster.stop()
    results["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    write_json("withdrawal", results)
    write_markdown("withdrawal", render(results))


def render(results: dict) -> str:
    s, p = results["sqlite"], results["postgresql"]
    lines = [
        "# Withdrawal on a study of realistic size",
        "",
        f"{results['participants']} finished participants of the default protocol "
        f"({results['turns_per_participant']} turns each); {s['withdrawal_ms']['n']} withdrawn "
        f"one after another through the API, in-process (no network), {MOVES_BETWEEN} moves of a "
        f"participant still playing before each; {results['machine']}.",
        "",
        "The machine is shared: the 1-minute load average was "
        f"{results['load_average_1min_before']} before and {results['load_average_1min_after']}"
        " after (on 2 CPUs); a quiet machine is faster, the ratios below hold better.",
        "",
        "| | withdrawal, median (ms) | withdrawal, max (ms) | one move, median (ms) |",
        "| --- | --- | --- | --- |",
        f"| SQLite ({s['database_mb']} MB, WAL {s['wal_mb_before_withdrawal']} MB before): "
        f"delete, zero, give pages back, empty the WAL | {s['withdrawal_ms']['median']} "
        f"| {s['withdrawal_ms']['max']} | {s['move_ms']['median']} |",
        f"| PostgreSQL: delete | {p['withdrawal_ms']['median']} | {p['withdrawal_ms']['max']} "
        f"| {p['move_ms']['median']} |",
        "",
        f"On SQLite every move waits while a withdrawal runs: a withdrawal took as long as "
        f"{s['withdrawal_ms']['median'] / s['move_ms']['median']:.1f} moves (medians). A full "
        f"VACUUM of the same database, which would also rewrite pages that merely might hold a "
        f"stale copy, took {s['full_vacuum_ms']} ms, "
        f"{s['full_vacuum_ms'] / s['withdrawal_ms']['median']:.1f} times the withdrawal, and "
        "grows with the study.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
