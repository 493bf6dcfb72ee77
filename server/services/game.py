"""The turn state machine, with deadlines kept in the database (SPEC §3–4).

A block, once started, runs on the server's clock. Each turn row is written when the turn opens,
with its deadline; it resolves when the participant's move arrives, or, once the deadline plus
the grace allowance has passed, as a timeout (the participant moves straight). Timeouts are
resolved lazily: every read or write of a participant first calls :func:`advance`, which plays
out whatever expired since (at the times it expired), so a closed tab does not stop the clock and
a refresh resumes the same turn with the time that is left.

When a round ends, the next round's first turn opens ``outcome_seconds`` later (the outcome is
on screen meanwhile). After ``idle_rounds_before_pause`` consecutive rounds with every turn timed
out, those rounds are flagged ``inactive`` and play pauses until the participant says they are
still there.

The opponent decides when the turn resolves, from a generator seeded by (participant seed,
block, round, turn): resolving the same turn again gives the same decision.

The machine works on :class:`server.rows.Row` objects that one query reads per request
(:func:`lock_participant`: the participant, locked, their blocks, and the current block's
latest two rounds with their turns); what it changes is written as the session commits, in one
commit per request.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import cache

import numpy as np
from sqlalchemy import Select, bindparam, select, update
from sqlalchemy.orm import Session

from agents import rules
from agents.rules import Position
from server import rows
from server.errors import Conflict, ServiceError
from server.models import Block, Participant, Round, Turn
from server.opponents import OpponentPool
from server.rows import Row
from server.services import ratelimit
from server.services.assignment import round_setup
from server.services.studies import artefact_path, know_protocol, participant_protocol, study_of
from study_protocol import Protocol

PARTICIPANTS, BLOCKS, ROUNDS, TURNS = (m.__table__ for m in (Participant, Block, Round, Turn))
#: The participant's columns that requests read (others, such as demographics, they only set).
PARTICIPANT_COLUMNS = tuple(
    PARTICIPANTS.c[name]
    for name in (
        "id", "public_id", "study_id", "seed", "stage", "current_block", "paused",
        "idle_rounds", "last_seen_at", "protocol_sha256", "move_window_start", "move_count",
    )
)  # fmt: skip
_P, _B, _R, _T = (
    tuple(column.key for column in columns)
    for columns in (PARTICIPANT_COLUMNS, BLOCKS.c, ROUNDS.c, TURNS.c)
)


@dataclass(frozen=True)
class Move:
    block: int
    round: int
    turn: int
    action: str
    client_reaction_ms: float | None = None


def _seconds(s: float) -> timedelta:
    return timedelta(seconds=s)


# A request's queries are made once: building a statement and its cache key cost more than
# running it. (One query joining all four tables repeated the participant's and the blocks'
# columns on every turn's row, and took longer than these two, on SQLite and PostgreSQL.)
@cache
def _participant_query(column: str) -> Select:
    return (
        select(*PARTICIPANT_COLUMNS, *BLOCKS.c)
        .join_from(PARTICIPANTS, BLOCKS, BLOCKS.c.participant_id == PARTICIPANTS.c.id)
        .where(PARTICIPANTS.c[column] == bindparam("key"))
        .order_by(BLOCKS.c.position)
        .with_for_update(of=PARTICIPANTS)
    )


@cache
def _current_rounds_query(column: str) -> Select:
    """The rounds of the participant's current block from the last ended one on, with their
    turns, newest first (what :func:`recent_rounds` reads), found by the participant's key."""
    current = BLOCKS.join(
        PARTICIPANTS,
        (PARTICIPANTS.c.id == BLOCKS.c.participant_id)
        & (BLOCKS.c.position == PARTICIPANTS.c.current_block),
    )
    rounds = current.join(
        ROUNDS, (ROUNDS.c.block_id == BLOCKS.c.id) & (ROUNDS.c.index >= BLOCKS.c.rounds_played)
    ).outerjoin(TURNS, TURNS.c.round_id == ROUNDS.c.id)
    return (
        select(*ROUNDS.c, *TURNS.c)
        .select_from(rounds)
        .where(PARTICIPANTS.c[column] == bindparam("key"))
        .order_by(ROUNDS.c.index.desc(), TURNS.c.index)
    )


