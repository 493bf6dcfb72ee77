"""Studies: made from a loaded protocol, which they keep verbatim with its hash; opened,
paused and closed by the experimenter (or closed by their target of finished participants).

A study's status decides only who may *enrol*: people already in play on whatever it is, so a
pause or a close never cuts anybody's participation short. Closing is final: the data of a
closed study are complete, and what the report and the archive say of it stays true.
"""

from __future__ import annotations

import secrets
from datetime import datetime, timedelta
from functools import lru_cache
from pathlib import Path

from sqlalchemy import ColumnElement, delete, func, select, update
from sqlalchemy.orm import Session

from server.errors import Conflict, NotFound
from server.models import EnrolmentLimit, LobbyEntry, Pair, Participant, Study, Withdrawal
from server.services import erasure
from study_protocol import LoadedProtocol, Protocol

#: A preview study (and whatever the experimenter played in it) is deleted after this long.
PREVIEW_LIFETIME = timedelta(days=1)


def create_study(
    session: Session, loaded: LoadedProtocol, now: datetime, preview: bool = False
) -> Study:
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
        token_key=secrets.token_hex(32),  # the salt of its key (``server.keys``)
        preview=preview,
    )
    session.add(study)
    session.commit()
    return study


def participant_link(base: str, study) -> str:
    """The participant link of a study, with the recruitment platform's placeholders for the
    ids it passes (Prolific's ``{{%PROLIFIC_PID%}}`` ...), ready to paste into the platform."""
    participation = protocol_of(study).participation
    link = f"{base}/?study={study.code}"
    for name in (participation.id_parameter, participation.session_parameter):
        if name is not None:
            link += f"&{name}={{{{%{name}%}}}}"
    return link


def opponent_artefacts(study: Study) -> list[tuple[str, str | None]]:
    """The (sha256, path) of every artefact the study's participants may be given."""
    return [(e["sha256"], e.get("path")) for entries in study.artefacts.values() for e in entries]


def served_artefacts(session: Session) -> dict[str, Path]:
    """sha256 → file of every artefact a study of this database serves (or served): what a
    protocol sent through the API may name by hash beside the shipped opponents."""
    return {
        sha256: Path(path)
        for study in session.scalars(select(Study))
        for sha256, path in opponent_artefacts(study)
        if path
    }


def artefacts_in_use(session: Session) -> list[tuple[str, str | None]]:
    """The artefacts of the studies not closed (open or paused; not previews): those that
    the coming moves are likely to need."""
    in_use = select(Study).where(Study.status != "closed", Study.preview.is_(False))
    return [found for study in session.scalars(in_use) for found in opponent_artefacts(study)]


def study_by_code(session: Session, code: str) -> Study:
    # PostgreSQL refuses a NUL character in any query text; no code holds one.
    study = None if "\x00" in code else session.scalar(select(Study).where(Study.code == code))
    if study is None:
        raise NotFound(f"no study with code {code!r}")
    return study


def list_studies(session: Session) -> list[Study]:
    """The experimenter's studies (previews are not theirs to list)."""
    return list(session.scalars(select(Study).where(Study.preview.is_(False)).order_by(Study.id)))


def purge_previews(session: Session, now: datetime) -> None:
    """Delete the preview studies older than :data:`PREVIEW_LIFETIME`, with every row of them
    (uncommitted: the caller commits it with what it makes)."""
    old = select(Study.id).where(Study.preview.is_(True), Study.created_at < now - PREVIEW_LIFETIME)
    for participant_id in list(
        session.scalars(select(Participant.id).where(Participant.study_id.in_(old)))
    ):
        erasure.delete_rows(session, participant_id)
    for table in (EnrolmentLimit, Withdrawal, LobbyEntry, Pair):
        session.execute(
            delete(table)
            .where(table.study_id.in_(old))
            .execution_options(synchronize_session=False)
        )
    session.execute(
        delete(Study).where(Study.id.in_(old)).execution_options(synchronize_session=False)
    )


