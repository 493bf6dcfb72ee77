"""A participant's way through the study: consent → demographics → instructions → practice →
(block → survey) x 3 → debrief → completion (SPEC §3).

Only a participant who consents is enrolled; nothing is stored for one who declines. Block order
and artefacts are assigned on enrolment (see ``assignment``). One person takes part once: an
enrolment that carries the recruitment id (or the request id) of a participant already in the
study is that participant, handed back with the same token, unless they finished or withdrew.
A study that is paused or closed enrols nobody new; those already in go on.
"""

from __future__ import annotations

import hmac
import re
import secrets
import unicodedata
from dataclasses import dataclass
from datetime import datetime

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.errors import Conflict, NotFound, ServiceError
from server.keys import ServerKey, token_hash
from server.models import Block, EnrolmentRefusal, Participant, Study, Withdrawal
from server.opponents import PRACTICE
from server.play.unit import seen
from server.services.assignment import choose_artefact, choose_block_order
from server.services.studies import protocol_of, refusal
from study_protocol.schema import ADAPTIVE, HUMAN


def normalise_id(value: str) -> str:
    """A recruitment id as the one person it names: Unicode NFKC, trimmed, case-folded, so that
    ``PIDD`` and ``pidD`` (or a full-width ``ＰＩＤ``) are one participant, not two."""
    return unicodedata.normalize("NFKC", unicodedata.normalize("NFKC", value).strip().casefold())


@dataclass(frozen=True)
class Enrolment:
    """A participant enrolled (committed): their token, for the requests that follow."""

    token: str
    #: False: a participant already enrolled came back (a second tab, device, or a retry).
    new: bool


def lock_study(session: Session, study: Study) -> None:
    """Arrivals take turns (the study's row is the lock), so concurrent ones on several workers
    see each other's block orders and recruitment ids."""
    session.execute(select(Study.id).where(Study.id == study.id).with_for_update())


def admit(
    session: Session,
    keys: ServerKey,
    study: Study,
    url_params: dict,
    request_id: str | None,
    now: datetime,
) -> Participant | None:
    """Whether this link may enrol, before anyone consents: the participant it returns (its
    request id, or its recruitment id with the same session id as that one's first enrolment),
    None for a newcomer the study takes, or the refusal raised (4xx, logged for the monitor
    where it is about who the link claims to be). Call with the study locked."""
    p = protocol_of(study)
    parameter = p.participation.id_parameter
    url_params = as_sent(study, url_params)
    for name in (parameter, p.participation.session_parameter):
        if name is not None and PLACEHOLDER.match(url_params.get(name) or ""):
            raise ServiceError(
                f"this link still holds the recruitment platform's placeholder for {name}: "
                "open the study from the platform's page (researchers: try the study with the "
                "console's preview)"
            )
    recruitment_id = _recruitment_id(p, url_params)
    if recruitment_id is None and parameter and p.participation.id_required and not study.preview:
        _refused(session, study, "missing_id", None, now)
        raise ServiceError(
            f"this study's link must carry your {parameter}: please open the study from the "
            "recruitment platform's page"
        )
    returning = _returning(session, study, p, recruitment_id, url_params, request_id, now)
    if returning is not None:
        return returning
    if recruitment_id is not None and _withdrawn(session, keys, study, url_params, parameter):
        _refused(session, study, "withdrawn", None, now)
        raise Conflict(
            "Your participation in this study was withdrawn and your data deleted, so you "
            "cannot take part again."
        )
    refused = refusal(session, study, now)
    if refused is not None:
        raise Conflict(refused)
    return None


def as_sent(study: Study, url_params: dict) -> dict:
    """The link's parameters; in a preview (opened from the console, with the platform's
    placeholders still in its link) without the placeholders, so each opening is a newcomer."""
    if not study.preview:
        return url_params
    return {k: v for k, v in url_params.items() if not PLACEHOLDER.match(v or "")}


def _recruitment_id(p, url_params: dict) -> str | None:
    parameter = p.participation.id_parameter
    if parameter is None:
        return None
    return normalise_id(url_params.get(parameter) or "") or None


def enroll(
    session: Session,
    keys: ServerKey,
    study: Study,
    url_params: dict,
    request_id: str | None,
    user_agent: str | None,
    now: datetime,
    simulated: bool = False,
    address_sha256: str | None = None,
) -> Enrolment:
    """The participant of this consent: a new one, or the one these ids already name.

    A recruitment id can be known to others, so it alone hands over nobody: a participant is
    handed back to a request with their id only when it also carries what their first enrolment
    did — the same request id (a retry of it) or the same session id of the platform (a
    returner through the platform's link); see :func:`admit`. Call with the study locked
    (:func:`lock_study`). ``simulated``: test data (``corridor simulate``); ``address_sha256``:
    the keyed hash of the client's address (a human block never pairs one address with itself).
    """
    returning = admit(session, keys, study, url_params, request_id, now)
    if returning is not None:
        return returner(session, keys, study, returning, now)
    url_params = as_sent(study, url_params)
    p = protocol_of(study)
    participant = _new_participant(session, keys, study, p, url_params, user_agent, now, simulated)
    participant.recruitment_id = _recruitment_id(p, url_params)
    participant.request_id = request_id
    participant.address_sha256 = address_sha256
    session.commit()
    return _enrolment(session, keys, study, participant, new=True)


def returner(session: Session, keys: ServerKey, study: Study, participant: Participant, now):
    """A returning participant's enrolment, handed back at their arrival (they consented at
    their first)."""
    seen(participant, now)
    session.commit()
    return _enrolment(session, keys, study, participant, new=False)


