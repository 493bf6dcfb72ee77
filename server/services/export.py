"""Tidy CSV exports (SPEC §4). Column names are a contract with ``analysis``; keep them.

- rounds: one row per analysed round (practice excluded), with at least ``participant_id,
  opponent, condition, block_order, round_index, own_objective, success``.
- turns: one row per resolved turn, practice included (``block_order`` 0, opponent ``random``).
- surveys: long form, ``participant_id, opponent, block_order, item, response``.
- participants: one row per participant, with recruitment ids and the artefacts played.

An export reads one snapshot through the read-only engine (no write lock) with Core queries,
row by row, and writes CSV as it goes: :func:`write_export` is what a route runs in a child
process (``server.offload``), so that neither its lock nor its CPU holds up a move. Overdue
timeouts are resolved before, by the route (``admin.resolve_overdue``). Text cells that a
spreadsheet would read as a formula are neutralised (:func:`neutralise`) in the exports whose
text can come from outside (participants: demographics, URL parameters, user agent; surveys:
the protocol's item keys); the rounds and turns exports hold only what the server wrote.
"""

from __future__ import annotations

import csv
import io
import itertools
from collections.abc import Container, Iterable, Iterator
from datetime import datetime, timedelta
from typing import BinaryIO

from sqlalchemy import Connection, String, case, select, type_coerce
from sqlalchemy.orm import Session

from server.db import make_engine
from server.models import (
    Block,
    OpponentSwitch,
    Participant,
    Round,
    Study,
    SurveyResponse,
    Turn,
)
from server.services.studies import protocol_of
from study_protocol.schema import ADAPTIVE

ROUND_COLUMNS = (
    "participant_id",
    "opponent",
    "condition",
    "block_order",
    "round_index",
    "own_objective",
    "success",
    "opponent_objective",
    "outcome",
    "opponent_success",
    "participant_score",
    "opponent_score",
    "timed_out_turns",
    "inactive",
    "artefact_sha256",
    "started_at",
    "ended_at",
    "participant_status",
    #: The opponent type played in the round: the block's, or an adaptive block's before or
    #: after its switch (``artefact_sha256`` is then that round's too).
    "opponent_played",
)
#: An adaptive block's decision after its warm-up (issue 32): one row per adaptive block past it.
SWITCH_COLUMNS = (
    "participant_id",
    "block_order",
    "round_index",
    "warmup_rounds",
    "closest",
    "posterior_non_te",
    "posterior_pos_te",
    "posterior_neg_te",
    "posterior_random",
    "from_opponent",
    "to_opponent",
    "switched",
    "from_sha256",
    "to_sha256",
    "decided_at",
)
#: A web study's rounds also say who sat across (SPEC §7; analysis.data.PARTNER_COLUMNS):
#: ``partner_id`` the partner's participant id (blank for an agent), ``partner_kind`` agent,
#: human or agent_fallback, ``partner_inactive`` one of the partner's idle rounds that ended
#: the pair. Each person's row is from their own side. (After ROUND_COLUMNS, which a robot
#: study's trials share.)
PARTNER_ROUND_COLUMNS = ("partner_id", "partner_kind", "partner_inactive")
TURN_COLUMNS = (
    "participant_id",
    "opponent",
    "block_order",
    "round_index",
    "turn_index",
    "participant_action",
    "opponent_action",
    "participant_x_before",
    "participant_y_before",
    "opponent_x_before",
    "opponent_y_before",
    "participant_x_after",
    "participant_y_after",
    "opponent_x_after",
    "opponent_y_after",
    "timed_out",
    "opened_at",
    "deadline",
    "action_received_at",
    "resolved_at",
    "client_reaction_ms",
    "opponent_p_left",
    "opponent_p_straight",
    "opponent_p_right",
    "opponent_te",
    "reopened_after_restart",
    # a human partner's side of the turn (blank against an agent)
    "partner_reaction_ms",
    "partner_timed_out",
)
SURVEY_COLUMNS = (
    "participant_id",
    "opponent",
    "block_order",
    "item",
    "response",
    "submitted_at",
)
PARTICIPANT_COLUMNS = (
    "participant_id",
    "arrival_index",
    "stage",
    "status",
    "consent_at",
    "completed_at",
    "last_seen_at",
    "age",
    "gender",
    "block_order",
    "artefact_non_te",
    "artefact_pos_te",
    "artefact_neg_te",
    "prolific_pid",
    "study_id",
    "session_id",
    "url_params",
    "protocol_sha256",
    "user_agent",
    "simulated",
    "platform_status",
)
EXPORTS = ("rounds", "turns", "surveys", "participants")
#: A study with an adaptive block's exports: also its blocks' decisions (docs/types.md).
ADAPTIVE_EXPORTS = (*EXPORTS, "switches")
#: A robot study's exports: also the streamed positions.
ROBOT_EXPORTS = (*EXPORTS, "track")
#: The participants export's columns that identify a person outside the study (the
#: recruitment platform's ids, every URL parameter, the browser's user agent): left out of a
#: de-identified copy (the archive's default).
IDENTIFYING = ("prolific_pid", "study_id", "session_id", "url_params", "user_agent")


