"""The protocol's human blocks: a ``human`` type beside the agents, the lobby's limits."""

import json

import pytest

from study_protocol import ProtocolError, load_protocol, parse_protocol
from study_protocol.loader import STUDY_PROTOCOLS, canonical_json
from study_protocol.schema import Protocol


def test_pairs_example_has_a_human_block_among_agent_blocks():
    loaded = load_protocol(STUDY_PROTOCOLS / "pairs.json")
    p = loaded.protocol
    assert "human" in p.blocks.opponents and len(p.blocks.opponents) == 3
    assert p.has_human_block and p.fallback_agent == "non_te"
    # artefacts for the agent blocks and the fallback, none for the human block
    assert set(loaded.artefacts) == {"non_te", "pos_te"}


def test_human_only_study_resolves_the_fallback_agent():
    loaded = parse_protocol(
        {"name": "pairs", "blocks": {"opponents": ["human"]}, "human": {"fallback": "neg_te"}}
    )
    assert set(loaded.artefacts) == {"neg_te"}
    skip = parse_protocol(
        {"name": "pairs", "blocks": {"opponents": ["human"]}, "human": {"fallback": "skip"}}
    )
    assert skip.artefacts == {} and skip.protocol.fallback_agent is None


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        ({"human": {"fallback": "robot"}}, "human.fallback", "skip"),
        ({"human": {"max_wait_seconds": 0}}, "human.max_wait_seconds", "greater than 0"),
        ({"human": {"told": "perhaps"}}, "human.told", "boolean"),
        ({"blocks": {"opponents": ["non_te", "non_te"]}}, "blocks.opponents", "once"),
        ({"blocks": {"opponents": ["human"] * 7}}, "blocks.opponents", "at most 6"),
        ({"human": {"wait": 3}}, "human.wait", "Extra inputs"),
        (
            {"blocks": {"opponents": ["human"]}, "human": {"fallback": "pos_te"},
             "opponents": {"non_te": {}}},
            "protocol", "human.fallback",
        ),
        (
            {"kind": "in_person_robot", "blocks": {"opponents": ["human", "pos_te"]}},
            "protocol", "no human blocks",
        ),
    ],
)  # fmt: skip
def test_bad_human_settings_name_the_field(data, field, words):
    with pytest.raises(ProtocolError) as caught:
        parse_protocol({"name": "x", **data})
    problems = {p.field or "protocol": p.message for p in caught.value.problems}
    assert field in problems, problems
    assert words in problems[field]


def test_a_study_without_human_blocks_keeps_its_hash():
    """``human`` is left out of the canonical JSON unless a block is human, so the hashes of
    studies made before human partners do not change."""
    plain = Protocol.model_validate({"name": "x"})
    assert "human" not in json.loads(canonical_json(plain))
    paired = Protocol.model_validate({"name": "x", "blocks": {"opponents": ["human", "non_te"]}})
    assert json.loads(canonical_json(paired))["human"]["fallback"] == "non_te"


def test_a_study_may_have_several_human_blocks():
    p = Protocol.model_validate({"name": "x", "blocks": {"opponents": ["human"] * 3}})
    assert p.blocks.opponents == ("human",) * 3 and p.agent_types == ("non_te",)
