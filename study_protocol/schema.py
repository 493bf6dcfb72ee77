"""The protocol file's schema: every number and text a study needs, with SPEC §3's defaults.

A protocol is JSON. Anything left out takes the default below, so ``{"name": "pilot"}`` is a
complete study of three blocks of 100 rounds against the shipped opponents.
"""

from __future__ import annotations

from functools import cached_property
from typing import Annotated, Literal
from urllib.parse import quote

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    HttpUrl,
    TypeAdapter,
    ValidationInfo,
    field_validator,
    model_validator,
)

from analysis.formula import DEFAULT_FORMULA, FormulaError, parse  # pure Python, no pandas
from study_protocol import texts as placeholders

OpponentType = Literal["non_te", "pos_te", "neg_te"]
#: The languages the participant's page has its own words in (static/js/i18n/<language>.js).
LANGUAGES: tuple[str, ...] = ("en", "de")
Language = Literal["en", "de"]
OPPONENT_TYPES: tuple[str, ...] = ("non_te", "pos_te", "neg_te")
#: Another participant across the corridor (SPEC §7): a block type beside the agent types.
HUMAN = "human"
#: A block whose opponent adapts to the participant's inferred type (the ``adaptive`` section).
ADAPTIVE = "adaptive"
BlockType = Literal["non_te", "pos_te", "neg_te", "human", "adaptive"]
#: The types a block may name: the agents, ``human`` (which may come more than once: a study
#: of human blocks only has its participants paired anew in each) and ``adaptive``.
BLOCK_TYPES: tuple[str, ...] = (*OPPONENT_TYPES, HUMAN, ADAPTIVE)
#: The most blocks a study may have.
MAX_BLOCKS = 6
#: The most rounds a block may have (practice has fewer); the server bounds round numbers by it.
MAX_ROUNDS = 1000
#: The longest answer option a participant can send (a gender option, say): the protocol and
#: the participant's API take the same limit, so no option offered can be refused.
MAX_OPTION_LENGTH = 64
#: The survey items analysis reads (SPEC §3); a protocol may reword them but keeps these keys.
SURVEY_ITEMS: tuple[str, ...] = (
    "intent_clarity",
    "predictability",
    "strategy_understanding",
    "enjoyment",
    "humanness",
)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Timing(_Strict):
    turn_seconds: Annotated[float, Field(gt=0, le=60)] = 5.0
    #: Allowance for network delay: a move that arrives this late is still in time.
    grace_seconds: Annotated[float, Field(ge=0, le=2)] = 0.3
    #: How long a round's outcome stays on screen before the next round's first turn opens.
    outcome_seconds: Annotated[float, Field(ge=0, le=30)] = 2.0
    #: Consecutive rounds with every turn timed out after which play pauses (and they are flagged).
    idle_rounds_before_pause: Annotated[int, Field(ge=1, le=100)] = 3


class Blocks(_Strict):
    rounds: Annotated[int, Field(ge=1, le=MAX_ROUNDS)] = 100
    #: The opponent types, one block each; their order is counterbalanced over all permutations.
    #: ``human``: another participant, paired in a lobby at the block's start (``human``).
    #: ``adaptive``: a block whose opponent follows the ``adaptive`` section (exploratory).
    opponents: tuple[BlockType, ...] = OPPONENT_TYPES
    #: Every this many consecutive rounds hold each (participant, opponent) objective pair once.
    objective_group: Literal[4] = 4

    @field_validator("opponents")
    @classmethod
    def _distinct(cls, value):
        agents = [t for t in value if t != HUMAN]  # adaptive too: at most once
        if len(set(agents)) != len(agents) or not value:
            raise ValueError(
                "each agent type may appear once (human as often as wanted), and at least one "
                "block is needed"
            )
        if len(value) > MAX_BLOCKS:
            raise ValueError(f"at most {MAX_BLOCKS} blocks")
        return value


