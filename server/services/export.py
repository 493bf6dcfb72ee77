"""Tidy CSV exports (SPEC §4). Column names are a contract with ``analysis``; keep them.

- rounds: one row per analysed round (practice excluded), with at least ``participant_id,
  opponent, condition, block_order, round_index, own_objective, success``.
- turns: one row per resolved turn, practice included (``block_order`` 0, opponent ``random``).
- surveys: long form, ``participant_id, opponent, block_order, item, response``.
- participants: one row per participant, with recruitment ids and the artefacts played.
Expired turns are resolved before exporting (see ``game.advance``). Text cells that a
spreadsheet would read as a formula are neutralised (see :func:`neutralise`).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Block, Participant, Round, Study, SurveyResponse, Turn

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
)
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
    "consent_at",
    "completed_at",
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
)
_TURN_VALUES = (*TURN_COLUMNS[5:15], *TURN_COLUMNS[20:])
EXPORTS = ("rounds", "turns", "surveys", "participants")


def _iso(value):
    return value.isoformat() if value is not None else ""


def _b(value):
    return "" if value is None else int(value)


def round_rows(session: Session, study: Study) -> Iterable[dict]:
    query = (
        select(Participant.public_id, Block, Round)
        .join(Block, Block.participant_id == Participant.id)
        .join(Round, Round.block_id == Block.id)
        .where(Participant.study_id == study.id, Block.position > 0, Round.ended_at.is_not(None))
        .order_by(Participant.arrival_index, Block.position, Round.index)
    )
    for pid, block, r in session.execute(query):
        yield {
            "participant_id": pid,
            "opponent": block.opponent,
            "condition": r.condition,
            "block_order": block.position,
            "round_index": r.index,
            "own_objective": r.participant_objective,
            "success": _b(r.participant_success),
            "opponent_objective": r.opponent_objective,
            "outcome": r.outcome,
            "opponent_success": _b(r.opponent_success),
            "participant_score": r.participant_score,
            "opponent_score": r.opponent_score,
            "timed_out_turns": r.timed_out_turns,
            "inactive": _b(r.inactive),
            "artefact_sha256": block.artefact_sha256,
            "started_at": _iso(r.started_at),
            "ended_at": _iso(r.ended_at),
        }


def turn_rows(session: Session, study: Study) -> Iterable[dict]:
    query = (
        select(Participant.public_id, Block.opponent, Block.position, Round.index, Turn)
        .join(Block, Block.participant_id == Participant.id)
        .join(Round, Round.block_id == Block.id)
        .join(Turn, Turn.round_id == Round.id)
        .where(Participant.study_id == study.id, Turn.resolved_at.is_not(None))
        .order_by(Participant.arrival_index, Block.position, Round.index, Turn.index)
    )
    for pid, opponent, position, round_index, t in session.execute(query):
        yield {
            "participant_id": pid,
            "opponent": opponent,
            "block_order": position,
            "round_index": round_index,
            "turn_index": t.index,
            **{c: getattr(t, c) for c in _TURN_VALUES},
            "timed_out": _b(t.timed_out),
            "opened_at": _iso(t.opened_at),
            "deadline": _iso(t.deadline),
            "action_received_at": _iso(t.action_received_at),
            "resolved_at": _iso(t.resolved_at),
        }


def survey_rows(session: Session, study: Study) -> Iterable[dict]:
    query = (
        select(Participant.public_id, Block.opponent, Block.position, SurveyResponse)
        .join(Block, Block.participant_id == Participant.id)
        .join(SurveyResponse, SurveyResponse.block_id == Block.id)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index, Block.position, SurveyResponse.id)
    )
    for pid, opponent, position, s in session.execute(query):
        yield {
            "participant_id": pid,
            "opponent": opponent,
            "block_order": position,
            "item": s.item,
            "response": s.response,
            "submitted_at": _iso(s.submitted_at),
        }


def participant_rows(session: Session, study: Study) -> Iterable[dict]:
    query = (
        select(Participant)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index)
    )
    for p in session.scalars(query):
        artefacts = {b.opponent: b.artefact_sha256 for b in p.blocks}
        params = p.url_params or {}
        yield {
            "participant_id": p.public_id,
            "arrival_index": p.arrival_index,
            "stage": p.stage,
            "consent_at": _iso(p.consent_at),
            "completed_at": _iso(p.completed_at),
            "age": p.age if p.age is not None else "",
            "gender": p.gender or "",
            "block_order": "|".join(p.block_order),
            "artefact_non_te": artefacts.get("non_te", ""),
            "artefact_pos_te": artefacts.get("pos_te", ""),
            "artefact_neg_te": artefacts.get("neg_te", ""),
            "prolific_pid": params.get("PROLIFIC_PID", ""),
            "study_id": params.get("STUDY_ID", ""),
            "session_id": params.get("SESSION_ID", ""),
            "url_params": "&".join(f"{k}={v}" for k, v in sorted(params.items())),
            "protocol_sha256": p.protocol_sha256,
            "user_agent": p.user_agent or "",
        }


_SOURCES = {
    "rounds": (ROUND_COLUMNS, round_rows),
    "turns": (TURN_COLUMNS, turn_rows),
    "surveys": (SURVEY_COLUMNS, survey_rows),
    "participants": (PARTICIPANT_COLUMNS, participant_rows),
}


#: A cell starting with one of these is a formula to a spreadsheet (CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r", "\n", "|")


def neutralise(value):
    """Text a spreadsheet would run as a formula, prefixed with ``'`` so it stays text.

    Only strings are touched: numbers (negative ones too) stay numbers.
    """
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        return "'" + value
    return value


def export_csv(session: Session, study: Study, kind: str) -> str:
    columns, rows = _SOURCES[kind]
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: neutralise(v) for k, v in row.items()} for row in rows(session, study))
    return out.getvalue()
