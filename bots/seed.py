"""A finished study's data written straight into a study database, for load tests and benchmarks
that need a database the size of a real study (300 participants: some 450,000 turns) without
playing it for hours.

The rows follow the rules (positions, outcomes and scores come from ``agents.rules``) with
random moves on both sides, objectives balanced in groups of 4 and balanced block orders; they
are added in bulk as finished participants (with their surveys) of an existing study, through
the database driver (an ORM insert would take minutes for 450,000 turns). The columns are the
models' (``server.models``; a row that no longer fits its model is refused) and each value is
encoded by its column's type, as the server would write it. SQLite only: the benchmarks that
need it run on SQLite.
"""

from __future__ import annotations

import itertools
import json
import secrets
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from operator import itemgetter

import numpy as np
from sqlalchemy.dialects import sqlite

from agents import rules
from server.models import Base
from server.services.assignment import OBJECTIVE_PAIRS
from server.services.backup import sqlite_path
from server.services.participants import token_hash

TURN_SECONDS = 0.8  # how long a seeded turn took
BATCH = 50_000  # turns per insert
TABLES = ("participants", "blocks", "rounds", "turns", "survey_responses")  # in insert order
_SQLITE = sqlite.dialect()


class _Table:
    """A model's table as the seeder writes it: the columns its rows give, each checked against
    the model, each value encoded as the model's column type encodes it for SQLite (a datetime as
    SQLAlchemy's text, a dict or list as JSON, a bool as 0/1)."""

    def __init__(self, name: str, given: list[str]):
        table = Base.metadata.tables[name]
        unknown = [column for column in given if column not in table.c]
        needed = [
            column.name
            for column in table.c
            if not (column.nullable or column.primary_key or column.name in given)
            and column.default is None
            and column.server_default is None
        ]
        if unknown or needed:
            raise ValueError(
                f"the seeder's {name} rows do not match the model: "
                f"unknown columns {unknown}, missing columns {needed}"
            )
        self.columns = given
        self.encoders = [
            (k, encode)
            for k, column in enumerate(given)
            if (encode := table.c[column].type.dialect_impl(_SQLITE).bind_processor(_SQLITE))
        ]
        quote = _SQLITE.identifier_preparer.quote
        self.sql = (
            f"INSERT INTO {quote(name)} ({', '.join(quote(c) for c in given)}) "
            f"VALUES ({', '.join('?' * len(given))})"
        )

    def encode(self, rows: list[dict]) -> Iterator[tuple]:
        columns = list(zip(*map(itemgetter(*self.columns), rows), strict=True))
        for k, encode in self.encoders:
            columns[k] = map(encode, columns[k])
        return zip(*columns, strict=True)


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
            for table in TABLES
        }
        self.arrival = connection.execute(
            "SELECT COALESCE(MAX(arrival_index), 0) FROM participants WHERE study_id = ?",
            (study_id,),
        ).fetchone()[0]
        self.rows: dict[str, list[dict]] = {table: [] for table in TABLES}
        self.tables: dict[str, _Table] = {}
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
            dict(id=participant_id, public_id=public_id, study_id=self.study_id,
                 token_sha256=token_hash(secrets.token_urlsafe(24)), arrival_index=self.arrival,
                 seed=int(self.rng.integers(2**31)), stage="complete", current_block=len(order),
                 block_order=order, url_params={"PROLIFIC_PID": f"seeded-{public_id}"},
                 recruitment_id=f"seeded-{public_id}", last_seen_at=self.clock, paused=False,
                 idle_rounds=0, consent_at=started, age=30, gender="Female", user_agent="seeded",
                 completed_at=self.clock, protocol_sha256=self.protocol_sha256, move_count=0)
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
            dict(id=block_id, participant_id=participant_id, position=position,
                 opponent=opponent, artefact_sha256=sha256, rounds=rounds, started_at=started,
                 finished_at=self.clock, participant_score=scores[0],
                 opponent_score=scores[1], rounds_played=rounds, timed_out_turns=0,
                 inactive_rounds=0)
        )  # fmt: skip
        if position > 0:
            for item in self.items:
                self.rows["survey_responses"].append(
                    dict(id=self.next_id("survey_responses"), participant_id=participant_id,
                         block_id=block_id, item=item, response=int(self.rng.integers(1, 6)),
                         submitted_at=self.clock)
                )  # fmt: skip

    def round(self, block_id, index, mine, theirs, starts, actions, scores) -> None:
        round_id = self.next_id("rounds")
        x1, x2 = int(starts[0]), int(starts[1])
        p1, p2 = rules.start_position("p1", x1), rules.start_position("p2", x2)
        started = self.clock
        for turn, (i1, i2) in enumerate(actions, start=1):
            a1, a2 = rules.ACTIONS[i1], rules.ACTIONS[i2]
            after1, after2 = rules.move("p1", p1, a1), rules.move("p2", p2, a2)
            opened, deadline = self.clock, self.clock + timedelta(seconds=5)
            self.clock += timedelta(seconds=TURN_SECONDS)
            self.rows["turns"].append(
                dict(id=self.next_id("turns"), round_id=round_id, index=turn, opened_at=opened,
                     deadline=deadline, participant_x_before=p1.x, participant_y_before=p1.y,
                     opponent_x_before=p2.x, opponent_y_before=p2.y, resolved_at=self.clock,
                     participant_action=a1, opponent_action=a2, participant_x_after=after1.x,
                     participant_y_after=after1.y, opponent_x_after=after2.x,
                     opponent_y_after=after2.y, timed_out=False, action_received_at=self.clock,
                     client_reaction_ms=700.0, opponent_p_left=1 / 3, opponent_p_straight=1 / 3,
                     opponent_p_right=1 / 3, opponent_te=0.0, reopened_after_restart=False)
            )  # fmt: skip
            p1, p2 = after1, after2
        outcome = rules.outcome(p1, p2)
        success = rules.success(mine, outcome), rules.success(theirs, outcome)
        scores[0] += success[0]
        scores[1] += success[1]
        self.rows["rounds"].append(
            dict(id=round_id, block_id=block_id, index=index, participant_objective=mine,
                 opponent_objective=theirs, condition=rules.condition(mine, theirs),
                 participant_start=x1, opponent_start=x2, started_at=started,
                 ended_at=self.clock, outcome=outcome, participant_success=bool(success[0]),
                 opponent_success=bool(success[1]), participant_score=scores[0],
                 opponent_score=scores[1], timed_out_turns=0, inactive=False)
        )  # fmt: skip
        self.clock += timedelta(seconds=2)

    def flush(self) -> None:
        self.turns_written += len(self.rows["turns"])
        for name in TABLES:
            rows = self.rows[name]
            if rows:
                if name not in self.tables:
                    self.tables[name] = _Table(name, list(rows[0]))
                table = self.tables[name]
                self.connection.executemany(table.sql, table.encode(rows))
            self.rows[name] = []
        self.connection.commit()
