"""A real study's integrity: one participation per recruitment id, activity and abandonment,
counters for the monitor, turns reopened after a restart, the enrolment rate limit, the
server's heartbeat

- studies.token_key: the key participant tokens are derived from, so that a repeated enrolment
  (same recruitment id, or a retried request) hands back the same token.
- participants.recruitment_id / request_id: unique per study (NULLs never collide).
- participants.last_seen_at: the last request of the participant's (abandonment is derived).
- blocks.rounds_played / timed_out_turns / inactive_rounds: kept with the block scores, so
  the monitor reads one row per block instead of scanning rounds.
- turns.reopened_after_restart, and a partial index of the open turns (one per playing
  participant at most), which the restart and the overdue-turn sweep look up.
- withdrawals.recruitment_sha256: a keyed hash of the withdrawn person's recruitment id, so
  that the same person is not enrolled again.
- server_heartbeat (one row): when a server was last up, and which start of it reopened the
  turns.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

import secrets
from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    connection = op.get_bind()
    # Plain ADD COLUMNs and indexes only: a batch copy of these tables would trip over the
    # export views that read them (SQLite checks views when a table is renamed).
    op.add_column(
        "studies", sa.Column("token_key", sa.String(64), nullable=False, server_default="")
    )
    studies = sa.table("studies", sa.column("id", sa.Integer), sa.column("token_key", sa.String))
    for (study_id,) in connection.execute(sa.select(studies.c.id)).all():
        connection.execute(
            studies.update()
            .where(studies.c.id == study_id)
            .values(token_key=secrets.token_hex(32))
        )

    op.add_column("participants", sa.Column("recruitment_id", sa.String(200), nullable=True))
    op.add_column("participants", sa.Column("request_id", sa.String(64), nullable=True))
    op.add_column("participants", sa.Column("last_seen_at", sa.DateTime(), nullable=True))
    op.create_index(
        "uq_participants_recruitment", "participants", ["study_id", "recruitment_id"], unique=True
    )
    op.create_index(
        "uq_participants_request", "participants", ["study_id", "request_id"], unique=True
    )
    op.execute(
        """
        UPDATE participants SET last_seen_at = COALESCE(
            (SELECT MAX(t.action_received_at) FROM turns t
             JOIN rounds r ON r.id = t.round_id JOIN blocks b ON b.id = r.block_id
             WHERE b.participant_id = participants.id),
            completed_at, consent_at)
        """
    )

    for name in ("rounds_played", "timed_out_turns", "inactive_rounds"):
        op.add_column(
            "blocks", sa.Column(name, sa.Integer(), nullable=False, server_default="0")
        )
    op.execute(
        """
        UPDATE blocks SET
            rounds_played = (SELECT COUNT(*) FROM rounds r
                             WHERE r.block_id = blocks.id AND r.ended_at IS NOT NULL),
            timed_out_turns = (SELECT COALESCE(SUM(r.timed_out_turns), 0) FROM rounds r
                               WHERE r.block_id = blocks.id AND r.ended_at IS NOT NULL),
            inactive_rounds = (SELECT COUNT(*) FROM rounds r
                               WHERE r.block_id = blocks.id AND r.inactive)
        """
    )

    op.add_column(
        "turns",
        sa.Column(
            "reopened_after_restart", sa.Boolean(), nullable=False, server_default=sa.false()
        ),
    )
    op.create_index(
        "ix_turns_open",
        "turns",
        ["round_id"],
        sqlite_where=sa.text("resolved_at IS NULL"),
        postgresql_where=sa.text("resolved_at IS NULL"),
    )

    op.add_column("withdrawals", sa.Column("recruitment_sha256", sa.String(64), nullable=True))

    op.create_table(
        "enrolment_limits",
        sa.Column("study_id", sa.Integer(), sa.ForeignKey("studies.id"), primary_key=True),
        sa.Column("address_sha256", sa.String(64), primary_key=True),
        sa.Column("window_start", sa.DateTime(), nullable=False),
        sa.Column("count", sa.Integer(), nullable=False),
    )
    heartbeat = op.create_table(
        "server_heartbeat",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("alive_at", sa.DateTime(), nullable=False),
        sa.Column("start_id", sa.String(32), nullable=True),
    )
    # Its one row, there from the start (workers coming up together lock it): the server was
    # last up when the last turn resolved, as far as this database knows.
    turns = sa.table("turns", sa.column("resolved_at", sa.DateTime))
    latest = connection.scalar(sa.select(sa.func.max(turns.c.resolved_at)))
    now = datetime.now(UTC).replace(tzinfo=None)
    op.bulk_insert(heartbeat, [{"id": 1, "alive_at": latest or now, "start_id": None}])


def downgrade() -> None:
    op.drop_table("server_heartbeat")
    op.drop_table("enrolment_limits")
    op.drop_index("ix_turns_open", table_name="turns")
    op.drop_index("uq_participants_request", table_name="participants")
    op.drop_index("uq_participants_recruitment", table_name="participants")
    for table, column in (
        ("withdrawals", "recruitment_sha256"),
        ("turns", "reopened_after_restart"),
        ("blocks", "inactive_rounds"),
        ("blocks", "timed_out_turns"),
        ("blocks", "rounds_played"),
        ("participants", "last_seen_at"),
        ("participants", "request_id"),
        ("participants", "recruitment_id"),
        ("studies", "token_key"),
    ):
        op.drop_column(table, column)
