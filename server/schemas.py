"""API schemas, a family per entity: what the browser (or a bot) sends and gets back.

Nothing here carries the opponent's objective of a round in play, nor its action probabilities
or TE; its action appears only in resolved turns.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from study_protocol.schema import MAX_BLOCKS, MAX_OPTION_LENGTH, MAX_ROUNDS

Action = Literal["left", "straight", "right"]
Objective = Literal["pass", "meet"]
Stage = Literal["demographics", "instructions", "play", "survey", "debrief", "complete"]


def _no_nul(text: str) -> str:
    if "\x00" in text:  # PostgreSQL's text cannot hold one
        raise ValueError("must not hold a NUL character")
    return text


class Message(BaseModel):
    detail: str


# --- Study, as a participant sees it ---------------------------------------------------------


class SurveyItemPublic(BaseModel):
    key: str
    text: str


class StudyPublic(BaseModel):
    """What the consent page needs, and nothing a later page says: the other texts (the
    debrief above all, which may reveal what the study hides) reach a participant only in
    their own state, once they are at that page (``ParticipantState.page``)."""

    code: str
    title: str
    consent: str
    language: str = Field(description="the language of the page's own words (protocol)")
    preview: bool = Field(description="the experimenter's preview of a draft: nothing counts")


class DemographicsPage(BaseModel):
    kind: Literal["demographics"] = "demographics"
    genders: list[str]
    min_age: int
    max_age: int


class InstructionsPage(BaseModel):
    kind: Literal["instructions"] = "instructions"
    instructions: str
    practice_rounds: int


class SurveyPage(BaseModel):
    kind: Literal["survey"] = "survey"
    items: list[SurveyItemPublic]
    scale_min_label: str
    scale_max_label: str


class DebriefPage(BaseModel):
    kind: Literal["debrief"] = "debrief"
    debrief: str


Page = Annotated[
    DemographicsPage | InstructionsPage | SurveyPage | DebriefPage, Field(discriminator="kind")
]


# --- Participant -------------------------------------------------------------------------------


#: A URL parameter's name and value as the participant link may carry them (the page drops
#: others): a recruitment platform's ids are short words.
UrlKey = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")]
UrlValue = Annotated[str, Field(max_length=200), AfterValidator(_no_nul)]


class ParticipantCreate(BaseModel):
    consent: Literal[True] = Field(description="Only participants who agree are enrolled.")
    url_params: Annotated[dict[UrlKey, UrlValue], Field(max_length=20)] = {}
    request_id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] | None = Field(
        default=None,
        description="Made once per consent by the browser and sent again with every retry: "
        "a retried enrolment returns the participant the first one made.",
    )
    simulated: bool = Field(
        default=False,
        description="test data (corridor simulate): kept and marked, left out of the counts, "
        "balance, target and report unless asked for",
    )


class Arrival(BaseModel):
    """A link opened, before the consent page: whether it may enrol."""

    url_params: Annotated[dict[UrlKey, UrlValue], Field(max_length=20)] = {}


class Arrived(BaseModel):
    returning: bool = Field(
        description="the link's ids prove a participant who enrolled before: their token and "
        "state follow, and they carry on (a finisher sees their completion page again)"
    )
    token: str | None = None
    state: ParticipantState | None = None


class Demographics(BaseModel):
    age: Annotated[int, Field(ge=0, le=130)]
    gender: Annotated[str, Field(min_length=1, max_length=MAX_OPTION_LENGTH)]


#: Block and round numbers as far as any valid protocol goes (0 is practice; a block has
#: 1..MAX_ROUNDS rounds); larger ones are a 422, not a query that overflows the database.
StudyBlock = Annotated[int, Field(ge=1, le=MAX_BLOCKS)]
AnyBlock = Annotated[int, Field(ge=0, le=MAX_BLOCKS)]
RoundNumber = Annotated[int, Field(ge=1, le=MAX_ROUNDS)]


class SurveySubmit(BaseModel):
    block: StudyBlock = Field(
        description="Position of the block the answers are about (1, 2, ...)."
    )
    responses: dict[str, Annotated[int, Field(ge=1, le=5)]]


class Completion(BaseModel):
    code: str | None
    redirect_url: str | None = Field(description="where the last page goes, the code put in")
    preview: bool = Field(description="a preview: the last page shows the address, stays")


class Position(BaseModel):
    x: int
    y: int


class TurnPublic(BaseModel):
    index: int
    participant_action: Action
    opponent_action: Action
    participant_before: Position
    opponent_before: Position
    participant_after: Position
    opponent_after: Position
    timed_out: bool


class RoundResult(BaseModel):
    index: int
    objective: Objective
    opponent_objective: Objective
    outcome: Objective
    success: bool
    opponent_success: bool
    opponent_reaction: str
    participant_score: int
    opponent_score: int


class RoundView(BaseModel):
    index: int
    objective: Objective
    participant_path: list[Position]
    opponent_path: list[Position]


class LobbyView(BaseModel):
    """A human block's lobby, while the participant waits for another one (SPEC §7)."""

    waited_seconds: float = Field(description="how long the participant has waited")
    max_wait_seconds: float = Field(
        description="after this long the fallback agent takes the seat, or the block is skipped"
    )
    told: bool = Field(
        description="whether the participant is told the partner is a person (the page says "
        "'waiting for another participant'; else only that the opponent is getting ready)"
    )