@cache
def _rounds_query(latest: bool) -> Select:
    """A block's rounds with their turns, newest first: from ``first`` on, or only ``first``."""
    first = bindparam("first")
    index = ROUNDS.c.index >= first if latest else ROUNDS.c.index == first
    return (
        select(*ROUNDS.c, *TURNS.c)
        .outerjoin_from(ROUNDS, TURNS, TURNS.c.round_id == ROUNDS.c.id)
        .where(ROUNDS.c.block_id == bindparam("block"), index)
        .order_by(ROUNDS.c.index.desc(), TURNS.c.index)
    )


def lock_participant(session: Session, **key) -> Row | None:
    """The participant of ``key`` (``id=...`` or ``token_sha256=...``) with their blocks
    (``participant.blocks``). Their row stays locked until the session commits (``FOR UPDATE``
    on PostgreSQL; on SQLite ``BEGIN IMMEDIATE`` already holds the database), so two requests
    of one participant, on any two workers, take turns."""
    ((column, value),) = key.items()
    found, latest = rows.fetch_together(
        session,
        (_participant_query(column), {"key": value}),
        (_current_rounds_query(column), {"key": value}),
    )
    if not found:
        return None
    participant = rows.read(session, PARTICIPANTS, _P, found[0][: len(_P)])
    participant.keep("blocks", [])
    for values in found:
        block = rows.read(session, BLOCKS, _B, values[len(_P) :])
        block.keep("recent", None)  # read by recent_rounds when needed
        participant.blocks.append(block)
    current = current_block(participant)
    if current is not None:  # its latest rounds, read with the participant
        current.keep("recent", _rows_of_rounds(session, latest))
    know_protocol(session, participant)
    return participant


def current_block(participant: Row) -> Row | None:
    for block in participant.blocks:
        if block.position == participant.current_block:
            return block
    return None


def recent_rounds(session: Session, block: Row) -> list[Row]:
    """The block's latest two rounds, newest first, with their turns: read once per request.

    They are the rounds from the last ended one on (``rounds_played`` rounds have ended, in
    order): the one in play, if any, and the one whose outcome was shown last. Rounds opened
    during the request join the front.
    """
    if block.recent is None:
        block.keep("recent", [])
        if block.started_at is not None:
            block.recent.extend(_rounds_with_turns(session, block, block.rounds_played, True))
    return block.recent


def _rounds_with_turns(session: Session, block: Row, first: int, latest: bool) -> list[Row]:
    parameters = {"block": block.id, "first": first}
    return _rows_of_rounds(session, rows.fetch(session, _rounds_query(latest), parameters))


def _rows_of_rounds(session: Session, found_rows: list[list]) -> list[Row]:
    """Round rows with their turns, from a rounds query's rows (rounds then turns columns)."""
    found: dict[int, Row] = {}
    for values in found_rows:
        round_ = found.get(values[0])
        if round_ is None:
            round_ = found[values[0]] = rows.read(session, ROUNDS, _R, values[: len(_R)])
            round_.keep("turns", [])
        if values[len(_R)] is not None:
            round_.turns.append(rows.read(session, TURNS, _T, values[len(_R) :]))
    return list(found.values())


def latest_round(session: Session, block: Row) -> Row | None:
    rounds = recent_rounds(session, block)
    return rounds[0] if rounds else None


def latest_ended_round(session: Session, block: Row) -> Row | None:
    return next((r for r in recent_rounds(session, block) if r.ended_at is not None), None)


def round_of(session: Session, block: Row, index: int) -> Row | None:
    """Round ``index`` of the block: one of the recent two, or (a stale move) read anew."""
    for round_ in recent_rounds(session, block):
        if round_.index == index:
            return round_
    found = _rounds_with_turns(session, block, index, False)
    return found[0] if found else None


def with_open_turn(*conditions) -> Select:
    """Ids of the participants with an open turn (meeting ``conditions``): read from the index
    of open turns, at most one per playing participant, however many rounds were played."""
    open_rounds = select(Turn.round_id).where(Turn.resolved_at.is_(None), *conditions)
    return (
        select(Block.participant_id)
        .join(Round, Round.block_id == Block.id)
        .where(Round.id.in_(open_rounds))
    )


def open_turn(round_: Row) -> Row | None:
    return next((t for t in round_.turns if t.resolved_at is None), None)


