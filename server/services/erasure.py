"""Erasure: a withdrawn participant's rows deleted so that their bytes go too, and the
withdrawal log that makes a restored backup forget them again.

SQLite keeps what it deletes unless told otherwise. ``secure_delete`` (``server.db``) overwrites
deleted rows and freed pages with zeros; the incremental vacuum gives the freed pages back to
the file system; and the WAL file, whose older frames hold the pages as they were before the
deletion, is checkpointed into the database and truncated to nothing. PostgreSQL only marks
deleted rows dead (what its VACUUM does and does not do: docs/deployment.md).

The log is the ``withdrawals`` table; a SQLite database also keeps it in a file beside itself
(``study.sqlite-withdrawals.jsonl``), which outlives a database file that is lost or broken and
is what ``corridor restore`` re-applies when it restores into the same place.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path

from sqlalchemy import case, delete, or_, select, text, update
from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import Session

from server.errors import ServiceError
from server.keys import private_file
from server.models import (
    Block,
    LobbyEntry,
    OpponentSwitch,
    Pair,
    Participant,
    Round,
    Study,
    SurveyResponse,
    Turn,
    Withdrawal,
)
from server.robot.models import RobotSession, Step, TrackSample, Trial

logger = logging.getLogger(__name__)


class LogUnavailable(ServiceError):
    """The withdrawal log file cannot be written: nothing is deleted."""

    status_code = 503


@dataclass(frozen=True)
class Entry:
    """One withdrawal as the log holds it: whose, when, why, how many rows, and the keyed hash
    of their recruitment id that keeps the person from enrolling again (nothing else)."""

    study: str
    participant_public_id: str
    withdrawn_at: datetime
    reason: str
    rows_deleted: dict[str, int]
    recruitment_sha256: str | None = None
    step: str | None = None  # how far they had come (the monitor's funnel)

    @classmethod
    def of(cls, row: Withdrawal, study: str) -> Entry:
        return cls(
            study,
            row.participant_public_id,
            row.withdrawn_at,
            row.reason,
            row.rows_deleted,
            row.recruitment_sha256,
            row.step,
        )

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "withdrawn_at": self.withdrawn_at.isoformat()})

    @classmethod
    def from_json(cls, line: str) -> Entry:
        fields = json.loads(line)
        return cls(**{**fields, "withdrawn_at": datetime.fromisoformat(fields["withdrawn_at"])})


def delete_rows(session: Session, participant_id: int) -> dict[str, int]:
    """Delete the participant's turns, rounds, survey answers, blocks and row, and a robot
    session's rows (uncommitted)."""
    block_ids = select(Block.id).where(Block.participant_id == participant_id)
    round_ids = select(Round.id).where(Round.block_id.in_(block_ids))
    robot_sessions = select(RobotSession.id).where(RobotSession.participant_id == participant_id)
    trial_ids = select(Trial.id).where(Trial.session_id.in_(robot_sessions))
    statements = (
        # an in-person robot session's (server/robot/): its track, decisions, trials, session
        ("robot_track", delete(TrackSample).where(TrackSample.trial_id.in_(trial_ids))),
        ("robot_steps", delete(Step).where(Step.trial_id.in_(trial_ids))),
        ("robot_trials", delete(Trial).where(Trial.session_id.in_(robot_sessions))),
        (
            "robot_sessions",
            delete(RobotSession).where(RobotSession.participant_id == participant_id),
        ),
        # a human block's lobby entries; the pairs keep the partner's side (the seat emptied)
        ("lobby_entries", delete(LobbyEntry).where(LobbyEntry.participant_id == participant_id)),
        ("pair_seats", _empty_seat(participant_id)),
        ("partner_ids", _new_partner_id(participant_id)),
        ("turns", delete(Turn).where(Turn.round_id.in_(round_ids))),
        ("rounds", delete(Round).where(Round.block_id.in_(block_ids))),
        (
            "survey_responses",
            delete(SurveyResponse).where(SurveyResponse.participant_id == participant_id),
        ),
        (
            "opponent_switches",
            delete(OpponentSwitch).where(OpponentSwitch.block_id.in_(block_ids)),
        ),
        ("blocks", delete(Block).where(Block.participant_id == participant_id)),
        ("participants", delete(Participant).where(Participant.id == participant_id)),
    )
    return {
        name: session.execute(statement.execution_options(synchronize_session=False)).rowcount
        for name, statement in statements
    }


def _new_partner_id(participant_id: int):
    """The partner's rounds name a new pseudonym for the withdrawn person instead of their
    participant code (which the debrief tells them to quote): still one partner in the crossed
    model, no longer theirs."""
    gone = select(Participant.public_id).where(Participant.id == participant_id)
    return (
        update(Round)
        .where(Round.partner_public_id == gone.scalar_subquery())
        .values(partner_public_id=f"w{secrets.token_hex(4)}")
    )


