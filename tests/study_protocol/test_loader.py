"""Protocol files: the schema's defaults, validation messages, hashing, artefact resolution."""

from __future__ import annotations

import json

import pytest

from agents.opponent import shipped_artefacts
from study_protocol import (
    DEFAULT_PROTOCOL,
    OPPONENT_TYPES,
    SURVEY_ITEMS,
    Protocol,
    ProtocolError,
    load_protocol,
    parse_protocol,
)
from study_protocol.loader import canonical_json
from tests.conftest import make_artefacts, write_protocol


def test_the_default_file_holds_exactly_the_schema_defaults():
    data = json.loads(DEFAULT_PROTOCOL.read_text())
    assert json.loads(canonical_json(Protocol(name=data["name"]))) == data


def test_spec_3_defaults():
    p = Protocol(name="x")
    assert p.blocks.rounds == 100 and p.blocks.opponents == OPPONENT_TYPES
    assert p.blocks.objective_group == 4 and p.timing.turn_seconds == 5.0
    assert p.timing.idle_rounds_before_pause == 3 and p.practice.rounds > 0
    assert tuple(i.key for i in p.survey.items) == SURVEY_ITEMS
    assert "human" in p.texts.instructions and "not true" in p.texts.debrief


def test_the_default_protocol_serves_every_shipped_seed():
    loaded = load_protocol()
    for kind in OPPONENT_TYPES:
        shipped = {a.sha256 for a in shipped_artefacts(kind)}
        assert {a.sha256 for a in loaded.artefacts[kind]} == shipped and shipped


def test_hash_is_of_the_content_not_the_layout(tmp_path):
    path = write_protocol(tmp_path, "a")
    data = json.loads(path.read_text())
    (tmp_path / "b.json").write_text(json.dumps(data, separators=(",", ":")))
    a, b = load_protocol(path), load_protocol(tmp_path / "b.json")
    assert a.sha256 == b.sha256
    data["blocks"] = {"rounds": 99}
    assert parse_protocol(data, tmp_path).sha256 != a.sha256


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"blocks": {"rounds": 0}}, "blocks.rounds"),
        ({"timing": {"turn_seconds": -1}}, "timing.turn_seconds"),
        ({"blocks": {"opponents": ["non_te", "non_te"]}}, "once"),
        ({"survey": {"items": []}}, "at least one item"),
        ({"colour": "red"}, "colour: Extra inputs are not permitted"),
        ({"completion": {"redirect_url": "not a url"}}, "completion.redirect_url"),
        ({"analysis": {"formula": "success ~ opponent"}}, "no random-effect term"),
        (
            {"analysis": {"formula": "success ~ speed + (1 | participant_id)"}},
            "analysis.formula: the formula uses 'speed'",
        ),
    ],
)
def test_invalid_protocols_name_the_problem(tmp_path, change, message):
    files = make_artefacts(tmp_path)
    data = {"name": "x", "opponents": {k: {"artefacts": v} for k, v in files.items()}, **change}
    with pytest.raises(ProtocolError, match=message.replace(".", r"\.")):
        parse_protocol(data, tmp_path)


def test_the_analysis_section_holds_the_reports_formula(tmp_path):
    """The paper's model unless the protocol names another (lme4's syntax, checked on load)."""
    assert Protocol(name="x").analysis.formula == (
        "success ~ opponent * condition + block_order + (1 | participant_id)"
    )
    files = make_artefacts(tmp_path)
    slopes = "success ~ opponent * factor(block_order) + (1 + opponent | participant_id)"
    data = {
        "name": "x",
        "opponents": {k: {"artefacts": v} for k, v in files.items()},
        "analysis": {"formula": slopes},
    }
    assert parse_protocol(data, tmp_path).protocol.analysis.formula == slopes


def test_an_artefact_of_the_wrong_type_is_refused(tmp_path):
    files = make_artefacts(tmp_path)
    data = {"name": "x", "opponents": {k: {"artefacts": files["pos_te"]} for k in OPPONENT_TYPES}}
    with pytest.raises(ProtocolError, match="holds a pos_te agent"):
        parse_protocol(data, tmp_path)


def test_unreadable_files(tmp_path):
    with pytest.raises(ProtocolError, match="does not exist"):
        load_protocol(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ProtocolError, match="not valid JSON"):
        load_protocol(tmp_path / "bad.json")


def test_a_missing_manifest_is_a_clear_error(tmp_path, monkeypatch):
    import agents.opponent

    monkeypatch.setattr(agents.opponent, "MANIFEST", tmp_path / "manifest.json")
    with pytest.raises(ProtocolError, match=r"manifest .* is missing"):
        parse_protocol({"name": "x"})
