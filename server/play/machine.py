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

A ``human`` block (SPEC §7, the last section below) seats another participant: its start is a
lobby that pairs by arrival; each side keeps its own rows, in its own frame (both at the
bottom: the other's board is turned half a turn), and a turn resolves for both at once, in
the request of whichever side completes it (its move, or a poll past the deadline).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from types import SimpleNamespace

import numpy as np

from agents import rules
from agents.rules import Position
from server.errors import Conflict, ServiceError, TooManyRequests
from server.play import adaptive
from server.play.store import LobbyEntryRow, PairRow, RoundRow, SurveyResponseRow, TurnRow
from server.play.unit import UNREAD, Unit, alongside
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
        if block is None:
            break
        if block.started_at is None:
            if _is_human(block) and _wait(unit, block, now):
                continue  # paired, the agent took the seat, or the block was skipped
            break
        round_ = latest_round(unit, block)
        turn = open_turn(round_) if round_ else None
        if turn is None or now < turn.deadline + grace:
            break
        if _paired(block):
            _pair_timeout(unit, block, round_, turn, turn.deadline + grace)
        elif _alone(unit, block):
            _resolve_without_partner(unit, block, round_, turn, turn.deadline + grace)
        else:
            _resolve(unit, block, round_, turn, "straight", turn.deadline + grace, None)


def start_block(unit: Unit) -> None:
    participant = unit.participant
    if participant.stage != "play":
        raise Conflict(f"there is no block to start: the participant is at {participant.stage}")
    block = current_block(participant)
    if block.started_at is not None:
        raise Conflict(f"block {block.position} has already started")
    if _is_human(block):
        _enter_lobby(unit, block)
        return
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
    if _is_human(block) and unit.protocol.fallback_agent is None:
        block.rounds = block.rounds_played  # the partner is gone, nobody takes the seat: skip
        _finish_block(unit, block, unit.now)
        return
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
    if turn.action_received_at is not None:  # sent, the human partner's still to come
        if turn.participant_action != move.action:
            raise Conflict(f"{where} was already played as {turn.participant_action}")
        return round_, turn
    if participant.paused:
        raise Conflict("the game is paused")
    if now < turn.opened_at:
        wait = (turn.opened_at - now).total_seconds()
        raise Conflict(f"{where} opens in {wait:.2f} s")
    if _paired(block):
        _pair_move(unit, block, round_, turn, move, now)
    elif _alone(unit, block):
        _record(turn, move, now)
        _resolve_without_partner(unit, block, round_, turn, now)
    else:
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


def _open_round(unit: Unit, block, index: int, at, setup=None, partner: str | None = None):
    """Round ``index`` of the block, its first turn open at ``at``; ``setup`` (objectives and
    starts) and ``partner`` (their public id) for a human partner's round."""
    mine, theirs, x1, x2 = setup or round_setup(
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
        partner_kind=block.partner_kind or "agent",
        partner_public_id=partner,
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
        lambda: artefact_path(unit.study(), _agent_type(unit, block), block.artefact_sha256),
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
    if _score_round(unit, block, round_, p1, p2, at):
        _open_round(
            unit, block, round_.index + 1, at + _seconds(unit.protocol.timing.outcome_seconds)
        )


def _score_round(unit: Unit, block, round_, p1: Position, p2: Position, at) -> bool:
    """The round's outcome, the scores, the idle rule, the block's end; whether the next round
    is to open (neither paused nor finished)."""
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
        _finish_block(unit, block, at)
        return False
    return not participant.paused


def _finish_block(unit: Unit, block, at) -> None:
    participant = unit.participant
    block.finished_at = at
    participant.paused = False
    if block.position == 0:
        participant.current_block = 1
    else:
        participant.stage = "survey"


# -- two people in one corridor (SPEC §7) ------------------------------------------------------
#
# A human block starts in a lobby (a LobbyEntry row). The participant's polls (advance) keep it
# alive and try to pair; the earliest other waiter of the study at the same block position (a
# study may hold several human blocks, paired anew in each) who is still there (seen within
# ``human.lobby_idle_seconds``), on the same protocol and test flag, with another recruitment id
# and (unless test data or a preview) another address, becomes the first seat of a Pair. After
# ``human.max_wait_seconds`` the fallback agent takes the seat, or the block is skipped.
#
# Paired, each side keeps its own rounds and turns in its own frame: the partner's positions
# and actions are turned half a turn (column x <-> 4 - x, row y <-> 10 - y, left <-> right). A
# move is recorded on the mover's turn (``action_received_at``, unresolved); the request that
# finds both moves in, or the deadline (plus grace) passed, resolves both sides' turns at once.
# When the idle rule pauses one side, the pair ends: the other plays the rest of the block
# against the fallback agent (its rounds of the partner's idle run flagged ``partner_inactive``),
# or ends the block there (``skip``).

HUMAN = "human"
#: An action as the other side of the corridor sees it.
MIRRORED = {"left": "right", "straight": "straight", "right": "left"}


def mirrored(position: Position) -> Position:
    """A position as the other side of the corridor sees it (the board turned half a turn)."""
    return Position(rules.COLUMNS - 1 - position.x, rules.ROWS - 1 - position.y)


def _is_human(block) -> bool:
    return block.opponent == HUMAN


def _paired(block) -> bool:
    return block.partner_kind == HUMAN


def _alone(unit: Unit, block) -> bool:
    """A human block whose partner is gone mid-round with nobody to take the seat (``skip``):
    the partner goes straight to the round's end, the block's last."""
    return _is_human(block) and not _paired(block) and unit.protocol.fallback_agent is None


def _record(turn, move: MoveCreate, now) -> None:
    turn.participant_action, turn.action_received_at = move.action, now
    turn.client_reaction_ms = move.client_reaction_ms


def _agent_type(unit: Unit, block) -> str:
    """The agent type that plays the block: its own, or a human block's fallback."""
    return unit.protocol.fallback_agent if _is_human(block) else block.opponent


def lobby_entry(unit: Unit):
    """The participant's open lobby entry (read once per request), or None."""
    if unit.entry is UNREAD:
        unit.entry = unit.store.open_entry(unit.participant.id)
    return unit.entry


def _enter_lobby(unit: Unit, block) -> None:
    entry = lobby_entry(unit)
    if entry is None:
        entry = unit.entry = unit.store.insert(
            LobbyEntryRow,
            study_id=unit.participant.study_id,
            participant_id=unit.participant.id,
            block_id=block.id,
            entered_at=unit.now,
            seen_at=unit.now,
        )
    _wait(unit, block, unit.now)


def leave_lobby(unit: Unit) -> None:
    """The participant leaves the lobby (their seat is free); Start enters it again."""
    entry = lobby_entry(unit)
    if entry is None:
        raise Conflict("the participant is not waiting in the lobby")
    _close_entry(entry, "left", unit.now)
    unit.entry = None


def _close_entry(entry, outcome: str, at, pair_id: int | None = None) -> None:
    entry.outcome, entry.left_at, entry.pair_id = outcome, at, pair_id


def _wait(unit: Unit, block, now) -> bool:
    """A waiting participant's turn in the lobby at ``now``: paired, the fallback after the
    longest wait, or still waiting; whether the block started (or was skipped)."""
    entry = lobby_entry(unit)
    if entry is None:
        return False
    if now > entry.seen_at:
        entry.seen_at = now
    human = unit.protocol.human
    expired = entry.entered_at + _seconds(human.max_wait_seconds)
    if now >= expired:
        _close_entry(entry, "fallback" if unit.protocol.fallback_agent else "skip", expired)
        unit.entry = None
        _without_partner(unit, block, expired)
        return True
    return _match(unit, block, entry, now)


def _without_partner(unit: Unit, block, at) -> None:
    """Nobody came: the fallback agent takes the seat from ``at``, or the block is skipped
    (no rounds, no survey)."""
    participant = unit.participant
    block.started_at = at
    if unit.protocol.fallback_agent is None:
        block.finished_at, block.rounds = at, 0  # skipped: a block of no rounds
        last = max(b.position for b in participant.blocks)
        if block.position < last:
            participant.current_block = block.position + 1
        else:
            participant.stage = "debrief"
        return
    block.partner_kind = "agent_fallback"
    participant.idle_rounds = 0
    _open_round(unit, block, 1, at)


def _match(unit: Unit, block, entry, now) -> bool:
    """Pair with the earliest other waiter who may be; whether it did."""
    me = unit.participant
    fresh = now - _seconds(unit.protocol.human.lobby_idle_seconds)
    lenient = me.simulated or unit.study().preview  # test data and previews share an address
    for other, found in unit.store.lobby(me.study_id):
        recruitment_id, address, simulated, protocol, position = found
        if other.participant_id == me.id or position != block.position:
            continue
        if other.seen_at < fresh:  # left without a word: their seat is free
            _close_entry(other, "idle", other.seen_at)
            continue
        if simulated != me.simulated or protocol != me.protocol_sha256:
            continue
        if recruitment_id is not None and recruitment_id == me.recruitment_id:
            continue
        if not lenient and address is not None and address == me.address_sha256:
            continue
        partner = alongside(unit, other.participant_id)
        theirs = current_block(partner.participant) if partner is not None else None
        if theirs is None or theirs.id != other.block_id or theirs.started_at is not None:
            _close_entry(other, "left", now)  # stale: they are no longer at this block
            continue
        _pair((partner, theirs, other), (unit, block, entry), now)
        return True
    return False


@dataclass(slots=True)
class Seat:
    """The partner's side of a paired block in this request: their unit, block, round, turn."""

    pair: object
    unit: Unit
    block: object
    round: object
    turn: object


def _pair(first: tuple, second: tuple, now) -> None:
    """Seat two waiters together: both blocks start now, their first round a moment later
    (``outcome_seconds``: the one who is polling sees it in time)."""
    (u1, b1, _), (u2, b2, _) = first, second
    seed = np.random.SeedSequence([u1.participant.seed, u2.participant.seed]).generate_state(1)
    pair = u2.store.insert(
        PairRow,
        study_id=u2.participant.study_id,
        seed=int(seed[0] & 0x7FFFFFFF),
        made_at=now,
        first_id=u1.participant.id,
        second_id=u2.participant.id,
    )
    for u, b, e in (first, second):
        b.pair_id, b.partner_kind, b.started_at = pair.id, HUMAN, now
        u.participant.idle_rounds = 0
        _close_entry(e, "paired", now, pair.id)
        u.entry = None
    u2.partner, u1.partner = u1, u2
    u2.woken.append(u1.participant.id)  # the waiter, if their lobby request is held
    at = now + _seconds(u2.protocol.timing.outcome_seconds)
    _open_pair_round(pair, (u1, b1), (u2, b2), 1, at)


def _open_pair_round(pair, first: tuple, second: tuple, index: int, at) -> None:
    """Round ``index`` for both seats: the objectives and starts drawn for the first seat,
    the second's the same from its side."""
    (u1, b1), (u2, b2) = first, second
    mine, theirs, x1, x2 = round_setup(pair.seed, 0, index, u1.protocol.blocks.objective_group)
    last = rules.COLUMNS - 1
    _open_round(u1, b1, index, at, (mine, theirs, x1, x2), u2.participant.public_id)
    _open_round(u2, b2, index, at, (theirs, mine, last - x2, last - x1), u1.participant.public_id)


def _seat(unit: Unit, block) -> Seat | None:
    """The partner's side of the participant's paired block, or None if it is gone (erased,
    or no longer in this pair). Only a seat of the block's own pair is ever read: a request
    reaches no other participant's rows."""
    pair = unit.store.pair(block.pair_id) if block.pair_id is not None else None
    me = unit.participant.id
    if pair is None or pair.ended_at is not None:
        return None
    if me not in (pair.first_id, pair.second_id):
        raise Conflict(f"pair {pair.id} is not the participant's")
    other = pair.second_id if pair.first_id == me else pair.first_id
    if other is None:
        return None
    if unit.partner is None or unit.partner.participant.id != other:
        unit.partner = alongside(unit, other)
    partner = unit.partner
    theirs = current_block(partner.participant) if partner is not None else None
    if theirs is None or theirs.pair_id != pair.id or not _paired(theirs):
        return None
    round_ = latest_round(partner, theirs)
    turn = open_turn(round_) if round_ is not None else None
    return Seat(pair, partner, theirs, round_, turn)


def _in_step(seat: Seat | None, round_, turn) -> bool:
    """Whether the partner's open turn is this one (the same round, turn and deadline)."""
    return (
        seat is not None
        and seat.turn is not None
        and seat.round.index == round_.index
        and seat.turn.index == turn.index
        and seat.turn.deadline == turn.deadline
    )


def _pair_move(unit: Unit, block, round_, turn, move: MoveCreate, now) -> None:
    """A move in a paired block: recorded; the turn resolves if the partner's is in too."""
    _record(turn, move, now)
    seat = _seat(unit, block)
    if not _in_step(seat, round_, turn):
        _lose_partner(unit, block, round_, now)
        _resolve_without_partner(unit, block, round_, turn, now)
    elif seat.turn.action_received_at is not None:
        _resolve_pair(unit, block, round_, turn, seat, now)


def _pair_timeout(unit: Unit, block, round_, turn, at) -> None:
    """A paired turn past its deadline: resolved for both, whoever did not move going straight."""
    seat = _seat(unit, block)
    if _in_step(seat, round_, turn):
        _resolve_pair(unit, block, round_, turn, seat, at)
        return
    _lose_partner(unit, block, round_, at)
    _resolve_without_partner(unit, block, round_, turn, at)


#: The partner's side of a turn they are gone from: no move (they go straight).
_NO_MOVE = SimpleNamespace(action_received_at=None, client_reaction_ms=None)


def _resolve_without_partner(unit: Unit, block, round_, turn, at) -> None:
    """The turn of a partner who is gone: the fallback agent decides it, or (``skip``) they go
    straight for the rest of this round, the block's last. A move already sent counts as sent."""
    if unit.protocol.fallback_agent is None:
        p1, p2 = _settle(unit, round_, turn, _NO_MOVE, at)
        if turn.index < rules.TURNS:
            _open_turn(unit, round_, turn.index + 1, at, p1, p2)
        else:
            _end_round(unit, block, round_, p1, p2, at)
    elif turn.action_received_at is None:
        _resolve(unit, block, round_, turn, "straight", at, None)
    else:
        sent = MoveCreate(
            block=block.position, round=round_.index, turn=turn.index,
            action=turn.participant_action, client_reaction_ms=turn.client_reaction_ms,
        )  # fmt: skip
        received = turn.action_received_at
        _resolve(unit, block, round_, turn, sent.action, at, sent)
        turn.action_received_at = received


def _lose_partner(unit: Unit, block, round_, at) -> None:
    """The partner is gone (withdrawn, or their side no longer in step): the fallback agent
    plays on from this turn (the round marked), or the block ends with this round."""
    block.partner_kind = "agent_fallback"
    round_.partner_kind = "agent_fallback"
    if unit.protocol.fallback_agent is None:
        block.rounds = round_.index  # skip: the block ends with this round


def _settle(unit: Unit, round_, turn, other_turn, at) -> tuple[Position, Position]:
    """One side's turn resolved at ``at`` with both moves (the partner's from their side)."""
    mine = turn.participant_action if turn.action_received_at is not None else "straight"
    theirs = "straight"
    if other_turn.action_received_at is not None:
        theirs = MIRRORED[other_turn.participant_action]
    p1 = rules.move("p1", Position(turn.participant_x_before, turn.participant_y_before), mine)
    p2 = rules.move("p2", Position(turn.opponent_x_before, turn.opponent_y_before), theirs)
    turn.resolved_at = at
    turn.participant_action, turn.opponent_action = mine, theirs
    turn.participant_x_after, turn.participant_y_after = p1.x, p1.y
    turn.opponent_x_after, turn.opponent_y_after = p2.x, p2.y
    turn.timed_out = turn.action_received_at is None
    if turn.timed_out:
        round_.timed_out_turns += 1
    turn.partner_reaction_ms = other_turn.client_reaction_ms
    turn.partner_timed_out = other_turn.action_received_at is None
    return p1, p2


def _resolve_pair(unit: Unit, block, round_, turn, seat: Seat, at) -> None:
    """Both sides' turn resolved at ``at``; the next turn, or the round's end, for both."""
    sides = (
        (unit, block, round_, turn, seat.turn),
        (seat.unit, seat.block, seat.round, seat.turn, turn),
    )
    moved = [(u, b, r, t, *_settle(u, r, t, other, at)) for u, b, r, t, other in sides]
    if turn.index < rules.TURNS:
        for u, _, r, t, p1, p2 in moved:
            _open_turn(u, r, t.index + 1, at, p1, p2)
        return
    going_on = [_score_round(u, b, r, p1, p2, at) for u, b, r, _, p1, p2 in moved]
    pair, index = seat.pair, round_.index
    first, second = ((u, b) for u, b, *_ in moved)
    if seat.pair.first_id == seat.unit.participant.id:
        first, second = second, first
    if all(going_on):
        _open_pair_round(
            pair, first, second, index + 1, at + _seconds(unit.protocol.timing.outcome_seconds)
        )
        return
    pair.ended_at = at
    if all(b.finished_at is not None for _, b, *_ in moved):
        pair.end_reason = "finished"
        return
    pair.end_reason = "left"  # the idle rule paused one side (or both)
    idle = unit.protocol.timing.idle_rounds_before_pause
    for (u, b, *_), on in zip(moved, going_on, strict=True):
        b.partner_kind = "agent_fallback"
        if not on:
            continue  # paused (the fallback plays them when they are back), or finished
        u.store.flag_inactive(b, index - idle, index, column="partner_inactive")
        if u.protocol.fallback_agent is None:
            b.rounds = index  # skip: the block ends with this round
            _finish_block(u, b, at)
        else:
            _open_round(u, b, index + 1, at + _seconds(u.protocol.timing.outcome_seconds))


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