class Practice(_Strict):
    """Practice rounds against a uniformly random opponent; recorded but not analysed."""

    rounds: Annotated[int, Field(ge=0, le=50)] = 4


class OpponentSpec(_Strict):
    #: ``"shipped"``: every shipped study opponent of this type from the agents' manifest.
    #: Otherwise a list of sha256 hashes (looked up in the manifest) or artefact file paths
    #: (relative to the protocol file). Each participant gets one, balanced across participants.
    artefacts: Literal["shipped"] | tuple[str, ...] = "shipped"

    @field_validator("artefacts")
    @classmethod
    def _not_empty(cls, value):
        if value != "shipped" and not value:
            raise ValueError("give at least one artefact, or 'shipped'")
        return value


class HumanPartner(_Strict):
    """A ``human`` block's lobby: participants reaching it are paired by arrival (within the
    study), never two on one recruitment id or one address; what happens when nobody comes."""

    #: The longest a participant waits in the lobby for another one.
    max_wait_seconds: Annotated[float, Field(gt=0, le=1800)] = 120.0
    #: After ``max_wait_seconds``, or when the partner drops out mid-block (the idle rule): an
    #: agent of this type takes the seat (its rounds flagged ``agent_fallback``), or ``skip``:
    #: the participant skips the block (mid-block: the block ends there).
    fallback: Literal["non_te", "pos_te", "neg_te", "skip"] = "non_te"
    #: Whether the participants are told that the partner is a person (the page says
    #: "waiting for another participant" and names the partner's kind); if not, the lobby
    #: says only that the opponent is getting ready.
    told: bool = True
    #: A waiting participant with no request for this long has left the lobby (the page holds
    #: a lobby request open, the server looking every second); their seat is free.
    lobby_idle_seconds: Annotated[float, Field(ge=2, le=300)] = 10.0


class AdaptiveRule(_Strict):
    """The opponent an adaptive block plays after its warm-up, by the participant's closest
    type (docs/types.md): by default Pos-TE (legible) for everybody but a Neg-TE player."""

    non_te: OpponentType = "pos_te"
    pos_te: OpponentType = "pos_te"
    neg_te: OpponentType = "neg_te"
    random: OpponentType = "pos_te"


class Adaptive(_Strict):
    """The ``adaptive`` block (exploratory, off unless ``blocks.opponents`` holds it): it starts
    against ``start``; when round ``warmup_rounds`` ends, the posterior over the participant's
    type from those rounds (the inference of ``corridor analyze types``) picks the opponent of
    the rest of the block by ``rule``: at most one switch, logged with its posterior. Needs
    shipped opponents (their P1 agents of each type are the hypotheses)."""

    warmup_rounds: Annotated[int, Field(ge=1, le=MAX_ROUNDS)] = 10
    start: OpponentType = "non_te"
    rule: AdaptiveRule = AdaptiveRule()

    def targets(self) -> set[str]:
        """Every opponent type the block may play."""
        return {self.start, *self.rule.model_dump().values()}


class SurveyItem(_Strict):
    key: Annotated[str, Field(pattern=r"^[a-z_]{1,40}$")]
    text: Annotated[str, Field(min_length=1, max_length=400)]


class Survey(_Strict):
    scale_min_label: str = "Strongly disagree"
    scale_max_label: str = "Strongly agree"
    items: tuple[SurveyItem, ...] = (
        SurveyItem(
            key="intent_clarity",
            text="It was clear to me whether this opponent was trying to meet me or to pass me.",
        ),
        SurveyItem(
            key="predictability", text="I could usually anticipate this opponent's next move."
        ),
        SurveyItem(key="strategy_understanding", text="I understood this opponent's strategy."),
        SurveyItem(key="enjoyment", text="I enjoyed playing against this opponent."),
        SurveyItem(key="humanness", text="This opponent behaved like a human player."),
    )

    @field_validator("items")
    @classmethod
    def _unique_keys(cls, value):
        keys = [i.key for i in value]
        if len(set(keys)) != len(keys) or not keys:
            raise ValueError("survey item keys must be unique, and at least one item is needed")
        return value


