"""The experimenter's side: the live monitor and withdrawals."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import case, delete, func, select
from sqlalchemy.orm import Session

from server import schemas
from server.models import Block, Participant, Round, Study, SurveyResponse, Turn, Withdrawal
from server.opponents import OpponentPool
from server.services.game import advance


def advance_study(session: Session, pool: OpponentPool, study: Study, now: datetime) -> None:
    """Resolve every participant's expired turns, so what the experimenter sees is current."""
    playing = session.scalars(
        select(Participant).where(Participant.study_id == study.id, Participant.stage == "play")
    )
    for participant in list(playing):
        advance(session, pool, participant, now)


def monitor(session: Session, study: Study, now: datetime) -> schemas.Monitor:
    stats = {
        block_id: row
        for block_id, *row in session.execute(
            select(
                Round.block_id,
                func.count(Round.id),
                func.sum(case((Round.participant_success, 1), else_=0)),
                func.sum(Round.timed_out_turns),
                func.sum(case((Round.inactive, 1), else_=0)),
                func.max(Round.ended_at),
            )
            .join(Block)
            .join(Participant)
            .where(Participant.study_id == study.id, Round.ended_at.is_not(None))
            .group_by(Round.block_id)
        )
    }
    totals: dict[str, list[int]] = {}
    people = []
    for p in session.scalars(
        select(Participant)
        .where(Participant.study_id == study.id)
        .order_by(Participant.arrival_index)
    ):
        blocks, last = [], p.consent_at
        for b in p.blocks:
            played, wins, timeouts, inactive, ended = stats.get(b.id, (0, 0, 0, 0, None))
            if ended and ended > last:
                last = ended
            if b.position > 0:
                t = totals.setdefault(b.opponent, [0, 0])
                t[0] += played
                t[1] += wins or 0
            blocks.append(
                schemas.BlockProgress(
                    position=b.position,
                    opponent=b.opponent,
                    artefact_sha256=b.artefact_sha256,
                    rounds_played=played,
                    rounds=b.rounds,
                    success_rate=(wins / played) if played else None,
                    timed_out_turns=timeouts or 0,
                    inactive_rounds=inactive or 0,
                )
            )
        people.append(
            schemas.ParticipantProgress(
                participant_id=p.public_id,
                arrival_index=p.arrival_index,
                stage=p.stage,
                current_block=p.current_block,
                paused=p.paused,
                block_order=p.block_order,
                consent_at=p.consent_at,
                completed_at=p.completed_at,
                last_activity=p.completed_at or last,
                blocks=blocks,
            )
        )
    return schemas.Monitor(
        study=study.code,
        now=now,
        participants=people,
        success_by_opponent={k: (w / n if n else None) for k, (n, w) in sorted(totals.items())},
    )


def withdraw(session: Session, participant: Participant, reason: str, now: datetime) -> Withdrawal:
    """Delete every row of a participant's, and log that (and only that) it happened."""
    block_ids = select(Block.id).where(Block.participant_id == participant.id)
    round_ids = select(Round.id).where(Round.block_id.in_(block_ids))
    counts = {}
    for name, statement in (
        ("turns", delete(Turn).where(Turn.round_id.in_(round_ids))),
        ("rounds", delete(Round).where(Round.block_id.in_(block_ids))),
        (
            "survey_responses",
            delete(SurveyResponse).where(SurveyResponse.participant_id == participant.id),
        ),
        ("blocks", delete(Block).where(Block.participant_id == participant.id)),
    ):
        counts[name] = session.execute(
            statement.execution_options(synchronize_session=False)
        ).rowcount
    log = Withdrawal(
        study_id=participant.study_id,
        participant_public_id=participant.public_id,
        withdrawn_at=now,
        reason=reason,
        rows_deleted={**counts, "participants": 1},
    )
    session.add(log)
    session.execute(delete(Participant).where(Participant.id == participant.id))
    session.commit()
    session.expunge_all()
    return log


def withdrawals(session: Session, study: Study) -> list[Withdrawal]:
    return list(
        session.scalars(
            select(Withdrawal).where(Withdrawal.study_id == study.id).order_by(Withdrawal.id)
        )
    )