def paths(round_: Row) -> tuple[list[int], list[int]]:
    """Columns so far this round, start first: (participant's, opponent's)."""
    mine, theirs = [round_.participant_start], [round_.opponent_start]
    for turn in round_.turns:
        if turn.resolved_at is not None:
            mine.append(turn.participant_x_after)
            theirs.append(turn.opponent_x_after)
    return mine, theirs


def _open_turn(session, round_: Row, index: int, at, p1: Position, p2: Position, p: Protocol):
    turn = rows.insert_row(
        session,
        TURNS,
        round_id=round_.id,
        index=index,
        opened_at=at,
        deadline=at + _seconds(p.timing.turn_seconds),
        participant_x_before=p1.x,
        participant_y_before=p1.y,
        opponent_x_before=p2.x,
        opponent_y_before=p2.y,
        reopened_after_restart=False,
    )
    round_.turns.append(turn)


def _open_round(session: Session, participant: Row, block: Row, index: int, at, p: Protocol):
    mine, theirs, x1, x2 = round_setup(
        participant.seed, block.position, index, p.blocks.objective_group
    )
    round_ = rows.insert_row(
        session,
        ROUNDS,
        block_id=block.id,
        index=index,
        participant_objective=mine,
        opponent_objective=theirs,
        condition=rules.condition(mine, theirs),
        participant_start=x1,
        opponent_start=x2,
        started_at=at,
        timed_out_turns=0,
        inactive=False,
    )
    round_.keep("turns", [])
    recent = recent_rounds(session, block)
    recent[:] = [round_, *recent[:1]]
    _open_turn(
        session, round_, 1, at, rules.start_position("p1", x1), rules.start_position("p2", x2), p
    )
    return round_


def start_block(session: Session, participant: Row, now: datetime) -> None:
    if participant.stage != "play":
        raise Conflict(f"there is no block to start: the participant is at {participant.stage}")
    block = current_block(participant)
    if block.started_at is not None:
        raise Conflict(f"block {block.position} has already started")
    block.started_at = now
    participant.idle_rounds = 0
    _open_round(session, participant, block, 1, now, participant_protocol(participant))
    session.commit()


def resume(session: Session, participant: Row, now: datetime) -> None:
    """The participant is still there: play on with a new round."""
    if not participant.paused:
        raise Conflict("the game is not paused")
    block = current_block(participant)
    participant.paused = False
    last = latest_round(session, block)
    _open_round(session, participant, block, last.index + 1, now, participant_protocol(participant))
    session.commit()


def _resolve(
    session: Session,
    pool: OpponentPool,
    participant: Row,
    block: Row,
    round_: Row,
    turn: Row,
    action: str,
    at: datetime,
    move: Move | None,
) -> None:
    p = participant_protocol(participant)
    mine, theirs = paths(round_)
    opponent = pool.get(
        block.artefact_sha256,
        lambda: artefact_path(
            study_of(session, participant), block.opponent, block.artefact_sha256
        ),
    )
    rng = np.random.default_rng([participant.seed, block.position, round_.index, turn.index])
    decision = opponent.decide(round_.opponent_objective, theirs, mine, rng)
    p1 = rules.move("p1", Position(turn.participant_x_before, turn.participant_y_before), action)
    p2 = rules.move("p2", Position(turn.opponent_x_before, turn.opponent_y_before), decision.action)
    turn.resolved_at = at
    turn.participant_action = action
    turn.opponent_action = decision.action
    turn.participant_x_after, turn.participant_y_after = p1.x, p1.y
    turn.opponent_x_after, turn.opponent_y_after = p2.x, p2.y
    turn.timed_out = move is None
    if move is not None:
        turn.action_received_at = at
        turn.client_reaction_ms = move.client_reaction_ms
    else:
        round_.timed_out_turns += 1
    (turn.opponent_p_left, turn.opponent_p_straight, turn.opponent_p_right) = decision.probabilities
    turn.opponent_te = decision.te
    if turn.index < rules.TURNS:
        _open_turn(session, round_, turn.index + 1, at, p1, p2, p)
    else:
        _end_round(session, participant, block, round_, p1, p2, at, p)