class GameView(BaseModel):
    status: Literal["ready", "lobby", "turn", "outcome", "paused"] = Field(
        description="ready: block not started; lobby: waiting for another participant (a "
        "human block; hold `GET /api/game/lobby?wait=20` open, or poll the state every few "
        "seconds, `POST /api/game/leave` to leave); "
        "turn: a turn is open; outcome: a round just ended and the next opens in `opens_in` "
        "s; paused: waiting for the participant."
    )
    block: int
    practice: bool
    rounds: int
    participant_score: int
    opponent_score: int
    turn_seconds: float
    grace_seconds: float = Field(
        description="how long after `seconds_left` runs out a move is still accepted "
        "(the protocol's timing.grace_seconds): the turn is decided then"
    )
    round: RoundView | None
    turn: int | None
    seconds_left: float | None
    opens_in: float | None
    last_turn: TurnPublic | None
    last_round: RoundResult | None
    prompt: str | None = Field(
        default=None,
        description="ready: the text before the block starts; paused: the question whether "
        "the participant is still there",
    )
    lobby: LobbyView | None = Field(default=None, description="status lobby: the wait")
    partner: Literal["human", "agent"] | None = Field(
        default=None,
        description="a human block's, if the protocol tells participants (human.told): who "
        "sits across now (`agent` once the fallback agent took the seat)",
    )
    awaiting_partner: bool = Field(
        default=False,
        description="the participant's move for this turn is in, the human partner's is "
        "not: the turn resolves when it comes, or at the deadline (poll the state)",
    )


class ParticipantState(BaseModel):
    participant_id: str
    stage: Stage
    block: int = Field(description="Current block position: 0 practice, 1..3 the study blocks.")
    blocks: int
    game: GameView | None
    completion: Completion | None
    page: Page | None = Field(
        default=None,
        description="the texts of the participant's current page, and of no later one (none "
        "while playing: the game's own prompt is in `game`)",
    )


class ParticipantEnrolled(BaseModel):
    token: str = Field(description="Send as `Authorization: Bearer <token>` from now on.")
    state: ParticipantState


class MoveCreate(BaseModel):
    block: AnyBlock
    round: RoundNumber
    turn: Annotated[int, Field(ge=1, le=5)]
    action: Action
    client_reaction_ms: Annotated[float, Field(ge=0, le=600_000)] | None = None


class MoveResult(BaseModel):
    turn: TurnPublic | None = Field(
        description="the turn resolved; null while a human partner's move is still to come"
    )
    round_result: RoundResult | None
    state: ParticipantState


# --- Experimenter -----------------------------------------------------------------------------


class StudyCreate(BaseModel):
    protocol: dict = Field(description="Protocol content, as in a protocol file.")


class ProtocolProblem(BaseModel):
    field: str = Field(description="dotted path, e.g. blocks.rounds; empty: the whole protocol")
    message: str


