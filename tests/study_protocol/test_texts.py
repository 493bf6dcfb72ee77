"""The texts' placeholders, the expected duration and the numbers the settings contradict."""

from __future__ import annotations

import pytest

from study_protocol import ProtocolError, parse_protocol
from study_protocol import texts as t
from study_protocol.schema import Protocol

SHORT = {"name": "short", "blocks": {"rounds": 5}, "timing": {"turn_seconds": 3}}


def protocol(**sections) -> Protocol:
    return Protocol.model_validate({"name": "p", **sections})


def test_the_default_texts_say_the_settings_of_the_study_they_are_in():
    shown = protocol(**{k: v for k, v in SHORT.items() if k != "name"}).shown_texts
    assert "15 short rounds" in shown.consent and "(5 against each)" in shown.consent
    assert "3 seconds for each step" in shown.consent + shown.instructions
    assert "about 8 minutes" in shown.consent
    assert "{" not in shown.consent + shown.instructions + shown.practice_done
    default = protocol().shown_texts
    assert "300 short rounds" in default.consent and "5 seconds" in default.instructions
    assert "at least 18 years" in default.consent


def test_a_placeholder_is_filled_where_the_experimenter_put_it():
    p = protocol(
        practice={"rounds": 2},
        demographics={"min_age": 21},
        texts={"block_start": "{practice_rounds}|{min_age}|{opponents}|{total_rounds}"},
        blocks={"rounds": 7, "opponents": ["pos_te", "neg_te"]},
    )
    assert p.shown_texts.block_start == "2|21|2|14"
    assert p.texts.block_start.startswith("{practice_rounds}")  # the protocol keeps its words


def test_an_unknown_placeholder_is_a_schema_error_naming_the_field():
    with pytest.raises(ProtocolError) as error:
        parse_protocol({"name": "p", "texts": {"instructions": "You have {turn_secs} s"}})
    [problem] = error.value.problems
    assert problem.field == "texts.instructions" and "{turn_secs} is no placeholder" in (
        problem.message
    )
    # Braces around anything else are text: JSON in a debrief, a capitalised word.
    protocol(texts={"debrief": 'Quote {"code": X} or {Code}.'})


def test_the_duration_grows_with_rounds_and_the_bound_with_the_timer():
    base = t.duration(protocol())
    assert 40 < base.minutes < 50 and base.rounded == 45  # 304 rounds of about 8 s
    assert t.duration(protocol(blocks={"rounds": 50})).minutes < base.minutes
    slow = t.duration(protocol(timing={"turn_seconds": 10}))
    assert slow.minutes == pytest.approx(base.minutes)  # people decide before the timer ends
    assert slow.at_most_minutes > base.at_most_minutes
    fast = t.duration(protocol(timing={"turn_seconds": 0.5, "grace_seconds": 0}))
    assert fast.minutes == pytest.approx(fast.at_most_minutes)  # the timer is the bound
    assert t.Duration(7.2, 9).rounded == 8 and t.Duration(47.4, 90).rounded == 45


def test_the_default_texts_contradict_no_setting_whatever_the_settings():
    assert t.contradictions(protocol(**{k: v for k, v in SHORT.items() if k != "name"})) == []


def test_each_stated_number_the_settings_contradict_is_found_in_its_field():
    stated = (
        "You play about 300 short rounds against three opponents, 5 seconds for each step, "
        "about 40 minutes. You are at least 18 years old."
    )
    p = protocol(
        blocks={"rounds": 5, "opponents": ["pos_te", "neg_te"]},
        timing={"turn_seconds": 3},
        demographics={"min_age": 21},
        texts={"consent": stated, "practice_done": "Now 12 rounds (2 seconds to see each)."},
    )
    found = t.contradictions(p)
    assert {c.field for c in found} == {"texts.consent", "texts.practice_done"}
    said = " ".join(c.message for c in found if c.field == "texts.consent")
    for claim in ("300 short rounds", "three opponents", "5 seconds", "40 minutes", "18 years"):
        assert f'"{claim}' in said, claim
    assert [c.message.split(":")[0] for c in found if c.field == "texts.practice_done"] == [
        '"12 rounds"'  # 2 seconds: the outcome's time on screen, a setting too
    ]
    # Each number that matches a setting passes: the same texts for the study they describe.
    agreeing = protocol(
        blocks={"rounds": 100}, texts={"consent": stated.replace("40 minutes", "45 minutes")}
    )
    assert t.contradictions(agreeing) == []