def _end_round(session, participant, block, round_, p1, p2, at, p: Protocol) -> None:
    outcome = rules.outcome(p1, p2)
    round_.outcome = outcome
    round_.participant_success = rules.success(round_.participant_objective, outcome)
    round_.opponent_success = rules.success(round_.opponent_objective, outcome)
    block.participant_score += int(round_.participant_success)
    block.opponent_score += int(round_.opponent_success)
    block.rounds_played += 1
    block.timed_out_turns += round_.timed_out_turns
    round_.participant_score = block.participant_score
    round_.opponent_score = block.opponent_score
    round_.ended_at = at
    if round_.timed_out_turns == rules.TURNS:
        participant.idle_rounds += 1
    else:
        participant.idle_rounds = 0
    if participant.idle_rounds >= p.timing.idle_rounds_before_pause:
        _flag_inactive(session, block, round_.index - participant.idle_rounds, round_.index)
        block.inactive_rounds += participant.idle_rounds
        participant.idle_rounds = 0
        participant.paused = True
    if round_.index >= block.rounds:
        block.finished_at = at
        participant.paused = False
        if block.position == 0:
            participant.current_block = 1
        else:
            participant.stage = "survey"
    elif not participant.paused:
        _open_round(
            session,
            participant,
            block,
            round_.index + 1,
            at + _seconds(p.timing.outcome_seconds),
            p,
        )


def _flag_inactive(session: Session, block: Row, after: int, last: int) -> None:
    """Rounds ``after`` < index <= ``last`` of the block: a run of idle rounds that paused play."""
    session.connection().execute(
        update(ROUNDS)
        .where(ROUNDS.c.block_id == block.id, ROUNDS.c.index > after, ROUNDS.c.index <= last)
        .values(inactive=True)
    )
    for round_ in recent_rounds(session, block):  # the same rows as read here
        if after < round_.index <= last:
            round_.inactive = True


def advance(session: Session, pool: OpponentPool, participant: Row, now: datetime, commit=True):
    """Resolve as timeouts every turn whose deadline (plus grace) has passed by ``now``.

    ``commit=False`` leaves the commit to a caller that goes on working in the same transaction:
    committing ends it, and with it the participant's row lock that keeps a second request of
    the same participant from resolving the same turn in between.
    """
    grace = _seconds(participant_protocol(participant).timing.grace_seconds)
    changed = False
    while participant.stage == "play" and not participant.paused:
        block = current_block(participant)
        if block is None or block.started_at is None:
            break
        round_ = latest_round(session, block)
        turn = open_turn(round_) if round_ else None
        if turn is None or now < turn.deadline + grace:
            break
        _resolve(
            session, pool, participant, block, round_, turn, "straight", turn.deadline + grace, None
        )
        changed = True
    if changed and commit:
        session.commit()


def play_move(
    session: Session,
    pool: OpponentPool,
    participant: Row,
    move: Move,
    now: datetime,
    limit: int,
    window: float,
) -> tuple[Row, Row]:
    """Count a move against the rate limit and record it in one transaction; (round, turn).

    No commit falls between the participant's row lock (taken when the token was read) and
    the move's result, so two requests of one participant cannot resolve the same turn.
    """
    try:
        ratelimit.spend_move(participant, now, limit, window)
        played = submit_move(session, pool, participant, move, now)
    except ServiceError:
        session.commit()  # a refused move still counts; timeouts resolved on the way stay
        raise
    session.commit()
    return played


def submit_move(
    session: Session, pool: OpponentPool, participant: Row, move: Move, now: datetime
) -> tuple[Row, Row]:
    """Record the participant's move for an open turn (uncommitted); a repeat is a no-op."""
    rules.action_index(move.action)
    advance(session, pool, participant, now, commit=False)
    block = next((b for b in participant.blocks if b.position == move.block), None)
    round_ = round_of(session, block, move.round) if block is not None else None
    turn = next((t for t in round_.turns if t.index == move.turn), None) if round_ else None
    where = f"turn {move.turn} of round {move.round} in block {move.block}"
    if turn is None:
        raise Conflict(f"{where} is not open")
    if turn.resolved_at is not None:
        if turn.timed_out:
            raise Conflict(f"{where} timed out; the participant moved straight")
        if turn.participant_action != move.action:
            raise Conflict(f"{where} was already played as {turn.participant_action}")
        return round_, turn  # the same move again: idempotent
    if participant.paused:
        raise Conflict("the game is paused")
    if now < turn.opened_at:
        wait = (turn.opened_at - now).total_seconds()
        raise Conflict(f"{where} opens in {wait:.2f} s")
    _resolve(session, pool, participant, block, round_, turn, move.action, now, move)
    return round_, turn