class Demographics(_Strict):
    min_age: Annotated[int, Field(ge=0, le=120)] = 18
    max_age: Annotated[int, Field(ge=0, le=120)] = 99
    genders: tuple[Annotated[str, Field(min_length=1, max_length=MAX_OPTION_LENGTH)], ...] = (
        "Female",
        "Male",
        "Non-binary",
        "Prefer to self-describe",
        "Prefer not to say",
    )


class Texts(_Strict):
    """What the participant reads. Paragraphs are separated by blank lines; no HTML.

    ``{turn_seconds}`` and the other names of :data:`study_protocol.texts.PLACEHOLDERS` stand
    for the settings; the participant reads them filled in (:attr:`Protocol.shown_texts`).
    """

    title: str = "The corridor game"
    consent: str = (
        "You are invited to take part in a research study about how people coordinate with "
        "others in a simple game. You will play {total_rounds} short rounds of a grid game "
        "against {opponents} opponents ({rounds_per_block} against each), with {turn_seconds} "
        "seconds for each step, and answer a few questions after each opponent. It takes about "
        "{minutes} minutes.\n\n"
        "Taking part is voluntary. You may stop at any time by closing this page; you may ask "
        "for your data to be withdrawn later. We record your moves, their timing, your answers, "
        "your age and gender, and the participant id of the platform that sent you. Your data "
        "are stored without your name and used only for research.\n\n"
        'By choosing "I agree" you confirm that you are at least {min_age} years old, have read '
        "this information, and agree to take part."
    )
    instructions: str = (
        "You are the blue tile (▲) at the bottom of an 11 x 5 corridor; your opponent is the "
        "purple tile (▼) at the top. In each round you both take five steps toward the marked "
        "middle row, at the same time. In each step you choose left (←), straight (↑) or right "
        "(→); you always move one row forward.\n\n"
        "Each round you get an objective: MEET (end in the same column as your opponent) or "
        "PASS (end in a different column). Your opponent has its own objective, which you do not "
        "see. You score a point when the round ends as your objective says.\n\n"
        "You have {turn_seconds} seconds for each step. If you do not choose in time you move "
        "straight.\n\n"
        "You will play against {opponents} opponents, one after another. One of them may be a "
        "real human player taking part at the same time.\n\n"
        "First, a few practice rounds that do not count."
    )
    practice_done: str = (
        "That was the practice. Now the study begins: you will play {opponents} opponents, one "
        "after another, and answer a few questions about each."
    )
    block_start: str = "A new opponent is waiting. Press Start when you are ready."
    idle_prompt: str = (
        "The game is paused because there was no input for a while. Are you still there?"
    )
    debrief: str = (
        "Thank you for taking part.\n\n"
        "We told you that one of your opponents might be a human player. That was not true: all "
        "your opponents were computer agents trained in different ways — one to make its "
        "intentions easy to read, one to hide them, and one with no such training. We did not "
        "tell you this before, because knowing it could have changed how you played and judged "
        "them.\n\n"
        "If you would rather your data were not used now that you know this, contact the "
        "researchers and quote your participant code; your data will be deleted."
    )
    opponent_success: str = "😊 That went the way I wanted."
    opponent_failure: str = "😞 That is not what I wanted."

    @field_validator("*")
    @classmethod
    def _known_placeholders(cls, value: str) -> str:
        unknown = placeholders.unknown_placeholders(value)
        if unknown:
            known = ", ".join(f"{{{name}}}" for name in placeholders.PLACEHOLDERS)
            raise ValueError(f"{{{unknown[0]}}} is no placeholder (the placeholders: {known})")
        return value


#: Where the redirect puts the completion code (Prolific reads it from ``cc``).
CODE_PLACEHOLDER = "{code}"
_HTTP_URL = TypeAdapter(HttpUrl)


