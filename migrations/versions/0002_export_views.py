"""Export views round_export and survey_export: the analysed rows with the CSV's key columns

Analysis can read the study database directly (``corridor analyse --db``) through these views;
they hold the same rows as rounds.csv and surveys.csv (practice and unfinished rounds left out).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.execute(
        """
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
        WHERE b.position > 0 AND r.ended_at IS NOT NULL
        """
    )
    op.execute(
        """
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
        JOIN studies s ON p.study_id = s.id
        """
    )


def downgrade() -> None:
    op.execute("DROP VIEW survey_export")
    op.execute("DROP VIEW round_export")
