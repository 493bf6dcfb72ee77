"""The everyday recruitment tasks of a real study (issue 26): texts that follow the settings,
the recruitment id in the monitor, the bonus file, links refused before consent, finishers
who come back, topping up a study that closed at its target, test data, Prolific's statuses."""

from __future__ import annotations

from tests.server.conftest import ADMIN, Player, create_study, protocol_content


def test_a_study_says_its_own_turn_time_and_rounds(client, clock, tmp_path):
    protocol = protocol_content(
        tmp_path, blocks={"rounds": 5}, timing={"turn_seconds": 3.0}, practice={"rounds": 2}
    )
    code = create_study(client, protocol)
    consent = client.get(f"/api/studies/{code}").json()["consent"]
    assert "15 short rounds" in consent and "(5 against each)" in consent
    assert "3 seconds for each step" in consent and "{" not in consent
    player = Player(client, code)
    player.post("/api/participant/demographics", {"age": 30, "gender": "Female"})
    instructions = player.refresh()["page"]["instructions"]
    assert "You have 3 seconds for each step" in instructions
    assert "against 3 opponents" in instructions

    check = client.post(
        "/api/admin/protocols/check",
        json={"protocol": {**protocol, "texts": {"instructions": "You have 5 seconds."}}},
        headers=ADMIN,
    ).json()
    assert check["problems"] == []
    [warning] = check["warnings"]
    assert warning["field"] == "texts.instructions" and "a step has 3 s" in warning["message"]
    assert 5 < check["minutes"] < check["at_most_minutes"] < 15
