"""Studies: made from a loaded protocol, which they keep verbatim with its hash."""

from __future__ import annotations

import secrets
from datetime import datetime
from functools import lru_cache

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.errors import NotFound
from server.models import Participant, Study
from study_protocol import LoadedProtocol, Protocol


def create_study(session: Session, loaded: LoadedProtocol, now: datetime) -> Study:
    study = Study(
        code=secrets.token_hex(4),
        name=loaded.protocol.name,
        protocol_json=loaded.canonical_json,
        protocol_sha256=loaded.sha256,
        artefacts={
            kind: [{"sha256": a.sha256, "path": str(a.path)} for a in artefacts]
            for kind, artefacts in loaded.artefacts.items()
        },
        seed=secrets.randbits(31),
        created_at=now,
        token_key=secrets.token_hex(32),
    )
    session.add(study)
    session.commit()
    return study


def study_by_code(session: Session, code: str) -> Study:
    # PostgreSQL refuses a NUL character in any query text; no code holds one.
    study = None if "\x00" in code else session.scalar(select(Study).where(Study.code == code))
    if study is None:
        raise NotFound(f"no study with code {code!r}")
    return study


def list_studies(session: Session) -> list[Study]:
    return list(session.scalars(select(Study).order_by(Study.id)))


@lru_cache(maxsize=64)
def _parse(protocol_json: str) -> Protocol:
    return Protocol.model_validate_json(protocol_json)


def protocol_of(study: Study) -> Protocol:
    return _parse(study.protocol_json)


_BY_SHA256: dict[str, Protocol] = {}


def participant_protocol(participant: Participant) -> Protocol:
    """The protocol the participant enrolled under, found by the hash recorded at enrolment.

    A hash names one canonical protocol text, so the parsed protocol is kept per process and
    the study's row is read only the first time: a move need not load the study at all.
    """
    protocol = _BY_SHA256.get(participant.protocol_sha256)
    if protocol is None:
        protocol = _BY_SHA256.setdefault(
            participant.protocol_sha256, protocol_of(participant.study)
        )
    return protocol


def artefact_path(study: Study, opponent: str, sha256: str) -> str | None:
    for entry in study.artefacts.get(opponent, []):
        if entry["sha256"] == sha256:
            return entry["path"]
    return None
