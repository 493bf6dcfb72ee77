"""ORM models: what SPEC §4 says each study, participant, block, round, turn and survey holds.

Times are UTC. A round's rows are written as it is played: a turn row is created when the turn
opens (with its deadline) and completed when it resolves, so a restart loses nothing.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    false,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


class UTCDateTime(TypeDecorator):
    """Aware UTC datetimes in, aware UTC datetimes out, on every backend.

    The conversions are written out rather than layered on ``DateTime``'s (a parse, then a
    ``replace``): a move reads some fifty datetimes, and the layered ones took a tenth of its
    server time. On SQLite the text is SQLAlchemy's own ``DateTime`` format, so files written
    before read the same.
    """

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is not None:
            value = naive_utc(value)
        return value

    def process_result_value(self, value, dialect):
        return aware_utc(value)

    def bind_processor(self, dialect):
        if dialect.name == "sqlite":
            return sqlite_text
        return super().bind_processor(dialect)

    def result_processor(self, dialect, coltype):
        if dialect.name == "sqlite":
            return from_sqlite_text
        return super().result_processor(dialect, coltype)


def require_aware(value: datetime) -> None:
    if value.tzinfo is None:
        raise ValueError("naive datetime given; use UTC-aware datetimes")


def naive_utc(value: datetime) -> datetime:
    require_aware(value)
    return value.astimezone(UTC).replace(tzinfo=None)


def aware_utc(value: datetime | None) -> datetime | None:
    if value is None:
        return None
    if value.tzinfo is not None:
        return value.astimezone(UTC)
    return datetime.combine(value.date(), value.time(), UTC)  # 4x faster than replace()


def sqlite_text(value: datetime | None) -> str | None:
    """SQLAlchemy's SQLite ``DateTime`` text of the UTC time."""
    if value is None:
        return None
    require_aware(value)
    if value.utcoffset():
        value = value.astimezone(UTC)
    return "%04d-%02d-%02d %02d:%02d:%02d.%06d" % (  # noqa: UP031 (a quarter faster than an f-string)
        value.year, value.month, value.day, value.hour, value.minute, value.second,
        value.microsecond,
    )  # fmt: skip


def from_sqlite_text(value: str | None) -> datetime | None:
    return datetime.fromisoformat(value + "+00:00") if value is not None else None


class Base(DeclarativeBase):
    type_annotation_map: ClassVar = {datetime: UTCDateTime, dict: JSON, list: JSON}


class Study(Base):
    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(32), unique=True)  # in participant links
    name: Mapped[str] = mapped_column(String(100))
    protocol_json: Mapped[str] = mapped_column(Text)
    protocol_sha256: Mapped[str] = mapped_column(String(64))
    #: {opponent type: [{"sha256": ..., "path": ...}, ...]} as resolved when the study was made.
    artefacts: Mapped[dict]
    seed: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime]
    #: The study's salt: its key is derived from it and the server's secret, which is kept
    #: outside the database (``server.keys``), so that a copy of the database gives away no
    #: token and no hashed address or recruitment id. Every study is made with one; the empty
    #: default is migration 0004's filler for the studies before it (SQLite cannot drop a
    #: column's default without copying the table past the views that read it); text("''")
    #: rather than "" so that Alembic's comparison (tests/server/test_schema.py) sees it.
    token_key: Mapped[str] = mapped_column(String(64), server_default=text("''"))
    #: A study made before the server had a secret: ``token_key`` is its key itself.
    key_in_database: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    #: open: enrolling; paused: no new enrolments for now; closed: none any more (final). Those
    #: already enrolled play on in all three.
    status: Mapped[str] = mapped_column(String(8), default="open", server_default="open")
    #: A throwaway study for the experimenter to try a draft protocol as a participant: never
    #: listed, exported or analysed, and deleted after a day (``services.studies``).
    preview: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    #: The target of finished participants as the experimenter raised it (None: the protocol's).
    target_raised_to: Mapped[int | None] = mapped_column(Integer)
    #: The study closed itself at its target: raising the target may open it again.
    closed_at_target: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())

    participants: Mapped[list[Participant]] = relationship(back_populates="study")