def _iso(value: str | datetime | None) -> str:
    """A stored UTC time as ISO 8601: SQLite's text (read as it is, see :func:`_stored`) or
    PostgreSQL's naive UTC datetime."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value.replace(" ", "T", 1) + "+00:00"
    return value.isoformat(timespec="microseconds") + "+00:00"


def _stored(column):
    """A time column as the database gives it, without parsing it into a datetime and back
    (the largest cost of a turns export)."""
    return type_coerce(column, String)


def _b(value) -> int | str:
    return "" if value is None else int(value)


def status_column(study: Study, now: datetime):
    """finished / active / abandoned, in SQL (see ``assignment.is_abandoned``)."""
    minutes = protocol_of(study).participation.abandon_after_minutes
    cutoff = now - timedelta(minutes=minutes)
    return case(
        (Participant.stage == "complete", "finished"),
        (Participant.last_seen_at < cutoff, "abandoned"),
        else_="active",
    )


# What each export selects, in the order of its columns (a few computed ones aside).
_ROUNDS = (
    Participant.public_id, Block.opponent, Round.condition, Block.position, Round.index,
    Round.participant_objective, Round.participant_success, Round.opponent_objective,
    Round.outcome, Round.opponent_success, Round.participant_score, Round.opponent_score,
    Round.timed_out_turns, Round.inactive, Block.artefact_sha256, _stored(Round.started_at),
    _stored(Round.ended_at), Round.partner_public_id, Round.partner_kind, Round.partner_inactive,
)  # fmt: skip
_TURNS = (
    Participant.public_id, Block.opponent, Block.position, Round.index, Turn.index,
    Turn.participant_action, Turn.opponent_action,
    Turn.participant_x_before, Turn.participant_y_before,
    Turn.opponent_x_before, Turn.opponent_y_before,
    Turn.participant_x_after, Turn.participant_y_after,
    Turn.opponent_x_after, Turn.opponent_y_after, Turn.timed_out,
    _stored(Turn.opened_at), _stored(Turn.deadline), _stored(Turn.action_received_at),
    _stored(Turn.resolved_at),
    Turn.client_reaction_ms, Turn.opponent_p_left, Turn.opponent_p_straight,
    Turn.opponent_p_right, Turn.opponent_te, Turn.reopened_after_restart,
    Turn.partner_reaction_ms, Turn.partner_timed_out,
)  # fmt: skip
_SURVEYS = (
    Participant.public_id, Block.opponent, Block.position, SurveyResponse.item,
    SurveyResponse.response, _stored(SurveyResponse.submitted_at),
)  # fmt: skip
_PARTICIPANTS = (
    Participant.id, Participant.public_id, Participant.arrival_index, Participant.stage,
    _stored(Participant.consent_at), _stored(Participant.completed_at),
    _stored(Participant.last_seen_at),
    Participant.age, Participant.gender, Participant.block_order, Participant.url_params,
    Participant.protocol_sha256, Participant.user_agent, Participant.simulated,
    Participant.platform_status,
)  # fmt: skip


#: Rows fetched, and CSV written, at a time.
BATCH = 5000


def _batched(connection: Connection, query):
    return connection.execution_options(yield_per=BATCH).execute(query)


def _type_of_artefact(study: Study) -> dict[str, str]:
    return {e["sha256"]: kind for kind, entries in study.artefacts.items() for e in entries}


def round_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(
            *_ROUNDS,
            status_column(study, now),
            OpponentSwitch.round_index,
            OpponentSwitch.from_sha256,
        )
        .join(Block, Block.participant_id == Participant.id)
        .join(Round, Round.block_id == Block.id)
        .outerjoin(
            OpponentSwitch,
            (OpponentSwitch.block_id == Block.id) & OpponentSwitch.switched.is_(True),
        )
        .where(Participant.study_id == study.id, Block.position > 0, Round.ended_at.is_not(None))
        .order_by(Participant.arrival_index, Block.position, Round.index)
    )
    type_of = _type_of_artefact(study)
    for row in _batched(connection, query):
        (*first, success, theirs, outcome, their_success, p_score, o_score, timeouts,
         inactive, artefact, started, ended, partner, kind, dropped, status, switch_round,
         before) = row  # fmt: skip
        kind = kind or "agent"  # rounds stored before human partners
        if switch_round is not None and first[4] < switch_round:
            artefact = before  # an adaptive block's round before its switch
        played = type_of.get(artefact, first[1])
        yield (
            *first, _b(success), theirs, outcome, _b(their_success), p_score, o_score,
            timeouts, _b(inactive), "" if kind == "human" else artefact, _iso(started),
            _iso(ended), status, played, partner or "", kind, _b(dropped),
        )  # fmt: skip


def switch_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(
            Participant.public_id,
            Block.position,
            OpponentSwitch.round_index,
            OpponentSwitch.warmup_rounds,
            OpponentSwitch.closest,
            OpponentSwitch.posterior,
            OpponentSwitch.from_opponent,
            OpponentSwitch.to_opponent,
            OpponentSwitch.switched,
            OpponentSwitch.from_sha256,
            OpponentSwitch.to_sha256,
            _stored(OpponentSwitch.decided_at),
        )
        .join(Block, Block.participant_id == Participant.id)
        .join(OpponentSwitch, OpponentSwitch.block_id == Block.id)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index, Block.position)
    )
    for (public_id, position, first, warmup, closest, posterior, before, after, switched,
         from_sha, to_sha, decided) in connection.execute(query):  # fmt: skip
        posterior = posterior or {}
        yield (
            public_id, position, first, warmup, closest or "",
            *(_none(posterior.get(t)) for t in ("non_te", "pos_te", "neg_te", "random")),
            before, after, _b(switched), from_sha, to_sha, _iso(decided),
        )  # fmt: skip


def turn_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(*_TURNS)
        .join(Block, Block.participant_id == Participant.id)
        .join(Round, Round.block_id == Block.id)
        .join(Turn, Turn.round_id == Round.id)
        .where(Participant.study_id == study.id, Turn.resolved_at.is_not(None))
        .order_by(Participant.arrival_index, Block.position, Round.index, Turn.index)
    )
    for row in _batched(connection, query):
        yield (
            *row[:15], _b(row[15]), _iso(row[16]), _iso(row[17]), _iso(row[18]),
            _iso(row[19]), _none(row[20]), *row[21:25], _b(row[25]), _none(row[26]),
            _b(row[27]),
        )  # fmt: skip


def _none(value):
    return "" if value is None else value


def survey_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    query = (
        select(*_SURVEYS)
        .join(Block, Block.participant_id == Participant.id)
        .join(SurveyResponse, SurveyResponse.block_id == Block.id)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index, Block.position, SurveyResponse.id)
    )
    for *row, submitted in _batched(connection, query):
        yield (*row, _iso(submitted))


def participant_rows(connection: Connection, study: Study, now: datetime) -> Iterator[tuple]:
    artefacts: dict[int, dict[str, str]] = {}
    for participant_id, opponent, sha256 in connection.execute(
        select(Block.participant_id, Block.opponent, Block.artefact_sha256)
        .join(Participant)
        .where(Participant.study_id == study.id)
    ):
        artefacts.setdefault(participant_id, {})[opponent] = sha256
    query = (
        select(*_PARTICIPANTS, status_column(study, now))
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index)
    )
    for row in _batched(connection, query):
        (key, public_id, arrival, stage, consent, completed, seen, age, gender, order, params,
         protocol, agent, simulated, platform_status, status) = row  # fmt: skip
        played = artefacts.get(key, {})
        params = params or {}
        yield (
            public_id, arrival, stage, status, _iso(consent), _iso(completed), _iso(seen),
            _none(age), gender or "", "|".join(order), played.get("non_te", ""),
            played.get("pos_te", ""), played.get("neg_te", ""),
            params.get("PROLIFIC_PID", ""), params.get("STUDY_ID", ""),
            params.get("SESSION_ID", ""),
            "&".join(f"{k}={v}" for k, v in sorted(params.items())), protocol, agent or "",
            _b(simulated), platform_status or "",
        )  # fmt: skip


#: kind: (columns, rows, whether text from outside may be in it)
_SOURCES = {
    "rounds": (ROUND_COLUMNS + PARTNER_ROUND_COLUMNS, round_rows, False),
    "turns": (TURN_COLUMNS, turn_rows, False),
    "surveys": (SURVEY_COLUMNS, survey_rows, True),
    "participants": (PARTICIPANT_COLUMNS, participant_rows, True),
}


def exports_of(study: Study) -> tuple[str, ...]:
    """The CSV exports a study's export folder and archive hold."""
    return ADAPTIVE_EXPORTS if ADAPTIVE in protocol_of(study).blocks.opponents else EXPORTS