class Completion(_Strict):
    """What a participant gets at the end: a code to copy, a redirect, or both.

    The defaults are Prolific's: paste the study's completion code from Prolific here, and the
    redirect hands it back to Prolific. ``{code}`` in the redirect stands for the code.
    """

    code: Annotated[str, Field(pattern=r"^\S{1,64}$")] | None = "CORRIDOR"
    redirect_url: Annotated[str | None, Field(max_length=2000, validate_default=True)] = (
        "https://app.prolific.com/submissions/complete?cc={code}"
    )

    @field_validator("redirect_url")
    @classmethod
    def _a_web_address(cls, value, info: ValidationInfo):
        if value is None:
            return value
        if CODE_PLACEHOLDER in value and info.data.get("code") is None:
            raise ValueError("it holds {code}, but there is no completion code")
        try:
            _HTTP_URL.validate_python(value.replace(CODE_PLACEHOLDER, "CODE"))
        except ValueError:
            raise ValueError("give a web address (http:// or https://)") from None
        return value

    def redirect(self) -> str | None:
        """The address the participant's last page goes to, with the code put in."""
        if self.redirect_url is None:
            return None
        return self.redirect_url.replace(CODE_PLACEHOLDER, quote(self.code or "", safe=""))


class Participation(_Strict):
    """Who takes part once, and when a participant who stopped coming counts as gone."""

    #: The link's parameter carrying the recruitment platform's id of the person (Prolific:
    #: ``PROLIFIC_PID``): the same id in one study is the same participant, who resumes where
    #: they were. ``null`` for a study with no such id (a lab study).
    id_parameter: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,40}$")] | None = "PROLIFIC_PID"
    #: Refuse a link that lacks the id (somebody who did not come through the platform). A lab
    #: study whose links carry no id sets ``id_parameter`` to ``null`` instead.
    id_required: bool = True
    #: The link's parameter that the platform makes anew for each attempt (Prolific:
    #: ``SESSION_ID``). A second enrolment with a known recruitment id resumes that participant
    #: only when it carries the same value (or the same browser's request id): the id alone,
    #: which others may know, hands over nobody. ``null``: only the request id resumes.
    session_parameter: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,40}$")] | None = (
        "SESSION_ID"
    )
    #: A participant with no request for this long before finishing is abandoned: flagged, and
    #: their block order and artefacts go back to the pool for the next arrival.
    abandon_after_minutes: Annotated[float, Field(gt=0, le=24 * 60)] = 15.0
    #: The study closes itself (no new enrolments) once this many participants have finished;
    #: ``null``: no target, the experimenter closes it.
    target_finished: Annotated[int, Field(ge=1, le=100_000)] | None = None
    #: The bonus per point a finisher scored (in the platform's currency, e.g. 0.01 for a
    #: penny a point), for the console's bonus file; ``null``: no bonus.
    bonus_per_point: Annotated[float, Field(gt=0, le=100)] | None = None


class Analysis(_Strict):
    """How the study's report analyses it."""

    #: The GLMM of the report, in lme4's syntax over the round export's columns (the paper's
    #: model by default; `corridor analyze glmm --formula` takes the same).
    formula: Annotated[str, Field(min_length=1, max_length=500)] = DEFAULT_FORMULA

    @field_validator("formula")
    @classmethod
    def _readable(cls, value):
        try:
            parse(value)
        except FormulaError as error:
            raise ValueError(str(error)) from None
        return value


Kind = Literal["web", "in_person_robot"]
#: What a robot study takes when its protocol leaves these out (the paper's in-person study:
#: Pos-TE and Neg-TE, 80 trials each, no practice, a lab with no recruitment platform).
ROBOT_DEFAULTS = {
    "blocks": {"rounds": 80, "opponents": ["pos_te", "neg_te"]},
    "practice": {"rounds": 0},
    "participation": {"id_parameter": None, "id_required": False, "session_parameter": None},
    "completion": {"code": None, "redirect_url": None},
}


