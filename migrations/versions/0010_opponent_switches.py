"""The adaptive opponent's decisions (issue 32; server/models.py's OpponentSwitch)

- opponent_switches: per adaptive block, after its warm-up, the posterior over the
  participant's type, the opponent before and after, and whether it switched.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "opponent_switches",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("block_id", sa.Integer(), nullable=False),
        sa.Column("round_index", sa.Integer(), nullable=False),
        sa.Column("warmup_rounds", sa.Integer(), nullable=False),
        sa.Column("closest", sa.String(length=16), nullable=True),
        sa.Column("posterior", sa.JSON(), nullable=True),
        sa.Column("from_opponent", sa.String(length=16), nullable=False),
        sa.Column("from_sha256", sa.String(length=64), nullable=False),
        sa.Column("to_opponent", sa.String(length=16), nullable=False),
        sa.Column("to_sha256", sa.String(length=64), nullable=False),
        sa.Column("switched", sa.Boolean(), nullable=False),
        sa.Column("decided_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["block_id"], ["blocks.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("block_id"),
    )


def downgrade() -> None:
    op.drop_table("opponent_switches")
