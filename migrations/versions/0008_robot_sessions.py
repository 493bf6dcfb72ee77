"""In-person robot sessions (SPEC §6; server/robot/models.py says what each column holds)

- robot_sessions: one per participant of a robot study, with the robot's own credential.
- robot_trials: each attempt at a trial (start position, objectives, judged and final outcome,
  who overrode it, interrupted and repeated attempts, the tracker's gaps).
- robot_steps: the policy's decisions, one per (trial, step), the answer a retry gets again.
- robot_track: the positions the robot streamed during a trial.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "robot_sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("participant_id", sa.Integer(), nullable=False),
        sa.Column("token_sha256", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("link_seen_at", sa.DateTime(), nullable=True),
        sa.Column("pause_until", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["participant_id"], ["participants.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["studies.id"],
        ),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("participant_id"),
        sa.UniqueConstraint("token_sha256"),
    )
    with op.batch_alter_table("robot_sessions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_robot_sessions_study_id"), ["study_id"], unique=False)

    op.create_table(
        "robot_trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("block_id", sa.Integer(), nullable=False),
        sa.Column("index", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("repeat_of_id", sa.Integer(), nullable=True),
        sa.Column("participant_objective", sa.String(length=8), nullable=False),
        sa.Column("opponent_objective", sa.String(length=8), nullable=False),
        sa.Column("condition", sa.String(length=16), nullable=False),
        sa.Column("participant_start", sa.Integer(), nullable=False),
        sa.Column("opponent_start", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(length=12), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.Column("judged_outcome", sa.String(length=8), nullable=True),
        sa.Column("final_outcome", sa.String(length=8), nullable=True),
        sa.Column("overridden_by", sa.String(length=64), nullable=True),
        sa.Column("overridden_at", sa.DateTime(), nullable=True),
        sa.Column("participant_success", sa.Boolean(), nullable=True),
        sa.Column("opponent_success", sa.Boolean(), nullable=True),
        sa.Column("interrupted_reason", sa.String(length=32), nullable=True),
        sa.Column("last_t", sa.Float(), nullable=True),
        sa.Column("human_lateral_m", sa.Float(), nullable=True),
        sa.Column("human_long_m", sa.Float(), nullable=True),
        sa.Column("robot_lateral_m", sa.Float(), nullable=True),
        sa.Column("robot_long_m", sa.Float(), nullable=True),
        sa.Column("human_seen_t", sa.Float(), nullable=True),
        sa.Column("longest_gap_s", sa.Float(), server_default="0", nullable=False),
        sa.Column("held_positions", sa.Integer(), server_default="0", nullable=False),
        sa.Column("gap_too_long", sa.Boolean(), server_default=sa.false(), nullable=False),
        sa.ForeignKeyConstraint(["block_id"], ["blocks.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["repeat_of_id"], ["robot_trials.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["session_id"], ["robot_sessions.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("block_id", "index", "attempt"),
    )
    with op.batch_alter_table("robot_trials", schema=None) as batch_op:
        batch_op.create_index("ix_robot_trials_session", ["session_id", "status"], unique=False)

    op.create_table(
        "robot_steps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("received_at", sa.DateTime(), nullable=False),
        sa.Column("human_x_m", sa.Float(), nullable=False),
        sa.Column("human_y_m", sa.Float(), nullable=False),
        sa.Column("robot_x_m", sa.Float(), nullable=False),
        sa.Column("robot_y_m", sa.Float(), nullable=False),
        sa.Column("human_held", sa.Boolean(), nullable=False),
        sa.Column("human_column", sa.Integer(), nullable=False),
        sa.Column("human_row", sa.Integer(), nullable=False),
        sa.Column("ideal_human_row", sa.Integer(), nullable=False),
        sa.Column("robot_column", sa.Integer(), nullable=False),
        sa.Column("robot_row", sa.Integer(), nullable=False),
        sa.Column("action", sa.String(length=8), nullable=False),
        sa.Column("p_left", sa.Float(), nullable=False),
        sa.Column("p_straight", sa.Float(), nullable=False),
        sa.Column("p_right", sa.Float(), nullable=False),
        sa.Column("te", sa.Float(), nullable=False),
        sa.Column("waypoint_x_m", sa.Float(), nullable=False),
        sa.Column("waypoint_y_m", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["robot_trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id", "step"),
    )
    op.create_table(
        "robot_track",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("t", sa.Float(), nullable=False),
        sa.Column("human_x_m", sa.Float(), nullable=True),
        sa.Column("human_y_m", sa.Float(), nullable=True),
        sa.Column("robot_x_m", sa.Float(), nullable=False),
        sa.Column("robot_y_m", sa.Float(), nullable=False),
        sa.Column("held", sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["robot_trials.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("robot_track", schema=None) as batch_op:
        batch_op.create_index("ix_robot_track_trial", ["trial_id", "t"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("robot_track", schema=None) as batch_op:
        batch_op.drop_index("ix_robot_track_trial")

    op.drop_table("robot_track")
    op.drop_table("robot_steps")
    with op.batch_alter_table("robot_trials", schema=None) as batch_op:
        batch_op.drop_index("ix_robot_trials_session")

    op.drop_table("robot_trials")
    with op.batch_alter_table("robot_sessions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_robot_sessions_study_id"))

    op.drop_table("robot_sessions")