def target_of(study: Study) -> int | None:
    """The finished participants the study closes itself at: as raised, else the protocol's."""
    return study.target_raised_to or protocol_of(study).participation.target_finished


def set_status(
    session: Session, study: Study, status: str | None, target: int | None = None
) -> Study:
    """Open, pause or close a study, and raise its target. Closed is final (409 for anything
    else after it), except for a study that closed itself at its target: with a target above
    its finished participants (withdrawals may have taken some), it opens again to top up."""
    done = finished(session, study)
    if target is not None:
        if target <= done:
            raise Conflict(
                f"study {study.code} has {done} finished participants: a target of {target} "
                "would close it again at once; give a higher one"
            )
        study.target_raised_to = target
    if study.status == "closed" and status not in (None, "closed"):
        target_now = target_of(study)
        if not study.closed_at_target:
            raise Conflict(
                f"study {study.code} is closed, and a study you closed stays closed (its data "
                "are complete): make a new study from its protocol to enrol more participants"
            )
        if target_now is not None and done >= target_now:
            raise Conflict(
                f"study {study.code} closed at its target of {target_now} finished "
                f"participants and has {done}: raise the target to open it again"
            )
    if status is not None:
        if status != study.status:
            study.closed_at_target = False
        study.status = status
    session.commit()
    return study


def real(study_id) -> ColumnElement[bool]:
    """The study's participants who are no test data (``simulated``)."""
    return (Participant.study_id == study_id) & Participant.simulated.is_(False)


def finished(session: Session, study: Study) -> int:
    """The study's finished participants, test data left out."""
    return session.scalar(
        select(func.count()).where(real(study.id), Participant.stage == "complete")
    )


def close_when_full(session: Session, study_id: int, target: int | None) -> None:
    """Close the study if its target of finished participants (``target``, the protocol's, or
    the target as raised) is reached; test data do not count.

    Run it after the finish is committed: then whichever of two participants finishing at once
    commits last counts both, so the study cannot stay open at its target.
    """
    done = (
        select(func.count())
        .where(real(study_id), Participant.stage == "complete")
        .scalar_subquery()
    )
    goal = func.coalesce(Study.target_raised_to, target)
    session.execute(
        update(Study)
        .where(Study.id == study_id, Study.status != "closed", goal.is_not(None), done >= goal)
        .values(status="closed", closed_at_target=True)
        .execution_options(synchronize_session=False)
    )
    session.commit()


def refusal(session: Session, study: Study, now: datetime) -> str | None:
    """Why the study takes no new participants now, in words for the person refused; None
    while it is open. A preview past its lifetime enrols nobody (a link passed around)."""
    if study.preview and study.created_at < now - PREVIEW_LIFETIME:
        return "This preview has expired. Ask the researchers for the study's own link"
    if study.status == "open":
        return None
    if study.status == "paused":
        return (
            "This study is not taking new participants at the moment. Please try again later, "
            "or come back through the recruitment platform when the study is open again"
        )
    target = target_of(study)
    if study.closed_at_target or (target is not None and finished(session, study) >= target):
        return (
            "This study has all the participants it needs and is not taking new participants "
            "any more. Thank you for your interest"
        )
    return "This study has closed and is not taking new participants any more. Thank you"


@lru_cache(maxsize=64)
def _parse(protocol_json: str) -> Protocol:
    return Protocol.model_validate_json(protocol_json)


def protocol_of(study: Study) -> Protocol:
    return _parse(study.protocol_json)


def artefact_path(study: Study, opponent: str, sha256: str) -> str | None:
    """The file of artefact ``sha256`` of the study's ``opponent`` type (an adaptive block's:
    of any type)."""
    for entry in study.artefacts.get(opponent, []):
        if entry["sha256"] == sha256:
            return entry["path"]
    for entries in study.artefacts.values():
        for entry in entries:
            if entry["sha256"] == sha256:
                return entry["path"]
    return None
