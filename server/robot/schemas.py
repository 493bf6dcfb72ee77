"""Request and answer bodies of the robot's API and the trial runner's.

Numbers must be finite (NaN and infinities are refused by name); positions are metres in the
protocol's frame, which a message names (``frame``) with its unit (``unit``, metres only).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

Finite = Annotated[float, Field(allow_inf_nan=False)]
#: The robot's clock in seconds (any epoch; only its order and gaps are used).
Clock = Annotated[float, Field(allow_inf_nan=False, ge=0)]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Point(_Body):
    x: Finite
    y: Finite


class Pose(Point):
    yaw: Finite | None = None  # radians in the frame; recorded by the bridge, unused here


class Positions(_Body):
    """Where both are at the robot's time ``t``; ``human`` null: the tracker lost the
    participant (the last position is held and the hold flagged)."""

    t: Clock
    human: Point | None
    robot: Pose


class DecisionRequest(Positions):
    trial: int
    #: The robot's grid rows travelled: 0 at its start row, 4 before the finish line.
    step: Annotated[int, Field(ge=0, le=4)]
    frame: str
    unit: str = "m"


class TrackRequest(_Body):
    trial: int
    frame: str
    unit: str = "m"
    samples: Annotated[list[Positions], Field(min_length=1, max_length=600)]


class Cell(BaseModel):
    column: int
    row: int


class Probabilities(BaseModel):
    left: float
    straight: float
    right: float


class Decision(BaseModel):
    trial: int
    step: int
    action: Literal["left", "straight", "right"]
    #: The next cell's centre in the protocol's frame: the robot's planner's goal.
    waypoint: Point
    waypoint_cell: Cell
    probabilities: Probabilities
    te: float
    robot_cell: Cell
    human_cell: Cell  # as tracked
    #: The participant's row the policy was given (level with the robot).
    ideal_human_row: int
    human_held: bool
    #: A retried request: the answer stored for this (trial, step).
    repeated: bool = False


class TrackAccepted(BaseModel):
    trial: int
    accepted: int
    held: int
    longest_gap_s: float
    gap_too_long: bool


class Enrol(_Body):
    consent: bool
    age: Annotated[int, Field(ge=0, le=130)]
    gender: Annotated[str, Field(min_length=1, max_length=64)]
    #: Test data (the simulated lab): left out of counts, balance and the report unless asked.
    simulated: bool = False


class Outcome(_Body):
    outcome: Literal["meet", "pass"]
    #: Who changed it (the experimenter's name or role), kept beside the judged outcome.
    by: Annotated[str, Field(min_length=1, max_length=64)] = "experimenter"


class Interrupt(_Body):
    reason: Annotated[str, Field(min_length=1, max_length=32)] = "stopped"


class Survey(_Body):
    block: int
    responses: dict[str, Annotated[int, Field(ge=1, le=5)]]


class EndTrial(_Body):
    """The end of a trial, optionally with the final positions (else the track's newest)."""

    positions: Positions | None = None
    frame: str | None = None
    unit: str = "m"
