"""The texts' placeholders, the study's expected duration, and texts that contradict the settings.

A text may name a setting as ``{turn_seconds}``; the participant reads it filled in from the
protocol, so changing a setting never leaves a text stating the old number. What the experimenter
typed as a plain number ("5 seconds") is left alone but checked: :func:`contradictions` lists each
number a setting contradicts, for the study form to warn of (a warning, not a schema error: a text
may mention a number that is no setting).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the schema imports this module for the placeholders' names
    from study_protocol.schema import Protocol

#: ``{name}`` in a text; only lower-case names are placeholders, other braces are text.
PLACEHOLDER = re.compile(r"\{([a-z_]+)\}")
#: What each placeholder stands for (the study form lists them).
PLACEHOLDERS: dict[str, str] = {
    "rounds_per_block": "rounds against each opponent",
    "total_rounds": "rounds over all opponents (not the practice)",
    "practice_rounds": "practice rounds",
    "opponents": "number of opponents (blocks)",
    "turn_seconds": "seconds the participant has for each step",
    "minutes": "the study's expected duration in minutes (rounded to 5)",
    "min_age": "the youngest age that may take part",
}

#: A participant's usual time for one step when the timer leaves more (a guess, stated in the
#: form: no study has measured it yet; the upper bound below assumes every step runs out).
STEP_SECONDS = 1.2
#: Reading and answering one survey statement.
ITEM_SECONDS = 8.0
#: Consent, demographics, instructions and debrief together.
PAGES_SECONDS = 180.0
STEPS_PER_ROUND = 5


@dataclass(frozen=True)
class Duration:
    """The expected and the longest time a participant needs, in minutes."""

    minutes: float
    at_most_minutes: float

    @property
    def rounded(self) -> int:
        """The expected minutes as a text states them: to 5 (to 1 below 10 minutes)."""
        if self.minutes < 10:
            return max(1, math.ceil(self.minutes))
        return int(5 * round(self.minutes / 5))


def duration(protocol: Protocol) -> Duration:
    """Rounds at the usual step time (or the timer, if shorter) plus each outcome, the surveys
    and the fixed pages; the bound lets every step run to its timer and grace."""
    t = protocol.timing
    rounds = protocol.blocks.rounds * len(protocol.blocks.opponents) + protocol.practice.rounds
    surveys = len(protocol.blocks.opponents) * len(protocol.survey.items) * ITEM_SECONDS

    def total(step: float) -> float:
        per_round = STEPS_PER_ROUND * step + t.outcome_seconds
        return (rounds * per_round + surveys + PAGES_SECONDS) / 60

    longest = t.turn_seconds + t.grace_seconds
    return Duration(total(min(STEP_SECONDS, longest)), total(longest))


def _number(x: float) -> str:
    return f"{x:g}"


def values(protocol: Protocol) -> dict[str, str]:
    """Each placeholder's text for ``protocol``."""
    b = protocol.blocks
    return {
        "rounds_per_block": str(b.rounds),
        "total_rounds": str(b.rounds * len(b.opponents)),
        "practice_rounds": str(protocol.practice.rounds),
        "opponents": str(len(b.opponents)),
        "turn_seconds": _number(protocol.timing.turn_seconds),
        "minutes": str(duration(protocol).rounded),
        "min_age": str(protocol.demographics.min_age),
    }


def unknown_placeholders(text: str) -> list[str]:
    """The ``{names}`` in ``text`` that are no placeholder (a typo the schema refuses)."""
    return [m for m in PLACEHOLDER.findall(text) if m not in PLACEHOLDERS]


def fill(text: str, filled: dict[str, str]) -> str:
    return PLACEHOLDER.sub(lambda m: filled.get(m.group(1), m.group(0)), text)


# A number and the word after it, in the shipped languages (English, German).
_NUMBER = r"(\d+(?:[.,]\d+)?)"
_WORDS = {
    "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6,
    "eins": 1, "ein": 1, "einen": 1, "zwei": 2, "drei": 3, "vier": 4, "fünf": 5,
}  # fmt: skip
_SECONDS = re.compile(_NUMBER + r"[\s-]*(?:seconds?|secs?|s\b|sekunden?)", re.IGNORECASE)
_ROUNDS = re.compile(_NUMBER + r"\s+(?:[a-zäöü-]+\s+)?(?:rounds?|runden?)\b", re.IGNORECASE)
_MINUTES = re.compile(_NUMBER + r"[\s-]*(?:minutes?|mins?|minuten?)\b", re.IGNORECASE)
_AGE = re.compile(_NUMBER + r"\s+(?:years?|jahre)\b", re.IGNORECASE)
_OPPONENTS = re.compile(
    r"\b(\d+|" + "|".join(_WORDS) + r")\s+(?:[a-zäöü-]+\s+)?(?:opponents?|gegner)\b",
    re.IGNORECASE,
)


@dataclass(frozen=True)
class Contradiction:
    field: str
    message: str


def _as_number(word: str) -> float:
    word = word.lower()
    return float(_WORDS[word]) if word in _WORDS else float(word.replace(",", "."))


def contradictions(protocol: Protocol) -> list[Contradiction]:
    """Numbers in the texts that the settings contradict, each with the placeholder to use."""
    t, b = protocol.timing, protocol.blocks
    total = b.rounds * len(b.opponents)
    rounds = {b.rounds, total, protocol.practice.rounds, total + protocol.practice.rounds}
    seconds = {t.turn_seconds, t.outcome_seconds}
    expected = duration(protocol)
    d = protocol.demographics
    found: list[Contradiction] = []
    for name, text in protocol.texts.model_dump().items():
        field = f"texts.{name}"

        def say(match: re.Match, message: str, field=field) -> None:
            found.append(Contradiction(field, f'"{match.group(0)}": {message}'))

        for m in _SECONDS.finditer(text):
            if _as_number(m.group(1)) not in seconds:
                say(m, f"a step has {_number(t.turn_seconds)} s ({{turn_seconds}} says it)")
        for m in _ROUNDS.finditer(text):
            if _as_number(m.group(1)) not in rounds:
                say(
                    m,
                    f"the study has {b.rounds} rounds per opponent, {total} in all "
                    "({rounds_per_block}, {total_rounds} say it)",
                )
        for m in _MINUTES.finditer(text):
            stated = _as_number(m.group(1))
            if not expected.minutes / 1.5 <= stated <= max(expected.at_most_minutes, 1):
                say(m, f"the study takes about {expected.rounded} minutes ({{minutes}} says it)")
        for m in _AGE.finditer(text):
            if _as_number(m.group(1)) not in (d.min_age, d.max_age):
                say(m, f"the youngest age allowed is {d.min_age} ({{min_age}} says it)")
        for m in _OPPONENTS.finditer(text):
            if _as_number(m.group(1)) != len(b.opponents):
                say(m, f"the study has {len(b.opponents)} opponents ({{opponents}} says it)")
    return found