class Region(_Strict):
    """The walking region and how its metres map to the 11 x 5 grid.

    Positions reach the server in ``frame`` (the tracker's and the robot's map frame). The
    region's origin is the corner of the robot's start line on column 0's side, in that frame;
    ``heading_deg`` is the direction, in that frame, of the region's long axis from the robot's
    start line toward the participant's; the lateral axis (column 0 to column 4) is that
    direction turned 90 degrees clockwise. Default: the region's own frame (x lateral, y long).
    """

    width_m: Annotated[float, Field(gt=0.5, le=20)] = 2.5
    length_m: Annotated[float, Field(gt=1, le=50)] = 6.5
    frame: Annotated[str, Field(pattern=r"^[A-Za-z0-9_/.-]{1,64}$")] = "corridor"
    origin_m: tuple[float, float] = (0.0, 0.0)
    heading_deg: Annotated[float, Field(ge=-360, le=360)] = 90.0
    #: The grid is the game's: 11 rows along the region, 5 columns across it.
    rows: Literal[11] = 11
    columns: Literal[5] = 5
    #: How far outside the region a tracked position may be and still count (tracker noise).
    tolerance_m: Annotated[float, Field(ge=0, le=2)] = 0.3


class MeetRule(_Strict):
    """How a trial's outcome is judged from the track when the robot reaches the finish line
    (the middle row): the same column, or a lateral distance at most ``lateral_threshold_m``."""

    rule: Literal["same_column", "lateral_distance"] = "same_column"
    lateral_threshold_m: Annotated[float, Field(gt=0, le=5)] = 0.5


class Robot(_Strict):
    """An in-person session's settings (``kind: in_person_robot``; SPEC §6)."""

    region: Region = Region()
    #: The participant's start positions 0..4 are the columns of their start line.
    start_positions: tuple[Annotated[int, Field(ge=0, le=4)], ...] = (0, 1, 2, 3, 4)
    #: The robot's start column: drawn for each trial (``random``) or always this one.
    robot_start: Literal["random"] | Annotated[int, Field(ge=0, le=4)] = "random"
    meet: MeetRule = MeetRule()
    #: The robot's planned walking pace (the simulated lab walks at it; the participant is asked
    #: to keep to it).
    pace_mps: Annotated[float, Field(gt=0, le=2)] = 0.5
    #: The position stream's expected rate (10-20 Hz).
    stream_hz: Annotated[float, Field(ge=1, le=50)] = 10.0
    #: A position whose timestamp is this much older than the newest seen is refused as late.
    late_after_seconds: Annotated[float, Field(gt=0, le=10)] = 0.5
    #: A tracker gap (the participant not seen) longer than this marks the trial.
    max_gap_seconds: Annotated[float, Field(gt=0, le=30)] = 1.0
    #: A started trial with no message from the robot for this long is interrupted.
    link_timeout_seconds: Annotated[float, Field(gt=0, le=120)] = 5.0
    #: The survey after each block (policy); the items are the protocol's ``survey``.
    survey_after_each_block: bool = True
    #: The rest between blocks before the next policy's first trial (fatigue: the paper's 160
    #: trials took about 90 minutes).
    pause_between_blocks_minutes: Annotated[float, Field(ge=0, le=60)] = 5.0

    @field_validator("start_positions")
    @classmethod
    def _distinct_starts(cls, value):
        if not value or len(set(value)) != len(value):
            raise ValueError("give distinct start positions (columns 0..4), at least one")
        return value