class Participant(Base):
    __tablename__ = "participants"
    __table_args__ = (
        UniqueConstraint("study_id", "arrival_index"),
        # NULLs never collide: participants without the id (or the request id) are not matched.
        Index("uq_participants_recruitment", "study_id", "recruitment_id", unique=True),
        Index("uq_participants_request", "study_id", "request_id", unique=True),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    public_id: Mapped[str] = mapped_column(String(16), unique=True)  # the id in every export
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    arrival_index: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    #: consent, demographics, instructions, play, survey, debrief, complete
    stage: Mapped[str] = mapped_column(String(16))
    current_block: Mapped[int] = mapped_column(Integer, default=0)  # 0 = practice
    #: The opponent types in the order this participant meets them.
    block_order: Mapped[list]
    #: Recruitment platform ids and other parameters the participant link carried.
    url_params: Mapped[dict]
    #: The recruitment platform's id of the person (the protocol names its URL parameter).
    recruitment_id: Mapped[str | None] = mapped_column(String(200))
    #: The browser's id of the enrolment request, so that a retried request is the same one.
    request_id: Mapped[str | None] = mapped_column(String(64))
    #: The participant's last request; no request for the protocol's abandonment time before
    #: finishing makes them abandoned (see ``services.assignment``).
    last_seen_at: Mapped[datetime | None]
    paused: Mapped[bool] = mapped_column(Boolean, default=False)
    idle_rounds: Mapped[int] = mapped_column(Integer, default=0)  # consecutive all-timeout rounds
    consent_at: Mapped[datetime]
    age: Mapped[int | None] = mapped_column(Integer)
    gender: Mapped[str | None] = mapped_column(String(64))
    user_agent: Mapped[str | None] = mapped_column(String(300))
    completed_at: Mapped[datetime | None]
    protocol_sha256: Mapped[str] = mapped_column(String(64))
    #: The move rate limit's window (see ``services.ratelimit``).
    move_window_start: Mapped[datetime | None]
    move_count: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    #: Test data (``corridor simulate``, the console's test button): left out of counts,
    #: balance, target and report unless asked for.
    simulated: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    #: The recruitment platform's status of the submission, as imported (Prolific: RETURNED,
    #: TIMED-OUT, APPROVED, ...).
    platform_status: Mapped[str | None] = mapped_column(String(32))
    #: The keyed hash of the enrolment's client address (as the enrolment limit counts it):
    #: a human block never pairs two participants of one address.
    address_sha256: Mapped[str | None] = mapped_column(String(64))

    study: Mapped[Study] = relationship(back_populates="participants")
    blocks: Mapped[list[Block]] = relationship(
        back_populates="participant",
        order_by="Block.position",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )


class Block(Base):
    __tablename__ = "blocks"
    __table_args__ = (UniqueConstraint("participant_id", "position"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer)  # 0 = practice, 1..3 = block order
    opponent: Mapped[str] = mapped_column(String(16))  # random (practice), non_te, pos_te, neg_te
    artefact_sha256: Mapped[str] = mapped_column(String(64))
    rounds: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    participant_score: Mapped[int] = mapped_column(Integer, default=0)
    opponent_score: Mapped[int] = mapped_column(Integer, default=0)
    # Counters kept with the scores, for the monitor (no scan of the rounds per poll):
    rounds_played: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    timed_out_turns: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    inactive_rounds: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    #: A human block's (SPEC §7): its pair once paired (a pair row outlives its blocks), and who
    #: sits across now: ``human``, or ``agent_fallback`` (nobody came, or the partner left);
    #: None before the lobby paired it, and for agent blocks.
    pair_id: Mapped[int | None] = mapped_column(ForeignKey("pairs.id"))
    partner_kind: Mapped[str | None] = mapped_column(String(16))

    participant: Mapped[Participant] = relationship(back_populates="blocks")
    round_rows: Mapped[list[Round]] = relationship(
        back_populates="block",
        order_by="Round.index",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )


class Round(Base):
    __tablename__ = "rounds"
    __table_args__ = (UniqueConstraint("block_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    block_id: Mapped[int] = mapped_column(ForeignKey("blocks.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)  # 1..rounds
    participant_objective: Mapped[str] = mapped_column(String(8))
    opponent_objective: Mapped[str] = mapped_column(String(8))
    condition: Mapped[str] = mapped_column(String(16))
    participant_start: Mapped[int] = mapped_column(Integer)  # start columns
    opponent_start: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime]
    ended_at: Mapped[datetime | None]
    outcome: Mapped[str | None] = mapped_column(String(8))
    participant_success: Mapped[bool | None] = mapped_column(Boolean)
    opponent_success: Mapped[bool | None] = mapped_column(Boolean)
    participant_score: Mapped[int | None] = mapped_column(Integer)  # block scores after it
    opponent_score: Mapped[int | None] = mapped_column(Integer)
    timed_out_turns: Mapped[int] = mapped_column(Integer, default=0)
    #: One of a run of rounds with every turn timed out that paused the game.
    inactive: Mapped[bool] = mapped_column(Boolean, default=False)
    #: Who sat across (SPEC §7): ``agent`` (None in rounds stored before human partners),
    #: ``human`` or ``agent_fallback``; the partner's public id when it was a person. A round
    #: of two people is a row of each, from their own side (their frame: both at the bottom).
    partner_kind: Mapped[str | None] = mapped_column(String(16))
    partner_public_id: Mapped[str | None] = mapped_column(String(16))
    #: One of the partner's idle rounds that ended the pair (the agent took the seat after it).
    partner_inactive: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())

    block: Mapped[Block] = relationship(back_populates="round_rows")
    turns: Mapped[list[Turn]] = relationship(
        back_populates="round",
        order_by="Turn.index",
        cascade="all, delete-orphan",
        passive_deletes=True,
    )


class Turn(Base):
    __tablename__ = "turns"
    __table_args__ = (
        UniqueConstraint("round_id", "index"),
        # At most one open turn per playing participant: found at once after a restart.
        Index(
            "ix_turns_open",
            "round_id",
            sqlite_where=text("resolved_at IS NULL"),
            postgresql_where=text("resolved_at IS NULL"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    round_id: Mapped[int] = mapped_column(ForeignKey("rounds.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)  # 1..5
    opened_at: Mapped[datetime]
    deadline: Mapped[datetime]
    participant_x_before: Mapped[int] = mapped_column(Integer)
    participant_y_before: Mapped[int] = mapped_column(Integer)
    opponent_x_before: Mapped[int] = mapped_column(Integer)
    opponent_y_before: Mapped[int] = mapped_column(Integer)
    # Filled when the turn resolves:
    resolved_at: Mapped[datetime | None]
    participant_action: Mapped[str | None] = mapped_column(String(8))
    opponent_action: Mapped[str | None] = mapped_column(String(8))
    participant_x_after: Mapped[int | None] = mapped_column(Integer)
    participant_y_after: Mapped[int | None] = mapped_column(Integer)
    opponent_x_after: Mapped[int | None] = mapped_column(Integer)
    opponent_y_after: Mapped[int | None] = mapped_column(Integer)
    timed_out: Mapped[bool | None] = mapped_column(Boolean)
    action_received_at: Mapped[datetime | None]
    client_reaction_ms: Mapped[float | None] = mapped_column(Float)
    opponent_p_left: Mapped[float | None] = mapped_column(Float)
    opponent_p_straight: Mapped[float | None] = mapped_column(Float)
    opponent_p_right: Mapped[float | None] = mapped_column(Float)
    opponent_te: Mapped[float | None] = mapped_column(Float)
    #: The turn was open when the server stopped, and opened again in full when it came back.
    reopened_after_restart: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=false()
    )
    #: A human partner's reaction time and whether their move timed out (their own row has
    #: them as ``client_reaction_ms`` and ``timed_out``).
    partner_reaction_ms: Mapped[float | None] = mapped_column(Float)
    partner_timed_out: Mapped[bool | None] = mapped_column(Boolean)

    round: Mapped[Round] = relationship(back_populates="turns")


class Pair(Base):
    """Two participants' human blocks played together (SPEC §7): ``first`` arrived first in
    the lobby. The objectives and starts of the pair's rounds come from ``seed``, drawn for
    the first seat; the second seat's rows hold them from its own side."""

    __tablename__ = "pairs"

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    seed: Mapped[int] = mapped_column(Integer)
    made_at: Mapped[datetime]
    #: The two seats (each one's block has ``pair_id``); None once that one was erased.
    first_id: Mapped[int | None] = mapped_column(ForeignKey("participants.id", ondelete="SET NULL"))
    second_id: Mapped[int | None] = mapped_column(
        ForeignKey("participants.id", ondelete="SET NULL")
    )
    #: When the pair ended (both finished the block, or one left and the agent took the seat).
    ended_at: Mapped[datetime | None]
    #: ``finished``, ``left`` (a partner idle for the idle rule) or ``erased`` (withdrawn).
    end_reason: Mapped[str | None] = mapped_column(String(16))


class LobbyEntry(Base):
    """A participant's wait at a human block's start: ``outcome`` ``paired``, ``left`` (their
    explicit leave, or no longer at that block), ``idle`` (no request for the lobby's idle
    time: closed by the next arrival), ``fallback`` or ``skip`` (nobody came within
    ``human.max_wait_seconds``); None while waiting."""

    __tablename__ = "lobby_entries"
    __table_args__ = (
        # The open entries of a study: the lobby, found at once however long the study ran.
        Index(
            "ix_lobby_waiting",
            "study_id",
            "entered_at",
            sqlite_where=text("outcome IS NULL"),
            postgresql_where=text("outcome IS NULL"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    participant_id: Mapped[int] = mapped_column(
        ForeignKey("participants.id", ondelete="CASCADE"), index=True
    )
    block_id: Mapped[int] = mapped_column(ForeignKey("blocks.id", ondelete="CASCADE"))
    entered_at: Mapped[datetime]
    #: The participant's last request while waiting (their ``last_seen_at`` is coarser).
    seen_at: Mapped[datetime]
    left_at: Mapped[datetime | None]
    outcome: Mapped[str | None] = mapped_column(String(16))
    pair_id: Mapped[int | None] = mapped_column(ForeignKey("pairs.id", ondelete="SET NULL"))


class OpponentSwitch(Base):
    """An adaptive block's decision after its warm-up (issue 32): the posterior over the
    participant's type from the warm-up rounds, the type the protocol's rule maps the closest
    to, and the opponent before and after (the same when the rule keeps it: ``switched``
    false). At most one per block; the block's ``artefact_sha256`` is the opponent played now."""

    __tablename__ = "opponent_switches"

    id: Mapped[int] = mapped_column(primary_key=True)
    block_id: Mapped[int] = mapped_column(ForeignKey("blocks.id", ondelete="CASCADE"), unique=True)
    #: The first round played against ``to_sha256`` (the warm-up's rounds are those before it).
    round_index: Mapped[int] = mapped_column(Integer)
    warmup_rounds: Mapped[int] = mapped_column(Integer)
    closest: Mapped[str | None] = mapped_column(String(16))  # null: no hypotheses
    #: {type: posterior probability} from the warm-up's rounds.
    posterior: Mapped[dict | None]
    from_opponent: Mapped[str] = mapped_column(String(16))
    from_sha256: Mapped[str] = mapped_column(String(64))
    to_opponent: Mapped[str] = mapped_column(String(16))
    to_sha256: Mapped[str] = mapped_column(String(64))
    switched: Mapped[bool] = mapped_column(Boolean)
    decided_at: Mapped[datetime]


class SurveyResponse(Base):
    __tablename__ = "survey_responses"
    __table_args__ = (UniqueConstraint("block_id", "item"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id", ondelete="CASCADE"))
    block_id: Mapped[int] = mapped_column(ForeignKey("blocks.id", ondelete="CASCADE"))
    item: Mapped[str] = mapped_column(String(40))
    response: Mapped[int] = mapped_column(Integer)
    submitted_at: Mapped[datetime]


class Withdrawal(Base):
    """The log of deletions: which participant's data went, when and why; nothing else of them."""

    __tablename__ = "withdrawals"

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    participant_public_id: Mapped[str] = mapped_column(String(16))
    withdrawn_at: Mapped[datetime]
    reason: Mapped[str] = mapped_column(String(300))
    rows_deleted: Mapped[dict]
    #: A keyed hash of the person's recruitment id: the same person is not enrolled again.
    recruitment_sha256: Mapped[str | None] = mapped_column(String(64))
    #: How far the participant had come (the monitor's funnel step; null: withdrawn before it
    #: was kept).
    step: Mapped[str | None] = mapped_column(String(16))


class EnrolmentRefusal(Base):
    """An enrolment refused for who it claimed to be, for the experimenter's monitor: a known
    recruitment id without the session or request id its first enrolment sent, the id of a
    finished or withdrawn person, or a link without the id the study requires."""

    __tablename__ = "enrolment_refusals"

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    at: Mapped[datetime]
    #: unproven_resume, finished, withdrawn, missing_id
    reason: Mapped[str] = mapped_column(String(16))
    #: The participant the id names (not for withdrawn people, whose rows are gone).
    participant_public_id: Mapped[str | None] = mapped_column(String(16))


class EnrolmentLimit(Base):
    """Enrolments per client address (a keyed hash of it) in the current window, per study."""

    __tablename__ = "enrolment_limits"

    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), primary_key=True)
    address_sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    window_start: Mapped[datetime]
    count: Mapped[int] = mapped_column(Integer)


class ServerHeartbeat(Base):
    """When a server last said it was up (one row): turns open then were cut off by a stop."""

    __tablename__ = "server_heartbeat"

    id: Mapped[int] = mapped_column(primary_key=True)
    alive_at: Mapped[datetime]
    #: The start (of ``corridor serve``) whose first worker reopened the interrupted turns.
    start_id: Mapped[str | None] = mapped_column(String(32))


# The robot sessions' tables (server/robot/models.py) share this metadata: the migrations and
# the schema check see them whenever the models are imported.
from server.robot import models as _robot_models  # noqa: E402, F401
