"""Who can be whom: study keys outside the database, refused enrolments, normalised ids

- studies.key_in_database: true for the studies made before the server's secret existed, whose
  ``token_key`` is their key itself; new studies derive their key from the secret and the
  ``token_key`` salt (``server.keys``).
- enrolment_refusals: enrolments refused for who they claimed to be, for the monitor.
- participants.recruitment_id normalised (NFKC, trimmed, case-folded), as enrolments now look
  it up; an id whose normal form another participant of the study already has stays as it was.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-20
"""

import unicodedata
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _normal(value: str) -> str:
    # As server.services.participants.normalise_id at this revision.
    return unicodedata.normalize("NFKC", unicodedata.normalize("NFKC", value).strip().casefold())


def upgrade() -> None:
    # Plain ADD COLUMN (a batch copy of studies would trip over the views that read it).
    op.add_column(
        "studies",
        sa.Column("key_in_database", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.execute("UPDATE studies SET key_in_database = TRUE")
    op.create_table(
        "enrolment_refusals",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("study_id", sa.Integer(), sa.ForeignKey("studies.id"), nullable=False),
        sa.Column("at", sa.DateTime(), nullable=False),
        sa.Column("reason", sa.String(16), nullable=False),
        sa.Column("participant_public_id", sa.String(16), nullable=True),
    )
    op.create_index("ix_enrolment_refusals_study_id", "enrolment_refusals", ["study_id"])

    connection = op.get_bind()
    participants = sa.table(
        "participants",
        sa.column("id", sa.Integer),
        sa.column("study_id", sa.Integer),
        sa.column("recruitment_id", sa.String),
    )
    taken: dict[int, set[str]] = {}
    rows = connection.execute(
        sa.select(participants.c.id, participants.c.study_id, participants.c.recruitment_id)
        .where(participants.c.recruitment_id.is_not(None))
        .order_by(participants.c.id)
    ).all()
    for _, study_id, value in rows:
        taken.setdefault(study_id, set()).add(value)
    for key, study_id, value in rows:
        normal = _normal(value)
        if normal != value and normal not in taken[study_id]:
            connection.execute(
                participants.update()
                .where(participants.c.id == key)
                .values(recruitment_id=normal)
            )
            taken[study_id].add(normal)


def downgrade() -> None:
    op.drop_index("ix_enrolment_refusals_study_id", "enrolment_refusals")
    op.drop_table("enrolment_refusals")
    op.drop_column("studies", "key_in_database")