class ProtocolCheck(BaseModel):
    problems: list[ProtocolProblem]
    protocol: dict | None = Field(
        default=None, description="the valid protocol with every default filled in"
    )
    sha256: str | None = None
    warnings: list[ProtocolProblem] = Field(
        default=[], description="numbers in the texts that the settings contradict"
    )
    minutes: float | None = Field(default=None, description="a participant's expected time")
    at_most_minutes: float | None = Field(
        default=None, description="the time if every step runs to its timer"
    )


class ShippedOpponent(BaseModel):
    agent_type: str
    seed: int
    sha256: str
    phi: float
    history: int
    episodes: int
    success_collaboration: float = Field(description="SRCL of its training pair (ε = 0)")
    success_competition: float = Field(description="its SRCP in the competition rounds (ε = 0)")


class StudyAdmin(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    code: str
    name: str
    protocol_sha256: str
    artefacts: dict[str, list[dict[str, str]]]
    created_at: datetime
    participant_link: str
    participants: int = Field(description="participants, simulated ones left out")
    status: Literal["open", "paused", "closed"]
    target_finished: int | None


class StudyStatus(BaseModel):
    status: Literal["open", "paused", "closed"] | None = Field(
        default=None,
        description="paused: no new enrolments for now; closed: none any more (final, unless "
        "the study closed itself at its target and the target is raised). Participants already "
        "enrolled play on in both.",
    )
    target_finished: int | None = Field(
        default=None,
        ge=1,
        le=100_000,
        description="a new target of finished participants, above those finished now",
    )


class BlockProgress(BaseModel):
    position: int
    opponent: str
    artefact_sha256: str
    rounds_played: int
    rounds: int
    success_rate: float | None
    timed_out_turns: int
    inactive_rounds: int


class ParticipantProgress(BaseModel):
    participant_id: str
    recruitment_id: str | None = Field(description="the recruitment platform's id of the person")
    simulated: bool = Field(description="test data (corridor simulate, the console's test)")
    platform_status: str | None = Field(
        description="the platform's status of the submission, as imported (RETURNED, ...)"
    )
    arrival_index: int
    stage: str
    status: Literal["active", "finished", "abandoned"] = Field(
        description="abandoned: no request for the protocol's abandonment time, not finished"
    )
    current_block: int
    paused: bool
    block_order: list[str]
    consent_at: datetime
    completed_at: datetime | None
    last_activity: datetime | None
    blocks: list[BlockProgress]


class Balance(BaseModel):
    """Counterbalancing over the participants who finished."""

    block_orders: dict[str, int] = Field(description="finished participants per block order")
    artefacts: dict[str, dict[str, int]] = Field(
        description="per opponent type, finished participants per artefact (sha256); a human "
        "block's: its fallback agent's (none with skip)"
    )
    partners: dict[str, int] = Field(
        default_factory=dict,
        description="finished participants' human blocks by who sat across at their end: "
        "human, agent_fallback (nobody came, or the pair ended mid-block), ended_early (the "
        "pair ended mid-block with skip), skipped (nobody came, skip); empty without them",
    )


class FunnelStep(BaseModel):
    step: str = Field(description="enrolled, practice, block1..blockN, finished")
    reached: int = Field(description="participants who came this far (the withdrawn too)")
    active: int = Field(description="here now, still going")
    abandoned: int = Field(description="stopped here: no request for the abandonment time")
    withdrawn: int = Field(description="withdrawn while here")
    finished: int = Field(description="finished (the last step only)")
    skipped: int = Field(
        0,
        description="of those who reached it, how many skipped its block: a human block nobody "
        "came to, with fallback skip (no rounds)",
    )


REFUSAL_REASONS = ("unproven_resume", "finished", "withdrawn", "missing_id")


class Refusal(BaseModel):
    at: datetime
    reason: Literal["unproven_resume", "finished", "withdrawn", "missing_id"] = Field(
        description="unproven_resume: a known recruitment id without the session or request id "
        "of its first enrolment; finished, withdrawn: the id of a person who finished or was "
        "withdrawn; missing_id: a link without the id the study requires"
    )
    participant_id: str | None = Field(description="the participant the id names, if any")


class Refusals(BaseModel):
    """Enrolments refused for who they claimed to be (not for the study being paused or
    closed): a count per reason, and the latest first."""

    counts: dict[str, int]
    latest: list[Refusal]


# --- the monitor of a robot study (issue 28; server/robot/monitor.py) -------------------------


class RobotBlockProgress(BaseModel):
    position: int
    policy: str = Field(description="the block's opponent type (its policy)")
    trials: int = Field(description="trials in the block")
    ended: int = Field(description="trials ended (they count)")
    interrupted: int = Field(description="attempts interrupted (they count for nothing)")


class RobotTrialNow(BaseModel):
    id: int
    index: int = Field(description="the trial's number in its block")
    attempt: int = Field(description="2.. for a repeat of an interrupted attempt")
    status: Literal["ready", "running"]


class RobotSessionProgress(BaseModel):
    session: int
    participant_id: str
    simulated: bool
    stage: str = Field(description="play, survey, pause, complete")
    current_block: int
    policy: str | None = Field(description="the policy of the block running (None: finished)")
    artefact_sha256: str | None
    blocks: list[RobotBlockProgress]
    trials_ended: int
    trials_interrupted: int
    trial: RobotTrialNow | None = Field(description="the trial set up or running now")
    link: Literal["connected", "silent", "never"] = Field(
        description="the robot link: a message within the protocol's link timeout, or not"
    )
    link_seconds_since: float | None
    last_decision_at: datetime | None
    last_decision_seconds_since: float | None
    pause_until: datetime | None


class RobotMonitor(BaseModel):
    """A robot study's sessions live (null in a web study's monitor)."""

    link_timeout_seconds: float
    links: dict[str, int] = Field(description="unfinished sessions per link state")
    running: int = Field(description="trials running now")
    sessions: list[RobotSessionProgress]


class LobbyWaiter(BaseModel):
    participant_id: str
    block: int = Field(description="the position of the human block they wait at")
    waited_seconds: float = Field(description="since they entered the lobby")
    seen_seconds_ago: float = Field(description="since their last request while waiting")
    silent: bool = Field(
        description="no request for the protocol's lobby_idle_seconds: their seat is free to "
        "others, and the next one to arrive closes it"
    )


class LobbyPair(BaseModel):
    block: int = Field(description="the position of the human block the pair plays")
    made_at: datetime
    participant_ids: list[str | None] = Field(
        description="the first and second seat (the first arrived first); null: withdrawn"
    )
    state: Literal["playing", "finished", "left", "withdrawn"] = Field(
        description="left: the idle rule paused one side, the agent (or skip) took over; "
        "withdrawn: a seat was erased, the other played on without them"
    )


class LobbyFallbacks(BaseModel):
    agent: int = Field(description="waits that reached max_wait_seconds: the agent was seated")
    skipped: int = Field(description="waits that reached max_wait_seconds: the block skipped")
    partner_lost: int = Field(
        description="seats of pairs that ended mid-block (the idle rule paused a side, or a "
        "partner was withdrawn), handed to the fallback agent (with skip: the block ended)"
    )
    left: int = Field(description="waits ended by the participant's Leave (Start waits anew)")
    idle: int = Field(
        description="lobby time-outs: waits ended by no request for lobby_idle_seconds"
    )


class LobbyBlock(BaseModel):
    block: int = Field(description="the human block's position (pairs are made within one)")
    waiting: list[LobbyWaiter] = Field(description="who waits now, longest first")
    pairs_made: int
    pairs: list[LobbyPair]
    fallbacks: LobbyFallbacks
    waits: int = Field(description="waits that ended in a seat (paired, agent or skipped)")
    mean_wait_seconds: float | None = Field(description="of those waits")
    max_wait_seconds: float | None = Field(description="of those waits")


class Lobby(BaseModel):
    """A study's human blocks (SPEC §7), as of the monitor's request: who waits, the pairs
    made, the seats handed to the fallback agent; null for a study without human blocks."""

    max_wait_seconds: float = Field(description="the protocol's longest wait")
    lobby_idle_seconds: float
    fallback: str = Field(description="the protocol's fallback agent type, or skip")
    blocks: list[LobbyBlock]


class Monitor(BaseModel):
    study: str
    now: datetime
    status: Literal["open", "paused", "closed"]
    target_finished: int | None
    closed_at_target: bool = Field(
        description="the study closed itself at its target: a higher target may open it again"
    )
    opponents: list[str] = Field(description="the protocol's opponent types, one block each")
    funnel: list[FunnelStep]
    participants: list[ParticipantProgress]
    success_by_opponent: dict[str, float | None]
    statuses: dict[str, int] = Field(
        description="how many participants are active, finished, abandoned, withdrawn"
    )
    balance: Balance
    refusals: Refusals
    simulated: int = Field(description="simulated participants (test data), counted or not")
    robot: RobotMonitor | None = Field(None, description="a robot study's sessions (issue 28)")
    lobby: Lobby | None = Field(None, description="a study's human blocks' lobby (SPEC §7)")


class SuccessCell(BaseModel):
    opponent: str
    condition: Literal["collaboration", "competition"]
    round_index: int
    rounds: int = Field(
        description="rounds (trials) ended at this index (participants who played it)"
    )
    successes: int = Field(description="of them, rounds the participant succeeded in")


class SuccessOverRounds(BaseModel):
    """Success per opponent, condition and round index, pooled over participants (practice
    left out), as of ``as_of``; kept a few seconds by the server."""

    study: str
    as_of: datetime
    unit: Literal["round", "trial"] = Field(
        "round", description="what round_index counts: rounds, or an in-person robot study's trials"
    )
    rounds: int = Field(description="rounds (trials) per block")
    opponents: list[str]
    cells: list[SuccessCell]


class TypeSummary(BaseModel):
    rounds: int = Field(description="rounds scored (ended, with hypotheses)")
    moves: int = Field(description="moves scored (timed-out turns are not)")
    posterior: dict[str, float] | None = Field(description="over the hypotheses; null: no rounds")
    closest: str | None
    gain_per_move: float | None = Field(
        description="log-likelihood per move of the closest type minus random keys' (nats; 0: "
        "no better than random)"
    )
    pending_rounds: int = Field(
        0, description="ended rounds not scored yet (the poll's time budget ran out): next poll"
    )


class BlockTypes(TypeSummary):
    position: int
    opponent: str
    missing: str | None = Field(description="why the block has no hypotheses, if it has none")


class ParticipantTypes(TypeSummary):
    participant_id: str
    simulated: bool
    blocks: list[BlockTypes]


class StudyTypes(BaseModel):
    """The monitor's live types (``services.live_types``): which agent type each participant
    plays like, as of the rounds ended by ``as_of``."""

    study: str
    as_of: datetime
    hypotheses: list[str]
    lapse: float
    participants: list[ParticipantTypes]
    scored_rounds: int = Field(description="rounds this request scored")
    pending_rounds: int = Field(description="ended rounds left for the next request (budget)")
    seconds: float = Field(description="this request's scoring time")


class WithdrawalPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    participant_public_id: str
    withdrawn_at: datetime
    reason: str
    rows_deleted: dict[str, int]


class BonusSummary(BaseModel):
    """What the bonus file pays, shown before it is downloaded."""

    bonus_per_point: float
    participants: int = Field(description="finishers in the file (test data left out)")
    total: float = Field(description="the sum of the file's amounts")
    without_id: int = Field(description="finishers whose link carried no recruitment id")


class PlatformStatuses(BaseModel):
    csv: Annotated[str, Field(max_length=20_000_000)] = Field(
        description="the recruitment platform's export of submissions (Prolific: a participant "
        "id and a status column)"
    )


class PlatformStatusesImported(BaseModel):
    matched: int = Field(description="participants marked with their platform status")
    unmatched: int = Field(description="ids in the file that are no participant of the study")
    statuses: dict[str, int]


class SimulationRequest(BaseModel):
    participants: Annotated[int, Field(ge=1, le=20)] = 3


class SimulationStarted(BaseModel):
    participants: int
    message: str


class Withdraw(BaseModel):
    reason: Annotated[str, Field(min_length=1, max_length=300), AfterValidator(_no_nul)] = (
        "participant asked"
    )
