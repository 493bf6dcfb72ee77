"""The in-person robot study kind: its defaults, its validation, the shipped robot.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from study_protocol import DEFAULT_PROTOCOL, ProtocolError, load_protocol, parse_protocol

ROBOT_PROTOCOL = Path(DEFAULT_PROTOCOL).parent / "robot.json"


def test_robot_json_is_the_papers_in_person_protocol():
    loaded = load_protocol(ROBOT_PROTOCOL)
    p = loaded.protocol
    assert p.is_robot and p.blocks.opponents == ("pos_te", "neg_te") and p.blocks.rounds == 80
    assert p.practice.rounds == 0
    assert (p.robot.region.width_m, p.robot.region.length_m) == (2.5, 6.5)
    assert (p.robot.region.rows, p.robot.region.columns) == (11, 5)
    assert p.robot.start_positions == (0, 1, 2, 3, 4)
    assert set(loaded.artefacts) == {"pos_te", "neg_te"}
    # the file is written out in full: reading it back changes nothing
    assert json.loads(loaded.canonical_json) == json.loads(ROBOT_PROTOCOL.read_text())


def test_the_robot_kind_takes_the_papers_defaults_and_keeps_what_is_given():
    p = parse_protocol({"name": "lab", "kind": "in_person_robot"}).protocol
    assert p.blocks.rounds == 80 and p.blocks.opponents == ("pos_te", "neg_te")
    assert p.participation.id_parameter is None and p.completion.code is None
    given = parse_protocol(
        {"name": "lab", "kind": "in_person_robot", "blocks": {"rounds": 10}}
    ).protocol
    assert given.blocks.rounds == 10 and given.blocks.opponents == ("pos_te", "neg_te")


def test_a_web_protocol_hash_leaves_the_robot_section_out():
    web = parse_protocol({"name": "x"})
    assert "robot" not in json.loads(web.canonical_json)
    assert "kind" not in json.loads(web.canonical_json)
    robot = parse_protocol({"name": "x", "kind": "in_person_robot"})
    assert robot.sha256 != web.sha256 and "robot" in json.loads(robot.canonical_json)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"kind": "robot"}, "kind"),
        ({"robot": {"region": {"width_m": 0}}}, "robot.region.width_m"),
        ({"robot": {"region": {"rows": 12}}}, "robot.region.rows"),
        ({"robot": {"start_positions": [0, 0]}}, "robot.start_positions"),
        ({"robot": {"start_positions": [5]}}, "robot.start_positions.0"),
        ({"robot": {"meet": {"rule": "close"}}}, "robot.meet.rule"),
        ({"robot": {"stream_hz": 0}}, "robot.stream_hz"),
    ],
)
def test_bad_robot_settings_name_their_field(change, field):
    with pytest.raises(ProtocolError) as raised:
        parse_protocol({"name": "x", "kind": "in_person_robot", **change})
    assert field in [p.field for p in raised.value.problems]
