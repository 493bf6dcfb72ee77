"""The everyday recruitment tasks: test data, the platform's own status, topping up a study

- participants.simulated: a simulated participant (``corridor simulate``, the console's test
  button): kept, marked, and left out of counts, balance, target and report unless asked for.
- participants.platform_status: the recruitment platform's status of the submission (Prolific's
  ``RETURNED``, ``TIMED-OUT``, ...) as the experimenter imported it.
- studies.target_raised_to: the target of finished participants as the experimenter raised it
  (the protocol's own stays as it was made); studies.closed_at_target: the study closed itself
  at its target, so raising the target may open it again (a study the experimenter closed
  stays closed).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-21
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ADD COLUMN (a batch copy would trip over the views that read these tables).
    op.add_column(
        "participants",
        sa.Column("simulated", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.add_column("participants", sa.Column("platform_status", sa.String(32), nullable=True))
    op.add_column("studies", sa.Column("target_raised_to", sa.Integer(), nullable=True))
    op.add_column(
        "studies",
        sa.Column("closed_at_target", sa.Boolean(), nullable=False, server_default=sa.false()),
    )


def downgrade() -> None:
    op.drop_column("studies", "closed_at_target")
    op.drop_column("studies", "target_raised_to")
    op.drop_column("participants", "platform_status")
    op.drop_column("participants", "simulated")
