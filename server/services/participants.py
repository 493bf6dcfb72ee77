"""A participant's way through the study: consent → demographics → instructions → practice →
(block → survey) x 3 → debrief → completion (SPEC §3).

Only a participant who consents is enrolled; nothing is stored for one who declines. Block order
and artefacts are assigned on enrolment (see ``assignment``). One person takes part once: an
enrolment that carries the recruitment id (or the request id) of a participant already in the
study is that participant, handed back with the same token, unless they finished or withdrew.
A study that is paused or closed enrols nobody new; those already in go on.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.errors import Conflict, NotFound, ServiceError, Unauthorized
from server.models import Block, Participant, Study, SurveyResponse, Withdrawal
from server.opponents import PRACTICE
from server.rows import Row
from server.services import game
from server.services.assignment import choose_artefact, choose_block_order
from server.services.studies import close_when_full, participant_protocol, protocol_of, refusal

#: ``last_seen_at`` is written at most this often by requests that change nothing else.
SEEN_RESOLUTION = timedelta(seconds=30)


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def keyed_hash(study: Study, purpose: str, value: str) -> str:
    """A hash of ``value`` that only this study's key gives (for ids and addresses kept)."""
    message = f"{purpose}:{value}".encode()
    return hmac.new(bytes.fromhex(study.token_key), message, hashlib.sha256).hexdigest()


def derive_token(study: Study, public_id: str) -> str:
    """The participant's bearer token, the same each time: a repeated enrolment gets it again.

    The database keeps only the token's hash (as for tokens of participants enrolled before
    tokens were derived, which were random).
    """
    digest = bytes.fromhex(keyed_hash(study, "token", public_id))
    return base64.urlsafe_b64encode(digest[:24]).decode()


def seen(participant: Participant | Row, now: datetime) -> None:
    """Note a request of the participant's (the abandonment clock starts again)."""
    last = participant.last_seen_at
    if last is None or now - last >= SEEN_RESOLUTION or now < last:
        participant.last_seen_at = now


def by_token(session: Session, token: str | None, now: datetime) -> Row:
    """The participant of this bearer token, locked, with what their requests read (see
    :func:`game.lock_participant`); their activity noted."""
    if not token:
        raise Unauthorized("missing participant token (Authorization: Bearer <token>)")
    participant = game.lock_participant(session, token_sha256=token_hash(token))
    if participant is None:
        raise Unauthorized("unknown participant token (withdrawn, or from another database)")
    seen(participant, now)
    return participant


@dataclass(frozen=True)
class Enrolment:
    participant: Row  # as :func:`by_token` reads it
    token: str
    #: False: a participant already enrolled came back (a second tab, device, or a retry).
    new: bool


def lock_study(session: Session, study: Study) -> None:
    """Arrivals take turns (the study's row is the lock), so concurrent ones on several workers
    see each other's block orders and recruitment ids."""
    session.execute(select(Study.id).where(Study.id == study.id).with_for_update())


def enroll(
    session: Session,
    study: Study,
    url_params: dict,
    request_id: str | None,
    user_agent: str | None,
    now: datetime,
) -> Enrolment:
    """The participant of this consent: a new one, or the one these ids already name.

    Call with the study locked (:func:`lock_study`).
    """
    p = protocol_of(study)
    parameter = p.participation.id_parameter
    recruitment_id = None
    if parameter is not None:
        recruitment_id = (url_params.get(parameter) or "").strip() or None
    if recruitment_id is None and parameter and p.participation.id_required:
        raise ServiceError(
            f"this study's link must carry your {parameter}: please open the study from the "
            "recruitment platform's page"
        )
    returning = _enrolled(session, study, recruitment_id, request_id)
    if returning is not None:
        if returning.stage == "complete":
            raise Conflict(
                "You have already completed this study (participant "
                f"{returning.public_id}). Each person takes part once. Thank you!"
            )
        seen(returning, now)
        session.commit()
        return _enrolment(session, study, returning, new=False)
    if recruitment_id is not None and _withdrawn(session, study, recruitment_id):
        raise Conflict(
            "Your participation in this study was withdrawn and your data deleted, so you "
            "cannot take part again."
        )
    refused = refusal(session, study)
    if refused is not None:
        raise Conflict(refused)
    participant = _new_participant(session, study, p, url_params, user_agent, now)
    participant.recruitment_id, participant.request_id = recruitment_id, request_id
    session.commit()
    return _enrolment(session, study, participant, new=True)