class Protocol(_Strict):
    format: Literal[1] = 1
    #: ``web``: participants play online; ``in_person_robot``: a participant walks the region
    #: against a robot (the ``robot`` section), the experimenter runs the trials on a tablet.
    kind: Kind = "web"
    #: Shown to the experimenter and stored as a column: one line, no control characters.
    name: Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[^\x00-\x1f]+$")]
    #: The language of the page's own words (buttons, headings, the timer, what a screen reader
    #: hears) and of <html lang>; the texts below are written in it by the experimenter.
    language: Language = "en"
    blocks: Blocks = Blocks()
    practice: Practice = Practice()
    timing: Timing = Timing()
    opponents: dict[OpponentType, OpponentSpec] = {t: OpponentSpec() for t in OPPONENT_TYPES}
    human: HumanPartner = HumanPartner()
    adaptive: Adaptive = Adaptive()
    survey: Survey = Survey()
    demographics: Demographics = Demographics()
    texts: Texts = Texts()
    completion: Completion = Completion()
    participation: Participation = Participation()
    analysis: Analysis = Analysis()
    robot: Robot = Robot()

    @model_validator(mode="before")
    @classmethod
    def _robot_defaults(cls, data):
        """A robot study's defaults differ where the paper's in-person study did."""
        if isinstance(data, dict) and data.get("kind") == "in_person_robot":
            data = dict(data)
            for section, defaults in ROBOT_DEFAULTS.items():
                given = data.get(section)
                if given is None or isinstance(given, dict):
                    data[section] = {**defaults, **(given or {})}
        return data

    @property
    def is_robot(self) -> bool:
        return self.kind == "in_person_robot"

    @field_validator("language", mode="before")
    @classmethod
    def _a_shipped_language(cls, value):
        if value not in LANGUAGES:
            raise ValueError(
                f"language {value!r} is not shipped: the page has its words in"
                f" {', '.join(repr(x) for x in LANGUAGES)}"
            )
        return value

    @property
    def has_human_block(self) -> bool:
        return HUMAN in self.blocks.opponents

    @property
    def fallback_agent(self) -> str | None:
        """The agent type that takes a human block's seat when nobody does (None: ``skip``)."""
        fallback = self.human.fallback
        return None if fallback == "skip" else fallback

    @property
    def agent_types(self) -> tuple[str, ...]:
        """The agent types the study serves: its agent blocks', the human blocks' fallback, and
        an adaptive block's start and rule's targets (its artefacts are theirs)."""
        kinds = [t for t in self.blocks.opponents if t not in (HUMAN, ADAPTIVE)]
        if self.has_human_block and self.fallback_agent and self.fallback_agent not in kinds:
            kinds.append(self.fallback_agent)
        if ADAPTIVE in self.blocks.opponents:
            targets = self.adaptive.targets()
            kinds += [t for t in OPPONENT_TYPES if t in targets and t not in kinds]
        return tuple(kinds)

    @model_validator(mode="after")
    def _every_block_has_an_opponent(self):
        if ADAPTIVE in self.blocks.opponents:
            lacking = sorted(t for t in self.adaptive.targets() if t not in self.opponents)
            if lacking:
                raise ValueError(f"the adaptive block may play types with no artefacts: {lacking}")
        missing = [t for t in self.agent_types if t not in self.opponents]
        if missing:
            raise ValueError(
                f"blocks (or human.fallback) use opponent types with no artefacts given: {missing}"
            )
        if self.has_human_block and self.is_robot:
            raise ValueError("an in-person robot study has no human blocks (blocks.opponents)")
        if ADAPTIVE in self.blocks.opponents:
            if self.adaptive.warmup_rounds >= self.blocks.rounds:
                raise ValueError(
                    f"adaptive.warmup_rounds ({self.adaptive.warmup_rounds}) must be fewer than "
                    f"blocks.rounds ({self.blocks.rounds}): the switch comes after the warm-up"
                )
            if self.is_robot:
                raise ValueError("an adaptive block is for web studies (not in_person_robot)")
        if self.demographics.min_age > self.demographics.max_age:
            raise ValueError("demographics.min_age is above max_age")
        return self

    @cached_property
    def shown_texts(self) -> Texts:
        """The texts as the participant reads them: placeholders filled from the settings."""
        filled = placeholders.values(self)
        return Texts.model_construct(
            **{k: placeholders.fill(v, filled) for k, v in self.texts.model_dump().items()}
        )
