"""What a participant may see of their own state, built from the unit's rows (never the
reverse)."""

from __future__ import annotations

import re

from server import schemas
from server.play.machine import (
    HUMAN,
    current_block,
    latest_ended_round,
    latest_round,
    lobby_entry,
    open_turn,
)
from server.play.unit import Unit
from server.services.studies import protocol_of

#: The completion code a preview shows in place of the study's own.
PREVIEW_CODE = "PREVIEW-NOT-A-CODE"
#: Paragraphs are separated by blank lines (as the page splits them).
PARAGRAPHS = re.compile(r"\n\s*\n")


def turn_public(turn) -> schemas.TurnPublic:
    return schemas.TurnPublic(
        index=turn.index,
        participant_action=turn.participant_action,
        opponent_action=turn.opponent_action,
        participant_before=schemas.Position(
            x=turn.participant_x_before, y=turn.participant_y_before
        ),
        opponent_before=schemas.Position(x=turn.opponent_x_before, y=turn.opponent_y_before),
        participant_after=schemas.Position(x=turn.participant_x_after, y=turn.participant_y_after),
        opponent_after=schemas.Position(x=turn.opponent_x_after, y=turn.opponent_y_after),
        timed_out=turn.timed_out,
    )


def round_result(unit: Unit, round_) -> schemas.RoundResult:
    texts = unit.protocol.shown_texts
    return schemas.RoundResult(
        index=round_.index,
        objective=round_.participant_objective,
        opponent_objective=round_.opponent_objective,
        outcome=round_.outcome,
        success=round_.participant_success,
        opponent_success=round_.opponent_success,
        opponent_reaction=texts.opponent_success
        if round_.opponent_success
        else texts.opponent_failure,
        participant_score=round_.participant_score,
        opponent_score=round_.opponent_score,
    )


def round_view(round_) -> schemas.RoundView:
    resolved = [t for t in round_.turns if t.resolved_at is not None]
    first = round_.turns[0]
    mine = [schemas.Position(x=first.participant_x_before, y=first.participant_y_before)]
    theirs = [schemas.Position(x=first.opponent_x_before, y=first.opponent_y_before)]
    for t in resolved:
        mine.append(schemas.Position(x=t.participant_x_after, y=t.participant_y_after))
        theirs.append(schemas.Position(x=t.opponent_x_after, y=t.opponent_y_after))
    return schemas.RoundView(
        index=round_.index,
        objective=round_.participant_objective,
        participant_path=mine,
        opponent_path=theirs,
    )


def _last_resolved(round_):
    resolved = [t for t in round_.turns if t.resolved_at is not None] if round_ else []
    return resolved[-1] if resolved else None


def game_view(unit: Unit) -> schemas.GameView:
    p, participant, now = unit.protocol, unit.participant, unit.now
    block = current_block(participant)
    current = latest_round(unit, block) if block.started_at else None
    ended = latest_ended_round(unit, block) if block.started_at else None
    turn = open_turn(current) if current else None
    shown, status, seconds_left, opens_in = current, "turn", None, None
    human = block.opponent == HUMAN
    entry = lobby_entry(unit) if human and block.started_at is None else None
    if entry is not None:
        status = "lobby"
    elif block.started_at is None:
        status = "ready"
    elif participant.paused:
        status, shown = "paused", ended
    elif turn is not None and now < turn.opened_at:
        status, shown = "outcome", ended
        opens_in = (turn.opened_at - now).total_seconds()
    elif turn is not None:
        seconds_left = max(0.0, (turn.deadline - now).total_seconds())
    last_turn = _last_resolved(shown)
    prompt = None
    if status == "ready":
        prompt = _start_prompt(p, block.position)
    elif status == "paused":
        prompt = p.shown_texts.idle_prompt
    return schemas.GameView(
        status=status,
        block=block.position,
        practice=block.position == 0,
        rounds=block.rounds,
        participant_score=block.participant_score,
        opponent_score=block.opponent_score,
        turn_seconds=p.timing.turn_seconds,
        grace_seconds=p.timing.grace_seconds,
        round=round_view(shown) if shown else None,
        turn=turn.index if status == "turn" else None,
        seconds_left=seconds_left,
        opens_in=opens_in,
        last_turn=turn_public(last_turn) if last_turn else None,
        last_round=round_result(unit, ended) if ended else None,
        prompt=prompt,
        lobby=_lobby(unit, entry) if entry is not None else None,
        partner=_partner(block) if human and p.human.told else None,
        awaiting_partner=status == "turn"
        and turn is not None
        and turn.action_received_at is not None,
    )


def _lobby(unit: Unit, entry) -> schemas.LobbyView:
    human = unit.protocol.human
    return schemas.LobbyView(
        waited_seconds=max(0.0, (unit.now - entry.entered_at).total_seconds()),
        max_wait_seconds=human.max_wait_seconds,
        told=human.told,
    )


def _partner(block) -> str | None:
    """Who sits across a human block now (None before the lobby seated anybody)."""
    if block.partner_kind is None:
        return None
    return HUMAN if block.partner_kind == HUMAN else "agent"


def _start_prompt(p, position: int) -> str:
    """What the participant reads before a block: the instructions' last paragraph before the
    practice, the practice's end before the first block after it, else the block's start."""
    if position == 0:
        return PARAGRAPHS.split(p.shown_texts.instructions)[-1].strip()
    if position == 1 and p.practice.rounds:
        return p.shown_texts.practice_done
    return p.shown_texts.block_start


def page(unit: Unit) -> schemas.Page | None:
    """The texts of the participant's current page, and only of it: nothing reaches the
    browser before the participant reaches the page that shows it."""
    p = unit.protocol
    stage = unit.participant.stage
    if stage == "demographics":
        d = p.demographics
        return schemas.DemographicsPage(
            genders=list(d.genders), min_age=d.min_age, max_age=d.max_age
        )
    if stage == "instructions":
        return schemas.InstructionsPage(
            instructions=p.shown_texts.instructions, practice_rounds=p.practice.rounds
        )
    if stage == "survey":
        return schemas.SurveyPage(
            items=[schemas.SurveyItemPublic(key=i.key, text=i.text) for i in p.survey.items],
            scale_min_label=p.survey.scale_min_label,
            scale_max_label=p.survey.scale_max_label,
        )
    if stage == "debrief":
        return schemas.DebriefPage(debrief=p.shown_texts.debrief)
    return None


def participant_state(unit: Unit) -> schemas.ParticipantState:
    participant = unit.participant
    completion = None
    if participant.stage == "complete":
        c = unit.protocol.completion
        preview = unit.study().preview
        if preview and c.code is not None:  # a preview link passed around earns nothing
            c = c.model_copy(update={"code": PREVIEW_CODE})
        completion = schemas.Completion(code=c.code, redirect_url=c.redirect(), preview=preview)
    return schemas.ParticipantState(
        participant_id=participant.public_id,
        stage=participant.stage,
        block=participant.current_block,
        blocks=sum(1 for b in participant.blocks if b.position > 0),
        game=game_view(unit) if participant.stage == "play" else None,
        completion=completion,
        page=page(unit),
    )


def study_public(study) -> schemas.StudyPublic:
    """What anybody with the link may read: the consent page, nothing of a later page."""
    p = protocol_of(study)
    return schemas.StudyPublic(
        code=study.code,
        title=p.shown_texts.title,
        consent=p.shown_texts.consent,
        language=p.language,
        preview=study.preview,
    )
