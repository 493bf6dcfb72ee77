"""The participant's state machine: the pages' stages and the turns, deadlines in the database
(SPEC §3–4). It changes the rows of a :class:`server.play.unit.Unit`; it never commits (the
unit of work does, once per request).

A block, once started, runs on the server's clock. Each turn row is written when the turn opens,
with its deadline; it resolves when the participant's move arrives, or, once the deadline plus
the grace allowance has passed, as a timeout (the participant moves straight). Timeouts are
resolved lazily: a request of the participant's first calls :func:`advance`, which plays out
whatever expired since (at the times it expired), so a closed tab does not stop the clock and
a refresh resumes the same turn with the time that is left.

When a round ends, the next round's first turn opens ``outcome_seconds`` later (the outcome is
on screen meanwhile). After ``idle_rounds_before_pause`` consecutive rounds with every turn timed
out, those rounds are flagged ``inactive`` and play pauses until the participant says they are
still there.

The opponent decides when the turn resolves, from a generator seeded by (participant seed,
block, round, turn): resolving the same turn again gives the same decision.
"""

from __future__ import annotations

from datetime import datetime, timedelta

import numpy as np

from agents import rules
from agents.rules import Position
from server.errors import Conflict, ServiceError, TooManyRequests
from server.play import adaptive
from server.play.store import RoundRow, SurveyResponseRow, TurnRow
from server.play.unit import Unit
from server.schemas import MoveCreate
from server.services.assignment import round_setup
from server.services.studies import artefact_path


def _seconds(s: float) -> timedelta:
    return timedelta(seconds=s)


# -- where the participant is ------------------------------------------------------------------


def current_block(participant):
    for block in participant.blocks:
        if block.position == participant.current_block:
            return block
    return None


def latest_round(unit: Unit, block):
    rounds = unit.store.recent_rounds(block)
    return rounds[0] if rounds else None


def latest_ended_round(unit: Unit, block):
    return next((r for r in unit.store.recent_rounds(block) if r.ended_at is not None), None)


def round_of(unit: Unit, block, index: int):
    """Round ``index`` of the block: one of the recent ones, or (a stale move) read anew."""
    for round_ in unit.store.recent_rounds(block):
        if round_.index == index:
            return round_
    found = unit.store.rounds(block, index, latest=False)
    return found[0] if found else None


def open_turn(round_):
    return next((t for t in round_.turns if t.resolved_at is None), None)


def paths(round_) -> tuple[list[int], list[int]]:
    """Columns so far this round, start first: (participant's, opponent's)."""
    mine, theirs = [round_.participant_start], [round_.opponent_start]
    for turn in round_.turns:
        if turn.resolved_at is not None:
            mine.append(turn.participant_x_after)
            theirs.append(turn.opponent_x_after)
    return mine, theirs


# -- the turns ---------------------------------------------------------------------------------


def advance(unit: Unit, now: datetime | None = None) -> None:
    """Resolve as timeouts every turn whose deadline (plus grace) has passed by ``now`` (the
    request's time unless given)."""
    now = unit.now if now is None else now
    participant = unit.participant
    grace = _seconds(unit.protocol.timing.grace_seconds)
    while participant.stage == "play" and not participant.paused:
        block = current_block(participant)
        if block is None or block.started_at is None:
            break
        round_ = latest_round(unit, block)
        turn = open_turn(round_) if round_ else None
        if turn is None or now < turn.deadline + grace:
            break
        _resolve(unit, block, round_, turn, "straight", turn.deadline + grace, None)


def start_block(unit: Unit) -> None:
    participant = unit.participant
    if participant.stage != "play":
        raise Conflict(f"there is no block to start: the participant is at {participant.stage}")
    block = current_block(participant)
    if block.started_at is not None:
        raise Conflict(f"block {block.position} has already started")
    block.started_at = unit.now
    participant.idle_rounds = 0
    _open_round(unit, block, 1, unit.now)


def resume(unit: Unit) -> None:
    """The participant is still there: play on with a new round (timeouts resolved first)."""
    advance(unit)
    participant = unit.participant
    if not participant.paused:
        raise Conflict("the game is not paused")
    block = current_block(participant)
    participant.paused = False
    _open_round(unit, block, latest_round(unit, block).index + 1, unit.now)


def play_move(unit: Unit, move: MoveCreate, limit: int, window: float):
    """Count the move against the rate limit (``limit`` moves in ``window`` s), resolve the
    timeouts due, and record it for its open turn; returns (round, turn). A repeat of a move
    already recorded is a no-op (the same round and turn)."""
    now, participant = unit.now, unit.participant
    _spend_move(participant, now, limit, window)
    rules.action_index(move.action)
    advance(unit)
    block = next((b for b in participant.blocks if b.position == move.block), None)
    round_ = round_of(unit, block, move.round) if block is not None else None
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
    _resolve(unit, block, round_, turn, move.action, now, move)
    return round_, turn