def _enrolment(session: Session, study: Study, participant: Participant, new: bool) -> Enrolment:
    """The enrolment of a committed participant, read again as every later request reads it."""
    row = game.lock_participant(session, id=participant.id)
    return Enrolment(row, derive_token(study, participant.public_id), new)


def _enrolled(
    session: Session, study: Study, recruitment_id: str | None, request_id: str | None
) -> Participant | None:
    """The participant with this recruitment id (the person), else with this request id."""
    for column, key in (
        (Participant.recruitment_id, recruitment_id),
        (Participant.request_id, request_id),
    ):
        if key is not None:
            participant = session.scalar(
                select(Participant).where(Participant.study_id == study.id, column == key)
            )
            if participant is not None:
                return participant
    return None


def _withdrawn(session: Session, study: Study, recruitment_id: str) -> bool:
    digest = keyed_hash(study, "recruitment", recruitment_id)
    return (
        session.scalar(
            select(func.count())
            .select_from(Withdrawal)
            .where(Withdrawal.study_id == study.id, Withdrawal.recruitment_sha256 == digest)
        )
        > 0
    )


def _new_participant(session, study: Study, p, url_params, user_agent, now) -> Participant:
    arrival = (
        session.scalar(
            select(func.max(Participant.arrival_index)).where(Participant.study_id == study.id)
        )
        or 0
    ) + 1
    seed = int(np.random.SeedSequence([study.seed, arrival]).generate_state(1)[0] & 0x7FFFFFFF)
    order = choose_block_order(session, study, p.blocks.opponents, now)
    public_id = "p" + secrets.token_hex(4)
    participant = Participant(
        public_id=public_id,
        study=study,
        token_sha256=token_hash(derive_token(study, public_id)),
        arrival_index=arrival,
        seed=seed,
        stage="demographics",
        current_block=0 if p.practice.rounds else 1,
        block_order=order,
        url_params=dict(url_params),
        consent_at=now,
        last_seen_at=now,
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
                artefact_sha256=choose_artefact(session, study, opponent, now),
                rounds=p.blocks.rounds,
            )
        )
        session.flush()
    return participant


def _expect(participant: Row, stage: str) -> None:
    if participant.stage != stage:
        raise Conflict(f"the participant is at {participant.stage}, not {stage}")


def record_demographics(session: Session, participant: Row, age: int, gender: str):
    _expect(participant, "demographics")
    d = participant_protocol(participant).demographics
    if not d.min_age <= age <= d.max_age:
        raise ServiceError(f"age must be between {d.min_age} and {d.max_age}")
    if gender not in d.genders:
        raise ServiceError(f"gender must be one of {list(d.genders)}")
    participant.age, participant.gender = age, gender
    participant.stage = "instructions"
    session.commit()


def finish_instructions(session: Session, participant: Row) -> None:
    _expect(participant, "instructions")
    participant.stage = "play"
    session.commit()


def record_survey(
    session: Session, participant: Row, block: int, responses: dict[str, int], now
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


def finish_debrief(session: Session, participant: Row, now: datetime) -> None:
    _expect(participant, "debrief")
    participant.stage = "complete"
    participant.completed_at = now
    session.commit()
    target = participant_protocol(participant).participation.target_finished
    close_when_full(session, participant.study_id, target)


def find(session: Session, study: Study, public_id: str) -> Participant:
    query = select(Participant).where(
        Participant.public_id == public_id, Participant.study_id == study.id
    )
    # PostgreSQL refuses a NUL character in query text; no id holds one.
    participant = None if "\x00" in public_id else session.scalar(query)
    if participant is None:
        raise NotFound(f"no participant {public_id!r} in study {study.code}")
    return participant