def _empty_seat(participant_id: int):
    """The participant's seat in their pairs emptied (the partner's rows keep the pair)."""
    mine = (Pair.first_id == participant_id, Pair.second_id == participant_id)
    return (
        update(Pair)
        .where(or_(*mine))
        .values(
            first_id=case((mine[0], None), else_=Pair.first_id),
            second_id=case((mine[1], None), else_=Pair.second_id),
        )
    )


def give_back_pages(session: Session) -> None:
    """SQLite: hand the pages a deletion freed (zeroed already) back to the file system."""
    if session.get_bind().dialect.name != "sqlite":
        return
    free = session.execute(text("PRAGMA freelist_count")).scalar_one()
    for _ in range(free):  # Python's sqlite3 runs one step of this pragma, which frees one page
        session.execute(text("PRAGMA incremental_vacuum"))


def empty_wal(sessions, wait: float = 30.0, pause: float = 0.1) -> bool:
    """SQLite: copy every frame of the WAL into the database file and truncate the WAL file.

    Each try holds the sessions' lock (no request of this process writes meanwhile) and does
    not wait: a reader still on an older snapshot (a long export) makes it fail at once, and
    it is tried again after ``pause`` s, so moves go on in between. After ``wait`` s it gives
    up (logged); the old frames then stay until the next withdrawal, or until the server's next
    start (SQLite deletes the WAL file when the last connection to the database closes).
    """
    deadline = time.monotonic() + wait
    while True:
        with sessions() as session:
            engine = session.get_bind()
            if engine.dialect.name != "sqlite":
                return True
            raw = engine.raw_connection()
            try:
                sqlite = raw.driver_connection
                patience = sqlite.execute("PRAGMA busy_timeout").fetchone()[0]
                sqlite.execute("PRAGMA busy_timeout=0")
                try:
                    busy = sqlite.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0]
                finally:
                    sqlite.execute(f"PRAGMA busy_timeout={int(patience)}")
            finally:
                raw.close()
        if not busy:
            return True
        if time.monotonic() >= deadline:
            logger.warning(
                "withdrawal: a reader held an older snapshot for %.0f s; the WAL file still "
                "holds pages as they were before the deletion",
                wait,
            )
            return False
        time.sleep(pause)


def log_file(url: str | URL) -> Path | None:
    """The withdrawal log file of a SQLite database (beside it); None for other databases."""
    url = make_url(url)
    if url.get_backend_name() != "sqlite" or url.database in (None, "", ":memory:"):
        return None
    database = Path(url.database)
    return database.with_name(database.name + "-withdrawals.jsonl")


def append_to_log_file(session: Session, entry: Entry) -> None:
    """Add the entry to the database's log file, on disk before the deletion commits.

    Written first, a line may name a participant whose withdrawal then failed to commit; a
    restore deletes them too, as the experimenter had asked. The other order could lose a line.
    """
    path = log_file(session.get_bind().url)
    if path is None:
        return
    try:
        private_file(path)
        with path.open("a", encoding="utf-8") as log:
            log.write(entry.to_json() + "\n")
            log.flush()
            os.fsync(log.fileno())
    except OSError as error:
        raise LogUnavailable(
            f"cannot write the withdrawal log {path}: {error.strerror or error}; "
            "nothing was deleted"
        ) from None


def read_log_file(path: Path) -> list[Entry]:
    """The entries of a log file; ValueError naming the line that is not one."""
    entries = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.strip():
            try:
                entries.append(Entry.from_json(line))
            except (ValueError, TypeError, KeyError) as error:
                raise ValueError(f"line {number} is not a withdrawal log entry ({error})") from None
    return entries


def read_log_table(session: Session) -> list[Entry]:
    rows = session.execute(select(Withdrawal, Study.code).join(Study).order_by(Withdrawal.id))
    return [Entry.of(row, code) for row, code in rows]


def apply_log(session: Session, entries: list[Entry]) -> list[str]:
    """Delete every logged participant still in the database (a restored copy), add the entries
    its own log lacks, and commit; returns the public ids of the participants deleted."""
    logged = {w.participant_public_id for w in session.scalars(select(Withdrawal))}
    studies = {s.code: s.id for s in session.scalars(select(Study))}
    erased = []
    for entry in entries:
        participant = session.scalar(
            select(Participant)
            .join(Study)
            .where(Participant.public_id == entry.participant_public_id, Study.code == entry.study)
        )
        if participant is not None:
            delete_rows(session, participant.id)
            erased.append(entry.participant_public_id)
        if entry.participant_public_id not in logged and entry.study in studies:
            session.add(
                Withdrawal(
                    study_id=studies[entry.study],
                    participant_public_id=entry.participant_public_id,
                    withdrawn_at=entry.withdrawn_at,
                    reason=entry.reason,
                    rows_deleted=entry.rows_deleted,
                    recruitment_sha256=entry.recruitment_sha256,
                    step=entry.step,
                )
            )
            logged.add(entry.participant_public_id)
    session.flush()
    give_back_pages(session)
    session.commit()
    return erased