def sources_of(study: Study) -> dict:
    """The exports of a study: a robot study's trials, decisions and track in place of rounds
    and turns (server/robot/export.py), in the round columns where they mean the same."""
    protocol = protocol_of(study)
    if ADAPTIVE in protocol.blocks.opponents:
        return {**_SOURCES, "switches": (SWITCH_COLUMNS, switch_rows, False)}
    if not protocol.is_robot:
        return _SOURCES
    from server.robot.export import sources

    return {**_SOURCES, **sources(ROUND_COLUMNS)}


#: A cell starting with one of these is a formula to a spreadsheet (CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r", "\n", "|")


def neutralise(value):
    """Text a spreadsheet would run as a formula, prefixed with ``'`` so it stays text.

    Only strings are touched: numbers (negative ones too) stay numbers.
    """
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        return "'" + value
    return value


def write_csv(
    connection: Connection,
    study: Study,
    kind: str,
    now: datetime,
    out: BinaryIO,
    participants: Container[str] | None = None,
    identifiers: bool = True,
) -> int:
    """One export as UTF-8 CSV into ``out``, a batch of rows at a time; returns the rows.
    ``participants``: only the rows of these (public ids), e.g. the finished ones;
    ``identifiers=False``: without the :data:`IDENTIFYING` columns."""
    columns, rows, outside_text = sources_of(study)[kind]
    records: Iterable[tuple] = rows(connection, study, now)
    if participants is not None:
        records = (row for row in records if row[0] in participants)
    if not identifiers:
        kept = [i for i, name in enumerate(columns) if name not in IDENTIFYING]
        columns = tuple(columns[i] for i in kept)
        records = (tuple(row[i] for i in kept) for row in records)
    if outside_text:
        records = (tuple(neutralise(v) for v in row) for row in records)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    written = 0
    records = iter(records)
    while batch := list(itertools.islice(records, BATCH)):
        writer.writerows(batch)
        written += len(batch)
        out.write(text.getvalue().encode())
        text.seek(0)
        text.truncate()
    out.write(text.getvalue().encode())
    return written


def real_participants(connection: Connection, study: Study) -> set[str]:
    """The public ids of the study's participants who are no test data."""
    return set(
        connection.scalars(
            select(Participant.public_id).where(
                Participant.study_id == study.id, Participant.simulated.is_(False)
            )
        )
    )


def write_export(
    out: BinaryIO, database_url: str, code: str, kind: str, now: str, include_simulated=False
) -> None:
    """The child process's job: the export of study ``code`` as of ``now`` (ISO), to ``out``;
    simulated participants only with ``include_simulated``.

    One read-only transaction (a snapshot), so the rows are consistent among themselves.
    """
    engine = make_engine(database_url, read_only=True)
    try:
        with engine.connect() as connection, connection.begin():
            study = Session(connection).scalars(select(Study).where(Study.code == code)).one()
            keep = None if include_simulated else real_participants(connection, study)
            write_csv(connection, study, kind, datetime.fromisoformat(now), out, keep)
    finally:
        engine.dispose()
