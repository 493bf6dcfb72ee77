"""Two people in one corridor (SPEC §7; server/models.py says what each column holds)

- pairs: two participants' human blocks played together, the seed of their rounds.
- lobby_entries: each wait at a human block's start and how it ended.
- blocks.pair_id, blocks.partner_kind: a human block's pair and who sits across now.
- rounds.partner_kind, partner_public_id, partner_inactive: who sat across in the round.
- turns.partner_reaction_ms, partner_timed_out: the human partner's side of the turn.
- participants.address_sha256: the enrolment's keyed address hash (never paired with itself).
- the view round_export gains partner_id and partner_kind (``corridor analyze --db`` can fit
  the crossed model; partner_id NULL where an agent sat across, partner_kind agent for rounds
  stored before).

Columns are only added (``ALTER TABLE ... ADD COLUMN``, the foreign key inline on SQLite): no
table is copied, so a large study migrates at once and the export views keep their tables.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


#: round_export as migration 0005 left it, and with the partner's columns.
ROUND_EXPORT = """
    CREATE VIEW round_export AS
    SELECT p.public_id AS participant_id,
           b.opponent AS opponent,
           r.condition AS condition,
           b.position AS block_order,
           r."index" AS round_index,
           r.participant_objective AS own_objective,
           CASE WHEN r.participant_success THEN 1 ELSE 0 END AS success,
           s.code AS study{partner}
    FROM rounds r
    JOIN blocks b ON r.block_id = b.id
    JOIN participants p ON b.participant_id = p.id
    JOIN studies s ON p.study_id = s.id
    WHERE b.position > 0 AND r.ended_at IS NOT NULL AND NOT s.preview
"""
PARTNER = """,
           r.partner_public_id AS partner_id,
           COALESCE(r.partner_kind, 'agent') AS partner_kind"""


def upgrade() -> None:
    op.create_table(
        "pairs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("made_at", sa.DateTime(), nullable=False),
        sa.Column("first_id", sa.Integer(), nullable=True),
        sa.Column("second_id", sa.Integer(), nullable=True),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.Column("end_reason", sa.String(length=16), nullable=True),
        sa.ForeignKeyConstraint(["first_id"], ["participants.id"], ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["second_id"], ["participants.id"], ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_pairs_study_id", "pairs", ["study_id"], unique=False)
    op.create_table(
        "lobby_entries",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("block_id", sa.Integer(), nullable=False),
        sa.Column("entered_at", sa.DateTime(), nullable=False),
        sa.Column("seen_at", sa.DateTime(), nullable=False),
        sa.Column("left_at", sa.DateTime(), nullable=True),
        sa.Column("outcome", sa.String(length=16), nullable=True),
        sa.Column("pair_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(["block_id"], ["blocks.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["pair_id"], ["pairs.id"], ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["study_id"], ["studies.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index(
        "ix_lobby_entries_participant_id", "lobby_entries", ["participant_id"], unique=False
    )
    op.create_index(
        "ix_lobby_waiting",
        "lobby_entries",
        ["study_id", "entered_at"],
        unique=False,
        sqlite_where=sa.text("outcome IS NULL"),
        postgresql_where=sa.text("outcome IS NULL"),
    )
    if op.get_bind().dialect.name == "sqlite":  # Alembic would copy the table for the key
        op.execute("ALTER TABLE blocks ADD COLUMN pair_id INTEGER REFERENCES pairs (id)")
    else:
        op.add_column("blocks", sa.Column("pair_id", sa.Integer(), nullable=True))
        op.create_foreign_key(None, "blocks", "pairs", ["pair_id"], ["id"])
    op.add_column("blocks", sa.Column("partner_kind", sa.String(length=16), nullable=True))
    op.add_column("participants", sa.Column("address_sha256", sa.String(length=64), nullable=True))
    op.add_column("rounds", sa.Column("partner_kind", sa.String(length=16), nullable=True))
    op.add_column("rounds", sa.Column("partner_public_id", sa.String(length=16), nullable=True))
    op.add_column(
        "rounds",
        sa.Column("partner_inactive", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.add_column("turns", sa.Column("partner_reaction_ms", sa.Float(), nullable=True))
    op.add_column("turns", sa.Column("partner_timed_out", sa.Boolean(), nullable=True))
    op.execute("DROP VIEW round_export")
    op.execute(ROUND_EXPORT.format(partner=PARTNER))


def downgrade() -> None:
    op.execute("DROP VIEW round_export")
    op.execute(ROUND_EXPORT.format(partner=""))
    op.drop_column("turns", "partner_timed_out")
    op.drop_column("turns", "partner_reaction_ms")
    op.drop_column("rounds", "partner_inactive")
    op.drop_column("rounds", "partner_public_id")
    op.drop_column("rounds", "partner_kind")
    op.drop_column("participants", "address_sha256")
    op.drop_column("blocks", "partner_kind")
    with op.batch_alter_table("blocks") as batch:  # its foreign key goes with it
        batch.drop_column("pair_id")
    op.drop_index("ix_lobby_waiting", table_name="lobby_entries")
    op.drop_index("ix_lobby_entries_participant_id", table_name="lobby_entries")
    op.drop_table("lobby_entries")
    op.drop_index("ix_pairs_study_id", table_name="pairs")
    op.drop_table("pairs")
