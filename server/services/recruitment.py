"""The recruitment platform's side of a study: the bonus file and the platform's statuses.

Prolific's bulk bonus takes ``participant id,amount`` lines; its submissions export has each
participant's id and status (APPROVED, AWAITING REVIEW, RETURNED, TIMED-OUT, REJECTED, ...).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.errors import Conflict, ServiceError
from server.models import Block, Participant, Study
from server.services.participants import normalise_id
from server.services.studies import protocol_of

#: Bonus amounts are paid in hundredths of the currency.
CENTS = 100
#: The most rows an imported export may have (a study of that many submissions is large).
MAX_IMPORT_ROWS = 100_000
#: Column names that hold the platform's id of the person, and the submission's status.
ID_COLUMNS = ("participant id", "participant_id", "prolific_pid", "prolific id")
STATUS_COLUMNS = ("status", "submission status")


@dataclass(frozen=True)
class Bonus:
    rate: float
    #: (the platform's id of the person, points, amount in cents), finishers only.
    rows: list[tuple[str, int, int]]
    #: Finishers whose link carried no recruitment id: nobody to pay through the platform.
    without_id: int

    @property
    def total_cents(self) -> int:
        return sum(cents for _, _, cents in self.rows)

    def csv(self) -> str:
        lines = ["participant_id,amount"]
        lines += [f"{pid},{cents // CENTS}.{cents % CENTS:02d}" for pid, _, cents in self.rows]
        return "\n".join(lines) + "\n"


def bonus(session: Session, study: Study) -> Bonus:
    """Each finisher's bonus: their points over the study's blocks (not the practice) times the
    protocol's ``bonus_per_point``, rounded to the cent; test data left out."""
    p = protocol_of(study).participation
    if p.bonus_per_point is None:
        raise Conflict(
            f"study {study.code}'s protocol sets no participation.bonus_per_point: there is no "
            "bonus to pay"
        )
    points = func.coalesce(func.sum(Block.participant_score), 0)
    query = (
        select(Participant.url_params, Participant.recruitment_id, points)
        .join(Block, Block.participant_id == Participant.id)
        .where(
            Participant.study_id == study.id,
            Participant.stage == "complete",
            Participant.simulated.is_(False),
            Block.position > 0,
        )
        .group_by(Participant.id)
        .order_by(Participant.arrival_index)
    )
    rows, without_id = [], 0
    for url_params, recruitment_id, scored in session.execute(query):
        sent = (url_params or {}).get(p.id_parameter or "", "").strip() or recruitment_id
        if not sent:
            without_id += 1
            continue
        rows.append((sent, int(scored), round(int(scored) * p.bonus_per_point * CENTS)))
    return Bonus(p.bonus_per_point, rows, without_id)


@dataclass
class Imported:
    matched: int = 0
    #: The export's ids that are no participant of the study (returned before consenting, say).
    unmatched: int = 0
    statuses: dict[str, int] = field(default_factory=dict)


def _column(header: list[str], names: tuple[str, ...], what: str) -> int:
    folded = [h.strip().lower() for h in header]
    for name in names:
        if name in folded:
            return folded.index(name)
    raise ServiceError(
        f"the file has no {what} column (looked for {', '.join(repr(n) for n in names)}; its "
        f"header is {', '.join(repr(h) for h in header) or 'empty'})"
    )


def import_statuses(session: Session, study: Study, text: str) -> Imported:
    """Mark the study's participants with the platform's status of their submission, from the
    platform's export (CSV with a participant id and a status column). A later import
    overwrites an earlier one's status of the same person."""
    try:
        rows = list(csv.reader(io.StringIO(text.lstrip("\ufeff"), newline="")))
    except csv.Error as error:
        raise ServiceError(f"the file is not CSV as the platform writes it: {error}") from None
    header = rows[0] if rows else []
    id_at = _column(header, ID_COLUMNS, "participant id")
    status_at = _column(header, STATUS_COLUMNS, "status")
    wanted: dict[str, str] = {}
    for n, row in enumerate(rows[1:], start=2):
        if n > MAX_IMPORT_ROWS + 1:
            raise ServiceError(f"the file has more than {MAX_IMPORT_ROWS} rows")
        if not any(cell.strip() for cell in row):
            continue
        if len(row) <= max(id_at, status_at):
            raise ServiceError(f"row {n} has {len(row)} cells, fewer than the header's")
        status = row[status_at].strip().upper()
        if not status or len(status) > 32:
            raise ServiceError(f"row {n}: the status {row[status_at]!r} is empty or too long")
        wanted[normalise_id(row[id_at])] = status
    result = Imported()
    ids, found = list(wanted), {}
    for start in range(0, len(ids), 500):  # bound the query's parameters
        found.update(
            (p.recruitment_id, p)
            for p in session.scalars(
                select(Participant).where(
                    Participant.study_id == study.id,
                    Participant.recruitment_id.in_(ids[start : start + 500]),
                )
            )
        )
    for recruitment_id, status in wanted.items():
        participant = found.get(recruitment_id)
        if participant is None:
            result.unmatched += 1
            continue
        participant.platform_status = status
        result.matched += 1
        result.statuses[status] = result.statuses.get(status, 0) + 1
    session.commit()
    return result
