"""The experimenter's console: a study's status, preview studies, the withdrawal's funnel step

- studies.status: open, paused or closed (closed is final); participants already enrolled play
  on in each, only new enrolments are refused.
- studies.preview: a throwaway study of a draft protocol for the experimenter to try; the
  export views leave its rows out, as the exports, the monitor and the report do.
- withdrawals.step: the funnel step the participant had reached (enrolled, practice, block1..3,
  finished), so that the monitor's funnel can show withdrawals where they happened.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-16
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

ROUND_EXPORT = """
    CREATE VIEW round_export AS
    SELECT p.public_id AS participant_id,
           b.opponent AS opponent,
           r.condition AS condition,
           b.position AS block_order,
           r."index" AS round_index,
           r.participant_objective AS own_objective,
           CASE WHEN r.participant_success THEN 1 ELSE 0 END AS success,
           s.code AS study
    FROM rounds r
    JOIN blocks b ON r.block_id = b.id
    JOIN participants p ON b.participant_id = p.id
    JOIN studies s ON p.study_id = s.id
    WHERE b.position > 0 AND r.ended_at IS NOT NULL{preview}
"""
SURVEY_EXPORT = """
    CREATE VIEW survey_export AS
    SELECT p.public_id AS participant_id,
           b.opponent AS opponent,
           b.position AS block_order,
           sr.item AS item,
           sr.response AS response,
           s.code AS study
    FROM survey_responses sr
    JOIN blocks b ON sr.block_id = b.id
    JOIN participants p ON sr.participant_id = p.id
    JOIN studies s ON p.study_id = s.id{preview}
"""


def _views(round_filter: str, survey_filter: str) -> None:
    op.execute("DROP VIEW survey_export")
    op.execute("DROP VIEW round_export")
    op.execute(ROUND_EXPORT.format(preview=round_filter))
    op.execute(SURVEY_EXPORT.format(preview=survey_filter))


def upgrade() -> None:
    # Plain ADD COLUMNs (a batch copy of studies would trip over the views that read it).
    op.add_column(
        "studies", sa.Column("status", sa.String(8), nullable=False, server_default="open")
    )
    op.add_column(
        "studies", sa.Column("preview", sa.Boolean(), nullable=False, server_default=sa.false())
    )
    op.add_column("withdrawals", sa.Column("step", sa.String(16), nullable=True))
    _views(" AND NOT s.preview", "\n    WHERE NOT s.preview")


def downgrade() -> None:
    _views("", "")
    op.drop_column("withdrawals", "step")
    op.drop_column("studies", "preview")
    op.drop_column("studies", "status")