#: A link's value as the platform's study URL holds it before the platform fills it in
#: (``{{%PROLIFIC_PID%}}``): the link the console shows, opened as it is.
PLACEHOLDER = re.compile(r"^\{\{%.*%\}\}$")
#: The answer to a request that names a participant by their id but proves nothing more.
UNPROVEN = (
    "This study was already started with your id, in another browser or window. To carry on, "
    "go back to that window, or open the study again from the recruitment platform's page "
    "(its link carries your session)."
)
#: The answer to a finished person's id without proof (their codes are not repeated to it).
FINISHED = "You have already completed this study. Each person takes part once. Thank you!"


def _returning(
    session: Session,
    study: Study,
    p,
    recruitment_id: str | None,
    url_params: dict,
    request_id: str | None,
    now: datetime,
) -> Participant | None:
    """The participant this enrolment is a repeat of: the one its request id made (a retry), or
    the one its recruitment id names if it carries the same session id as that one's first
    enrolment. A known id without either is refused (409, logged for the monitor)."""
    if request_id is not None:
        participant = session.scalar(
            select(Participant).where(
                Participant.study_id == study.id, Participant.request_id == request_id
            )
        )
        if participant is not None:
            return participant
    if recruitment_id is None:
        return None
    participant = session.scalar(
        select(Participant).where(
            Participant.study_id == study.id, Participant.recruitment_id == recruitment_id
        )
    )
    if participant is None:
        return None
    name = p.participation.session_parameter
    sent = (url_params.get(name) or "").strip() if name else ""
    if sent and hmac.compare_digest(
        sent.encode(), (participant.url_params.get(name) or "").strip().encode()
    ):
        return participant
    finished = participant.stage == "complete"
    _refused(session, study, "finished" if finished else "unproven_resume", participant, now)
    raise Conflict(FINISHED if finished else UNPROVEN)


def _refused(session: Session, study: Study, reason: str, participant, now: datetime) -> None:
    """Log a refused enrolment for the monitor (committed with the rate limit's count)."""
    public_id = participant.public_id if participant is not None else None
    session.add(
        EnrolmentRefusal(study_id=study.id, at=now, reason=reason, participant_public_id=public_id)
    )


def _enrolment(
    session: Session, keys: ServerKey, study: Study, participant: Participant, new: bool
) -> Enrolment:
    """The enrolment of a committed participant.

    A token is derived again for one who comes back; if the server's secret changed since
    (a restore with another key file), the stored hash follows, so the token handed out works.
    """
    token = keys.derive_token(study, participant.public_id)
    if participant.token_sha256 != token_hash(token):
        participant.token_sha256 = token_hash(token)
        session.commit()
    return Enrolment(token, new)


def _withdrawn(
    session: Session, keys: ServerKey, study: Study, url_params: dict, parameter: str
) -> bool:
    """Whether the person of this id was withdrawn (the log keeps a keyed hash of the id: of
    its normal form, and of the id as sent for withdrawals logged before ids were normalised)."""
    raw = (url_params.get(parameter) or "").strip()
    digests = {keys.keyed_hash(study, "recruitment", v) for v in (normalise_id(raw), raw)}
    return (
        session.scalar(
            select(func.count())
            .select_from(Withdrawal)
            .where(Withdrawal.study_id == study.id, Withdrawal.recruitment_sha256.in_(digests))
        )
        > 0
    )


def arrival_and_seed(session, study: Study) -> tuple[int, int]:
    """The study's next arrival index and the participant's seed drawn from it (web and robot
    sessions alike)."""
    arrival = (
        session.scalar(
            select(func.max(Participant.arrival_index)).where(Participant.study_id == study.id)
        )
        or 0
    ) + 1
    seed = int(np.random.SeedSequence([study.seed, arrival]).generate_state(1)[0] & 0x7FFFFFFF)
    return arrival, seed


def _new_participant(
    session, keys: ServerKey, study: Study, p, url_params, user_agent, now, simulated=False
) -> Participant:
    arrival, seed = arrival_and_seed(session, study)
    order = choose_block_order(session, study, p.blocks.opponents, now, simulated)
    public_id = "p" + secrets.token_hex(4)
    participant = Participant(
        public_id=public_id,
        study=study,
        token_sha256=token_hash(keys.derive_token(study, public_id)),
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
        simulated=simulated,
    )
    session.add(participant)
    if p.practice.rounds:
        participant.blocks.append(
            Block(position=0, opponent=PRACTICE, artefact_sha256=PRACTICE, rounds=p.practice.rounds)
        )
    for position, opponent in enumerate(order, start=1):
        # a human block holds its fallback agent's artefact (HUMAN if it has none: skip); an
        # adaptive block starts against an opponent of its start type
        agent = p.fallback_agent if opponent == HUMAN else opponent
        if opponent == ADAPTIVE:
            agent = p.adaptive.start
        artefact = (
            HUMAN
            if agent is None
            else choose_artefact(session, study, agent, now, simulated, block=opponent)
        )
        participant.blocks.append(
            Block(
                position=position,
                opponent=opponent,
                artefact_sha256=artefact,
                rounds=p.blocks.rounds,
            )
        )
        session.flush()
    return participant


def find(session: Session, study: Study, public_id: str) -> Participant:
    """The study's participant with this participant code, or else this recruitment id (the
    experimenter withdraws whoever the platform's message names)."""
    # PostgreSQL refuses a NUL character in query text; no id holds one.
    participant = None
    if "\x00" not in public_id:
        in_study = Participant.study_id == study.id
        participant = session.scalar(
            select(Participant).where(in_study, Participant.public_id == public_id)
        ) or session.scalar(
            select(Participant).where(
                in_study, Participant.recruitment_id == normalise_id(public_id)
            )
        )
    if participant is None:
        raise NotFound(
            f"no participant with the code or recruitment id {public_id!r} in study {study.code}"
        )
    return participant
