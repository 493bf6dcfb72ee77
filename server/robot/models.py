"""The tables of in-person robot sessions (migration 0008).

A robot study's participant is a :class:`~server.models.Participant` with its blocks (one per
policy, in the counterbalanced order) and survey responses, as in a web study; what the web
study keeps as rounds and turns, a robot study keeps as trials and steps:

- :class:`RobotSession`: one per participant, with the robot's own credential (a bearer token
  made for this session only, never the experimenter's), and the robot link's last message.
- :class:`Trial`: one attempt at one trial of a block: its start position and objectives, the
  outcome judged from the track and the final one (with who changed it), whether it was
  interrupted (and which attempt repeats it), the tracker's longest gap.
- :class:`Step`: a decision of the robot's policy, one per longitudinal grid unit (0..4).
- :class:`TrackSample`: a tracked position pair as the robot streamed it.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import Boolean, Float, ForeignKey, Index, Integer, String, UniqueConstraint, false
from sqlalchemy.orm import Mapped, mapped_column

from server.models import Base


class RobotSession(Base):
    __tablename__ = "robot_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), unique=True
    )
    #: The robot's credential for this session (sha256 of the bearer token).
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime]
    #: The robot's last message (a decision or track), by the server's clock.
    link_seen_at: Mapped[datetime | None]
    #: The block whose pause before it ends at this time (None: no pause running).
    pause_until: Mapped[datetime | None]


class Trial(Base):
    __tablename__ = "robot_trials"
    __table_args__ = (
        UniqueConstraint("block_id", "index", "attempt"),
        Index("ix_robot_trials_session", "session_id", "status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("robot_sessions.id", ondelete="CASCADE"))
    block_id: Mapped[int] = mapped_column(ForeignKey("blocks.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)  # 1..trials of the block
    attempt: Mapped[int] = mapped_column(Integer, default=1)  # 2.. for repeats
    repeat_of_id: Mapped[int | None] = mapped_column(
        ForeignKey("robot_trials.id", ondelete="CASCADE")
    )
    participant_objective: Mapped[str] = mapped_column(String(8))
    opponent_objective: Mapped[str] = mapped_column(String(8))
    condition: Mapped[str] = mapped_column(String(16))
    participant_start: Mapped[int] = mapped_column(Integer)  # start position 0..4 (a column)
    opponent_start: Mapped[int] = mapped_column(Integer)
    #: ready (shown to read out), running, ended, interrupted
    status: Mapped[str] = mapped_column(String(12))
    started_at: Mapped[datetime | None]
    ended_at: Mapped[datetime | None]
    #: meet/pass as the track says (the meet rule at the finish line), and as it stands.
    judged_outcome: Mapped[str | None] = mapped_column(String(8))
    final_outcome: Mapped[str | None] = mapped_column(String(8))
    #: Who changed the outcome from the judged one (the experimenter's name or role), and when.
    overridden_by: Mapped[str | None] = mapped_column(String(64))
    overridden_at: Mapped[datetime | None]
    participant_success: Mapped[bool | None] = mapped_column(Boolean)
    opponent_success: Mapped[bool | None] = mapped_column(Boolean)
    interrupted_reason: Mapped[str | None] = mapped_column(String(32))
    #: The robot's clock (seconds) of the newest position received: older ones are late.
    last_t: Mapped[float | None] = mapped_column(Float)
    #: The newest positions in the region's own metres (lateral, longitudinal).
    human_lateral_m: Mapped[float | None] = mapped_column(Float)
    human_long_m: Mapped[float | None] = mapped_column(Float)
    robot_lateral_m: Mapped[float | None] = mapped_column(Float)
    robot_long_m: Mapped[float | None] = mapped_column(Float)
    #: The robot's clock when the participant was last seen by the tracker.
    human_seen_t: Mapped[float | None] = mapped_column(Float)
    #: The longest tracker gap (seconds), how many positions were held, and whether the gap
    #: was longer than the protocol allows.
    longest_gap_s: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    held_positions: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    gap_too_long: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())


class Step(Base):
    __tablename__ = "robot_steps"
    __table_args__ = (UniqueConstraint("trial_id", "step"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("robot_trials.id", ondelete="CASCADE"))
    step: Mapped[int] = mapped_column(Integer)  # 0..4: the robot's grid rows travelled
    t: Mapped[float] = mapped_column(Float)  # the robot's clock
    received_at: Mapped[datetime]
    human_x_m: Mapped[float] = mapped_column(Float)  # as sent, in the protocol's frame
    human_y_m: Mapped[float] = mapped_column(Float)
    robot_x_m: Mapped[float] = mapped_column(Float)
    robot_y_m: Mapped[float] = mapped_column(Float)
    human_held: Mapped[bool] = mapped_column(Boolean, default=False)
    human_column: Mapped[int] = mapped_column(Integer)
    human_row: Mapped[int] = mapped_column(Integer)  # as tracked
    ideal_human_row: Mapped[int] = mapped_column(Integer)  # what the policy was given
    robot_column: Mapped[int] = mapped_column(Integer)
    robot_row: Mapped[int] = mapped_column(Integer)
    action: Mapped[str] = mapped_column(String(8))
    p_left: Mapped[float] = mapped_column(Float)
    p_straight: Mapped[float] = mapped_column(Float)
    p_right: Mapped[float] = mapped_column(Float)
    te: Mapped[float] = mapped_column(Float)
    waypoint_x_m: Mapped[float] = mapped_column(Float)
    waypoint_y_m: Mapped[float] = mapped_column(Float)


class TrackSample(Base):
    __tablename__ = "robot_track"
    __table_args__ = (Index("ix_robot_track_trial", "trial_id", "t"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("robot_trials.id", ondelete="CASCADE"))
    t: Mapped[float] = mapped_column(Float)
    human_x_m: Mapped[float | None] = mapped_column(Float)  # None: not seen (a dropout)
    human_y_m: Mapped[float | None] = mapped_column(Float)
    robot_x_m: Mapped[float] = mapped_column(Float)
    robot_y_m: Mapped[float] = mapped_column(Float)
    #: The participant was not seen: the last position is held in the trial's state.
    held: Mapped[bool] = mapped_column(Boolean, default=False)
