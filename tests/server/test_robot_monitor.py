"""The experimenter's monitor of a robot study: each session live (participant, block and
policy, trials ended and interrupted, the trial now, the robot link, the last decision) and the
funnel counting robot participants (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest

from tests.server.conftest import ADMIN, create_study
from tests.server.robot_helpers import Lab, robot_protocol


@pytest.fixture
def code(client, tmp_path):
    return create_study(client, robot_protocol(tmp_path / "protocol"))


def _monitor(client, code, simulated=False):
    query = "?include_simulated=true" if simulated else ""
    r = client.get(f"/api/admin/studies/{code}/monitor{query}", headers=ADMIN)
    assert r.status_code == 200, r.text
    return r.json()


def _funnel(monitor) -> dict:
    return {s["step"]: (s["reached"], s["active"], s["finished"]) for s in monitor["funnel"]}


def test_the_monitor_shows_each_robot_session_live(client, code, clock):
    first, second = Lab(client, code), Lab(client, code)
    m = _monitor(client, code)
    assert m["robot"]["links"] == {"connected": 0, "silent": 0, "never": 2}
    assert [s["participant_id"] for s in m["robot"]["sessions"]] == [
        first.state["participant_id"], second.state["participant_id"]
    ]  # fmt: skip
    assert m["robot"]["sessions"][0]["last_decision_at"] is None
    # the first: one trial ended, one interrupted, its repeat running with two decisions made
    first.run_trial()
    clock.advance(2.0)
    broken = first.next_trial()
    first.start(broken)
    first.walk(broken, stop=2)
    first.admin("POST", f"/trials/{broken['id']}/interrupt", {"reason": "tracker lost"})
    repeat = first.next_trial()
    first.start(repeat)
    first.walk(repeat, stop=2)
    clock.advance(1.5)
    m = _monitor(client, code)
    row, idle = m["robot"]["sessions"]
    policy = first.state["blocks"][0]["opponent"]
    assert (row["stage"], row["current_block"], row["policy"]) == ("play", 1, policy)
    assert row["artefact_sha256"] == m["participants"][0]["blocks"][0]["artefact_sha256"]
    assert (row["trials_ended"], row["trials_interrupted"]) == (1, 1)
    assert row["blocks"][0] == {
        "position": 1, "policy": policy, "trials": 3, "ended": 1, "interrupted": 1
    }  # fmt: skip
    assert row["trial"] == {"id": repeat["id"], "index": 2, "attempt": 2, "status": "running"}
    assert row["link"] == "connected" and row["link_seconds_since"] == 1.5
    assert row["last_decision_seconds_since"] == 1.5
    assert m["robot"]["running"] == 1
    assert m["robot"]["links"] == {"connected": 1, "silent": 0, "never": 1}
    assert idle["trial"] is None and idle["link"] == "never"
    # the robot falls silent past the link timeout: the monitor says so
    clock.advance(10.0)
    row = _monitor(client, code)["robot"]["sessions"][0]
    assert row["link"] == "silent" and row["last_decision_seconds_since"] == 11.5


def test_the_funnel_counts_robot_participants(client, code):
    done, halfway = Lab(client, code), Lab(client, code)
    Lab(client, code)  # enrolled, no trial yet: in block 1
    for block in (1, 2):
        for _ in range(3):
            done.run_trial()
        state = done.admin("GET", f"/sessions/{done.session}")
        items = {i["key"]: 4 for i in state["survey"]["items"]}
        done.admin("POST", f"/sessions/{done.session}/survey", {"block": block, "responses": items})
    for _ in range(3):
        halfway.run_trial()
    m = _monitor(client, code)
    assert m["statuses"]["finished"] == 1 and m["statuses"]["active"] == 2
    assert _funnel(m) == {
        "enrolled": (3, 0, 0),
        "block1": (3, 2, 0),
        "block2": (1, 0, 0),
        "finished": (1, 0, 1),
    }  # fmt: skip  (halfway is at block 1's survey)
    rows = {s["participant_id"]: s for s in m["robot"]["sessions"]}
    assert rows[done.state["participant_id"]]["stage"] == "complete"
    assert rows[done.state["participant_id"]]["policy"] is None
    assert rows[halfway.state["participant_id"]]["stage"] == "survey"
    # unfinished sessions only: halfway's robot decided, the third's never spoke
    assert m["robot"]["links"] == {"connected": 1, "silent": 0, "never": 1}


def test_simulated_sessions_count_only_when_asked(client, code):
    Lab(client, code, simulated=True)
    Lab(client, code)
    assert len(_monitor(client, code)["robot"]["sessions"]) == 1
    assert _funnel(_monitor(client, code))["enrolled"][0] == 1
    both = _monitor(client, code, simulated=True)
    assert [s["simulated"] for s in both["robot"]["sessions"]] == [True, False]
    assert _funnel(both)["enrolled"][0] == 2


def test_a_web_study_has_no_robot_section(client, tmp_path):
    from tests.server.conftest import protocol_content

    web = create_study(client, protocol_content(tmp_path / "web"))
    assert _monitor(client, web)["robot"] is None


def test_the_success_plot_of_a_robot_study_is_per_trial(client, code, clock):
    """success-over-rounds of a robot study: per policy, condition and trial index, the trials
    ended by their final outcome (an interrupted attempt counts for nothing, an override does)."""
    from collections import Counter

    first, second = Lab(client, code), Lab(client, code)
    ended = [(first, first.run_trial()) for _ in range(3)]
    ended.append((second, second.run_trial()))
    broken = second.next_trial()
    second.start(broken)
    second.walk(broken, stop=2)
    second.admin("POST", f"/trials/{broken['id']}/interrupt", {"reason": "stopped"})
    ended.append((second, second.run_trial()))  # its repeat
    lab, flipped = ended[0]
    outcome = {"meet": "pass", "pass": "meet"}[flipped["final_outcome"]]
    ended[0] = (lab, lab.admin("POST", f"/trials/{flipped['id']}/outcome", {"outcome": outcome}))
    cells = Counter()
    for lab, trial in ended:
        opponent = lab.state["blocks"][trial["block"] - 1]["opponent"]
        cells[opponent, trial["condition"], trial["index"]] += 1 + 1j * trial["success"]
    clock.advance(10.0)  # past the answer the server keeps a few seconds
    r = client.get(f"/api/admin/studies/{code}/success-over-rounds", headers=ADMIN)
    assert r.status_code == 200, r.text
    plot = r.json()
    assert plot["unit"] == "trial" and plot["rounds"] == 3
    assert sorted(plot["opponents"]) == ["neg_te", "pos_te"]
    found = {
        (c["opponent"], c["condition"], c["round_index"]): c["rounds"] + 1j * c["successes"]
        for c in plot["cells"]
    }
    assert found == dict(cells)
    assert sum(c["rounds"] for c in plot["cells"]) == 5  # not the interrupted attempt
