"""A finished study's data written straight into a study database, for load tests and benchmarks
that need a database the size of a real study (300 participants: some 450,000 turns) without
playing it for hours.

The rows follow the rules (positions, outcomes and scores come from ``agents.rules``) with
random moves on both sides, objectives balanced in groups of 4 and balanced block orders; they
are added in bulk as finished participants (with their surveys) of an existing study, through
the database driver (an ORM insert would take minutes for 450,000 turns). SQLite only: the
benchmarks that need it run on SQLite.
"""

from __future__ import annotations

import itertools
import json
import secrets
import sqlite3
from datetime import UTC, datetime, timedelta

import numpy as np

from agents import rules
from server.services.assignment import OBJECTIVE_PAIRS
from server.services.backup import sqlite_path
from server.services.participants import token_hash

TURN_SECONDS = 0.8  # how long a seeded turn took
BATCH = 50_000  # turns per insert

COLUMNS = {
    "participants": (
        "id public_id study_id token_sha256 arrival_index seed stage current_block block_order "
        "url_params recruitment_id last_seen_at paused idle_rounds consent_at age gender "
        "user_agent completed_at protocol_sha256 move_count"
    ),
    "blocks": (
        "id participant_id position opponent artefact_sha256 rounds started_at finished_at "
        "participant_score opponent_score rounds_played timed_out_turns inactive_rounds"
    ),
    "rounds": (
        'id block_id "index" participant_objective opponent_objective condition '
        "participant_start opponent_start started_at ended_at outcome participant_success "
        "opponent_success participant_score opponent_score timed_out_turns inactive"
    ),
    "turns": (
        'id round_id "index" opened_at deadline participant_x_before participant_y_before '
        "opponent_x_before opponent_y_before resolved_at participant_action opponent_action "
        "participant_x_after participant_y_after opponent_x_after opponent_y_after timed_out "
        "action_received_at client_reaction_ms opponent_p_left opponent_p_straight "
        "opponent_p_right opponent_te reopened_after_restart"
    ),
    "survey_responses": "id participant_id block_id item response submitted_at",
}


def _when(moment: datetime) -> str:
    """As SQLAlchemy stores a UTC datetime in SQLite."""
    return moment.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S.%f")


def seed_finished_participants(
    database_url: str, code: str, participants: int, rounds: int | None = None, seed: int = 0
) -> int:
    """Add ``participants`` finished participants to study ``code``, ``rounds`` a block (default:
    the protocol's); returns the turns added."""
    connection = sqlite3.connect(sqlite_path(database_url), timeout=60)
    try:
        study_id, protocol_json, protocol_sha256, artefacts = connection.execute(
            "SELECT id, protocol_json, protocol_sha256, artefacts FROM studies WHERE code = ?",
            (code,),
        ).fetchone()
        protocol = json.loads(protocol_json)
        artefacts = json.loads(artefacts)
        if rounds is not None:
            protocol["blocks"]["rounds"] = rounds
        seeder = _Seeder(connection, study_id, protocol, protocol_sha256, artefacts, seed)
        for _ in range(participants):
            seeder.participant()
        seeder.flush()
        connection.commit()
        return seeder.turns_written
    finally:
        connection.close()


