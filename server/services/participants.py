"""A participant's way through the study: consent → demographics → instructions → practice →
(block → survey) x 3 → debrief → completion (SPEC §3).

Only a participant who consents is enrolled; nothing is stored for one who declines. Block order
and artefacts are assigned on enrolment (see ``assignment``).
"""

from __future__ import annotations

import hashlib
import secrets
from datetime import datetime

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, joinedload

from server.errors import Conflict, NotFound, ServiceError, Unauthorized
from server.models import Block, Participant, Study, SurveyResponse
from server.opponents import PRACTICE
from server.services.assignment import choose_artefact, choose_block_order
from server.services.studies import participant_protocol, protocol_of


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def by_token(session: Session, token: str | None) -> Participant:
    if not token:
        raise Unauthorized("missing participant token (Authorization: Bearer <token>)")
    # FOR UPDATE (PostgreSQL; SQLite's BEGIN IMMEDIATE already serialises writers): two requests
    # of one participant, on any two workers, take turns instead of both reading the same turn.
    # The blocks come with the participant (nearly every route needs them), before the route
    # changes anything that a lazy load would first have to flush.
    participant = session.scalar(
        select(Participant)
        .where(Participant.token_sha256 == token_hash(token))
        .options(joinedload(Participant.blocks))
        .with_for_update(of=Participant)
    )
    if participant is None:
        raise Unauthorized("unknown participant token (withdrawn, or from another database)")
    return participant


def enroll(
    session: Session, study: Study, url_params: dict, user_agent: str | None, now: datetime
) -> tuple[Participant, str]:
    p = protocol_of(study)
    # Arrivals take turns (the study's row is the lock), so concurrent ones on several workers
    # see each other's block orders and the counterbalancing holds.
    session.execute(select(Study.id).where(Study.id == study.id).with_for_update())
    arrival = (
        session.scalar(
            select(func.max(Participant.arrival_index)).where(Participant.study_id == study.id)
        )
        or 0
    ) + 1
    token = secrets.token_urlsafe(24)
    seed = int(np.random.SeedSequence([study.seed, arrival]).generate_state(1)[0] & 0x7FFFFFFF)
    order = choose_block_order(session, study, p.blocks.opponents)
    participant = Participant(
        public_id="p" + secrets.token_hex(4),
        study=study,
        token_sha256=token_hash(token),
        arrival_index=arrival,
        seed=seed,
        stage="demographics",
        current_block=0 if p.practice.rounds else 1,
        block_order=order,
        url_params=dict(url_params),
        consent_at=now,
        user_agent=(user_agent or "")[:300],
        protocol_sha256=study.protocol_sha256,
    )
    session.add(participant)
    if p.practice.rounds:
        participant.blocks.append(
            Block(position=0, opponent=PRACTICE, artefact_sha256=PRACTICE, rounds=p.practice.rounds)
        )
    for position, opponent in enumerate(order, start=1):
        participant.blocks.append(
            Block(
                position=position,
                opponent=opponent,
                artefact_sha256=choose_artefact(session, study, opponent),
                rounds=p.blocks.rounds,
            )
        )
        session.flush()
    session.commit()
    return participant, token


def _expect(participant: Participant, stage: str) -> None:
    if participant.stage != stage:
        raise Conflict(f"the participant is at {participant.stage}, not {stage}")


def record_demographics(session: Session, participant: Participant, age: int, gender: str):
    _expect(participant, "demographics")
    d = participant_protocol(participant).demographics
    if not d.min_age <= age <= d.max_age:
        raise ServiceError(f"age must be between {d.min_age} and {d.max_age}")
    if gender not in d.genders:
        raise ServiceError(f"gender must be one of {list(d.genders)}")
    participant.age, participant.gender = age, gender
    participant.stage = "instructions"
    session.commit()


def finish_instructions(session: Session, participant: Participant) -> None:
    _expect(participant, "instructions")
    participant.stage = "play"
    session.commit()


def record_survey(
    session: Session, participant: Participant, block: int, responses: dict[str, int], now
) -> None:
    _expect(participant, "survey")
    if block != participant.current_block:
        raise Conflict(f"the survey open is about block {participant.current_block}, not {block}")
    items = [i.key for i in participant_protocol(participant).survey.items]
    if sorted(responses) != sorted(items):
        raise ServiceError(f"answer exactly these items: {items}")
    row = next(b for b in participant.blocks if b.position == block)
    for item in items:
        session.add(
            SurveyResponse(
                participant_id=participant.id,
                block_id=row.id,
                item=item,
                response=responses[item],
                submitted_at=now,
            )
        )
    if block < max(b.position for b in participant.blocks):
        participant.current_block = block + 1
        participant.stage = "play"
    else:
        participant.stage = "debrief"
    session.commit()


def finish_debrief(session: Session, participant: Participant, now: datetime) -> None:
    _expect(participant, "debrief")
    participant.stage = "complete"
    participant.completed_at = now
    session.commit()


def find(session: Session, study: Study, public_id: str) -> Participant:
    participant = session.scalar(
        select(Participant).where(
            Participant.public_id == public_id, Participant.study_id == study.id
        )
    )
    if participant is None:
        raise NotFound(f"no participant {public_id!r} in study {study.code}")
    return participant