def _spend_move(participant, now: datetime, limit: int, window: float) -> None:
    """Count a move of the locked participant in a fixed window kept in their row (so the
    limit holds across workers and restarts); 429 once ``limit`` came within ``window`` s."""
    start = participant.move_window_start
    if start is None or start <= now - _seconds(window):
        participant.move_window_start, participant.move_count = now, 1
    else:
        participant.move_count += 1
    if participant.move_count > limit:
        retry = (participant.move_window_start + _seconds(window) - now).total_seconds()
        raise TooManyRequests(
            f"too many moves: at most {limit} in {window:g} s; wait and send the move again",
            retry,
        )


def _open_turn(unit: Unit, round_, index: int, at, p1: Position, p2: Position) -> None:
    turn = unit.store.insert(
        TurnRow,
        round_id=round_.id,
        index=index,
        opened_at=at,
        deadline=at + _seconds(unit.protocol.timing.turn_seconds),
        participant_x_before=p1.x,
        participant_y_before=p1.y,
        opponent_x_before=p2.x,
        opponent_y_before=p2.y,
        reopened_after_restart=False,
    )
    round_.turns.append(turn)


def _open_round(unit: Unit, block, index: int, at) -> None:
    mine, theirs, x1, x2 = round_setup(
        unit.participant.seed, block.position, index, unit.protocol.blocks.objective_group
    )
    round_ = unit.store.insert(
        RoundRow,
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
    round_.turns = []
    recent = unit.store.recent_rounds(block)
    recent[:] = [round_, *recent[:1]]
    p1, p2 = rules.start_position("p1", x1), rules.start_position("p2", x2)
    _open_turn(unit, round_, 1, at, p1, p2)


def _resolve(unit: Unit, block, round_, turn, action: str, at, move: MoveCreate | None) -> None:
    participant = unit.participant
    mine, theirs = paths(round_)
    opponent = unit.pool.get(
        block.artefact_sha256,
        lambda: artefact_path(unit.study(), block.opponent, block.artefact_sha256),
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
        _open_turn(unit, round_, turn.index + 1, at, p1, p2)
    else:
        _end_round(unit, block, round_, p1, p2, at)


def _end_round(unit: Unit, block, round_, p1: Position, p2: Position, at) -> None:
    participant, timing = unit.participant, unit.protocol.timing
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
    adaptive.after_round(unit, block, round_)  # an adaptive block's one decision
    if round_.timed_out_turns == rules.TURNS:
        participant.idle_rounds += 1
    else:
        participant.idle_rounds = 0
    if participant.idle_rounds >= timing.idle_rounds_before_pause:
        unit.store.flag_inactive(block, round_.index - participant.idle_rounds, round_.index)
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
        _open_round(unit, block, round_.index + 1, at + _seconds(timing.outcome_seconds))


# -- the pages ---------------------------------------------------------------------------------


def _expect(unit: Unit, stage: str) -> None:
    if unit.participant.stage != stage:
        raise Conflict(f"the participant is at {unit.participant.stage}, not {stage}")


def record_demographics(unit: Unit, age: int, gender: str) -> None:
    _expect(unit, "demographics")
    d = unit.protocol.demographics
    if not d.min_age <= age <= d.max_age:
        raise ServiceError(f"age must be between {d.min_age} and {d.max_age}")
    if gender not in d.genders:
        raise ServiceError(f"gender must be one of {list(d.genders)}")
    unit.participant.age, unit.participant.gender = age, gender
    unit.participant.stage = "instructions"


def finish_instructions(unit: Unit) -> None:
    _expect(unit, "instructions")
    unit.participant.stage = "play"


def record_survey(unit: Unit, block: int, responses: dict[str, int]) -> None:
    _expect(unit, "survey")
    participant = unit.participant
    if block != participant.current_block:
        raise Conflict(f"the survey open is about block {participant.current_block}, not {block}")
    items = [i.key for i in unit.protocol.survey.items]
    if sorted(responses) != sorted(items):
        raise ServiceError(f"answer exactly these items: {items}")
    row = next(b for b in participant.blocks if b.position == block)
    for item in items:
        unit.store.insert(
            SurveyResponseRow,
            participant_id=participant.id,
            block_id=row.id,
            item=item,
            response=responses[item],
            submitted_at=unit.now,
        )
    if block < max(b.position for b in participant.blocks):
        participant.current_block = block + 1
        participant.stage = "play"
    else:
        participant.stage = "debrief"


def finish_debrief(unit: Unit) -> None:
    """The last page read: complete (the route then closes the study if that met its target,
    in a transaction of its own: ``studies.close_when_full``)."""
    _expect(unit, "debrief")
    unit.participant.stage = "complete"
    unit.participant.completed_at = unit.now