class _Seeder:
    def __init__(self, connection, study_id, protocol, protocol_sha256, artefacts, seed):
        self.connection, self.study_id = connection, study_id
        self.protocol_sha256, self.artefacts = protocol_sha256, artefacts
        self.rounds_per_block = protocol["blocks"]["rounds"]
        self.practice = protocol["practice"]["rounds"]
        self.items = [item["key"] for item in protocol["survey"]["items"]]
        self.orders = list(itertools.permutations(protocol["blocks"]["opponents"]))
        self.rng = np.random.default_rng(seed)
        self.ids = {
            table: connection.execute(f"SELECT COALESCE(MAX(id), 0) + 1 FROM {table}").fetchone()[0]
            for table in COLUMNS
        }
        self.arrival = connection.execute(
            "SELECT COALESCE(MAX(arrival_index), 0) FROM participants WHERE study_id = ?",
            (study_id,),
        ).fetchone()[0]
        self.rows = {table: [] for table in COLUMNS}
        self.turns_written = 0
        self.clock = datetime(2026, 1, 5, 9, 0, tzinfo=UTC)

    def next_id(self, table: str) -> int:
        self.ids[table] += 1
        return self.ids[table] - 1

    def participant(self) -> None:
        self.arrival += 1
        participant_id = self.next_id("participants")
        order = list(self.orders[self.arrival % len(self.orders)])
        started = self.clock
        blocks = [(0, "random", "random", self.practice)] if self.practice else []
        for position, opponent in enumerate(order, start=1):
            choices = self.artefacts[opponent]
            sha256 = choices[int(self.rng.integers(len(choices)))]["sha256"]
            blocks.append((position, opponent, sha256, self.rounds_per_block))
        for position, opponent, sha256, rounds in blocks:
            self.block(participant_id, position, opponent, sha256, rounds)
        public_id = "p" + secrets.token_hex(4)
        self.rows["participants"].append(
            (participant_id, public_id, self.study_id, token_hash(secrets.token_urlsafe(24)),
             self.arrival, int(self.rng.integers(2**31)), "complete", len(order),
             json.dumps(order), json.dumps({"PROLIFIC_PID": f"seeded-{public_id}"}),
             f"seeded-{public_id}", _when(self.clock), 0, 0, _when(started), 30, "Female",
             "seeded", _when(self.clock), self.protocol_sha256, 0)
        )  # fmt: skip
        self.clock += timedelta(minutes=1)
        if len(self.rows["turns"]) >= BATCH:
            self.flush()

    def block(self, participant_id, position, opponent, sha256, rounds) -> None:
        block_id = self.next_id("blocks")
        started, scores = self.clock, [0, 0]
        groups = -(-rounds // 4)
        pairs = self.rng.permuted(np.tile(np.arange(4), (groups, 1)), axis=1).ravel()[:rounds]
        starts = self.rng.integers(rules.COLUMNS, size=(rounds, 2))
        actions = self.rng.integers(3, size=(rounds, rules.TURNS, 2))
        for index in range(rounds):
            mine, theirs = OBJECTIVE_PAIRS[pairs[index]]
            self.round(block_id, index + 1, mine, theirs, starts[index], actions[index], scores)
        self.rows["blocks"].append(
            (block_id, participant_id, position, opponent, sha256, rounds, _when(started),
             _when(self.clock), scores[0], scores[1], rounds, 0, 0)
        )  # fmt: skip
        if position > 0:
            for item in self.items:
                self.rows["survey_responses"].append(
                    (self.next_id("survey_responses"), participant_id, block_id, item,
                     int(self.rng.integers(1, 6)), _when(self.clock))
                )  # fmt: skip

    def round(self, block_id, index, mine, theirs, starts, actions, scores) -> None:
        round_id = self.next_id("rounds")
        x1, x2 = int(starts[0]), int(starts[1])
        p1, p2 = rules.start_position("p1", x1), rules.start_position("p2", x2)
        started = self.clock
        for turn, (i1, i2) in enumerate(actions, start=1):
            a1, a2 = rules.ACTIONS[i1], rules.ACTIONS[i2]
            after1, after2 = rules.move("p1", p1, a1), rules.move("p2", p2, a2)
            opened, deadline = _when(self.clock), _when(self.clock + timedelta(seconds=5))
            self.clock += timedelta(seconds=TURN_SECONDS)
            resolved = _when(self.clock)
            self.rows["turns"].append(
                (self.next_id("turns"), round_id, turn, opened, deadline, p1.x, p1.y, p2.x, p2.y,
                 resolved, a1, a2, after1.x, after1.y, after2.x, after2.y, 0, resolved, 700.0,
                 1 / 3, 1 / 3, 1 / 3, 0.0, 0)
            )  # fmt: skip
            p1, p2 = after1, after2
        outcome = rules.outcome(p1, p2)
        success = rules.success(mine, outcome), rules.success(theirs, outcome)
        scores[0] += success[0]
        scores[1] += success[1]
        self.rows["rounds"].append(
            (round_id, block_id, index, mine, theirs, rules.condition(mine, theirs), x1, x2,
             _when(started), _when(self.clock), outcome, int(success[0]), int(success[1]),
             scores[0], scores[1], 0, 0)
        )  # fmt: skip
        self.clock += timedelta(seconds=2)

    def flush(self) -> None:
        self.turns_written += len(self.rows["turns"])
        for table in ("participants", "blocks", "rounds", "turns", "survey_responses"):
            rows = self.rows[table]
            if rows:
                columns = COLUMNS[table].split()
                marks = ", ".join("?" * len(columns))
                self.connection.executemany(
                    f"INSERT INTO {table} ({', '.join(columns)}) VALUES ({marks})", rows
                )
            self.rows[table] = []
        self.connection.commit()
