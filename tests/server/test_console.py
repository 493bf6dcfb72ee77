"""The experimenter's console: a study's status and target, drafts checked field by field,
previews, the monitor's funnel and live plot, the report and the archive."""

from __future__ import annotations

import hashlib
import io
import json
import os
import shlex
import zipfile
from datetime import timedelta

import pytest

from server.cli import ensure_study, warn_without_completion
from server.services.studies import PREVIEW_LIFETIME
from study_protocol import parse_protocol
from tests.server.conftest import ADMIN, ONE_ROUND, Player, create_study, protocol_content


def enrol(client, code, **params):
    return client.post(
        f"/api/studies/{code}/participants", json={"consent": True, "url_params": params}
    )


def set_status(client, code, status, expect=200):
    r = client.patch(f"/api/admin/studies/{code}", json={"status": status}, headers=ADMIN)
    assert r.status_code == expect, r.text
    return r.json()


def test_paused_and_closed_studies_enrol_nobody_new_but_let_those_in_go_on(client, study, clock):
    inside = Player(client, study, {"PROLIFIC_PID": "in-1", "SESSION_ID": "s-in-1"})
    assert set_status(client, study, "paused")["status"] == "paused"
    r = enrol(client, study, PROLIFIC_PID="new-1")
    assert (
        r.status_code == 409 and "not taking new participants at the moment" in r.json()["detail"]
    )
    # A second tab of someone already in, through the platform's link (same session id).
    again = enrol(client, study, PROLIFIC_PID="in-1", SESSION_ID="s-in-1")
    assert again.status_code == 200 and again.json()["token"] == inside.token
    inside.to_play()
    inside.play_block(clock)  # the practice goes on while paused

    assert set_status(client, study, "open")["status"] == "open"
    assert enrol(client, study, PROLIFIC_PID="new-1").status_code == 201

    assert set_status(client, study, "closed")["status"] == "closed"
    r = enrol(client, study, PROLIFIC_PID="new-2")
    assert r.status_code == 409 and "has closed" in r.json()["detail"]
    inside.finish(clock)  # an active participant may finish
    assert inside.state["stage"] == "complete"

    for status in ("open", "paused"):  # closed is final
        r = client.patch(f"/api/admin/studies/{study}", json={"status": status}, headers=ADMIN)
        assert r.status_code == 409 and "stays closed" in r.json()["detail"]
    assert set_status(client, study, "closed")["status"] == "closed"
    assert set_status(client, study, "ended", expect=422)
    (listed,) = client.get("/api/admin/studies", headers=ADMIN).json()
    assert listed["status"] == "closed"


def test_a_paused_study_can_be_closed(client, study):
    set_status(client, study, "paused")
    assert set_status(client, study, "closed")["status"] == "closed"
    assert client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()["status"] == (
        "closed"
    )


def test_the_study_closes_itself_at_its_target_of_finished_participants(client, clock, tmp_path):
    protocol = protocol_content(
        tmp_path, **ONE_ROUND, participation={"target_finished": 2, "id_parameter": None}
    )
    code = create_study(client, protocol)
    first, second, third = (Player(client, code) for _ in range(3))
    first.finish(clock)
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["status"] == "open"
    second.finish(clock)
    study = client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()
    assert study["status"] == "closed" and study["target_finished"] == 2
    r = enrol(client, code)
    assert r.status_code == 409 and "all the participants it needs" in r.json()["detail"]
    third.finish(clock)  # already in: finishes, over the target
    assert third.state["stage"] == "complete"


def test_a_paused_study_closes_at_its_target_too(client, clock, tmp_path):
    protocol = protocol_content(tmp_path, **ONE_ROUND, participation={"target_finished": 1})
    code = create_study(client, protocol)
    player = Player(client, code)
    set_status(client, code, "paused")
    player.finish(clock)
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["status"] == "closed"


def test_a_draft_is_checked_field_by_field(client, tmp_path):
    protocol = protocol_content(tmp_path)

    def check(draft):
        r = client.post("/api/admin/protocols/check", json={"protocol": draft}, headers=ADMIN)
        assert r.status_code == 200, r.text
        return r.json()

    bad = check(
        {**protocol, "blocks": {"rounds": 0}, "completion": {"code": None}, "colour": "red"}
    )
    fields = {p["field"]: p["message"] for p in bad["problems"]}
    assert fields["blocks.rounds"] == "Input should be greater than or equal to 1"
    assert "no completion code" in fields["completion.redirect_url"]
    assert fields["colour"] == "Extra inputs are not permitted"
    assert bad["protocol"] is None

    missing = {**protocol, "opponents": {**protocol["opponents"], "pos_te": {"artefacts": ["x"]}}}
    (problem,) = check(missing)["problems"]
    assert (
        problem["field"] == "opponents.pos_te.artefacts"
        and "not one this server can serve" in problem["message"]
    )

    good = check({**protocol, "participation": {"target_finished": 20}})
    assert good["problems"] == [] and good["protocol"]["participation"]["target_finished"] == 20
    assert good["protocol"]["timing"]["idle_rounds_before_pause"] == 3  # the defaults filled in
    code = create_study(client, good["protocol"])
    study = client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()
    assert study["protocol_sha256"] == good["sha256"]
    saved = client.get(f"/api/admin/studies/{code}/protocol.json", headers=ADMIN).json()
    assert saved == good["protocol"]


def test_the_shipped_opponents_are_offered_by_type_and_seed(client):
    offered = client.get("/api/admin/opponents", headers=ADMIN).json()
    assert [(o["agent_type"], o["seed"]) for o in offered] == [
        (kind, seed) for kind in ("non_te", "pos_te", "neg_te") for seed in (0, 1, 2)
    ]
    assert all(len(o["sha256"]) == 64 and 0 < o["success_collaboration"] < 1 for o in offered)


def test_a_preview_is_played_apart_from_the_studies_and_deleted_after_a_day(
    client, study, clock, rows, tmp_path
):
    protocol = protocol_content(tmp_path, **ONE_ROUND)
    r = client.post("/api/admin/previews", json={"protocol": protocol}, headers=ADMIN)
    assert r.status_code == 201, r.text
    preview = r.json()["code"]
    assert client.get(f"/api/studies/{preview}").json()["preview"] is True
    assert client.get(f"/api/studies/{study}").json()["preview"] is False
    player = Player(client, preview)
    player.finish(clock)
    assert player.state["completion"]["preview"] is True
    assert [s["code"] for s in client.get("/api/admin/studies", headers=ADMIN).json()] == [study]
    assert rows("select count(*) from round_export") == [(0,)]  # the views leave previews out
    assert rows("select count(*) from survey_export") == [(0,)]
    assert rows("select count(*) from rounds") == [(1,)]

    clock.advance((PREVIEW_LIFETIME + timedelta(minutes=1)).total_seconds())
    r = client.post("/api/admin/previews", json={"protocol": protocol}, headers=ADMIN)
    assert r.status_code == 201
    assert rows("select code from studies where preview order by id") == [(r.json()["code"],)]
    assert rows("select count(*) from rounds") == [(0,)]
    assert rows("select count(*) from participants") == [(0,)]


def test_corridor_serve_never_takes_a_preview_for_its_study(app, client, tmp_path):
    protocol = protocol_content(tmp_path)
    preview = client.post("/api/admin/previews", json={"protocol": protocol}, headers=ADMIN)
    served = ensure_study(app.state.sessions, parse_protocol(protocol))
    assert served.code != preview.json()["code"] and not served.preview


def test_corridor_serve_warns_of_a_study_without_completion(app, client, tmp_path, capsys):
    create_study(client, protocol_content(tmp_path))  # a code and the default redirect
    bare = create_study(
        client, protocol_content(tmp_path, completion={"code": None, "redirect_url": None})
    )
    warn_without_completion(app.state.sessions)
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith(f"Warning: study {bare} ") and "no completion code or redirect" in line
    set_status(client, bare, "closed")
    warn_without_completion(app.state.sessions)
    assert capsys.readouterr().out == ""


def test_the_funnel_shows_how_far_participants_came_and_where_they_stopped(client, study, clock):
    def monitor():
        m = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
        return {s["step"]: s for s in m["funnel"]}

    gone = Player(client, study)  # abandons at the practice's start prompt
    gone.to_play()
    clock.advance(16 * 60)
    Player(client, study)  # at demographics
    practice = Player(client, study)
    practice.to_play()
    withdrawn = Player(client, study)
    withdrawn.to_play()
    withdrawn.play_block(clock)  # into block 1
    pid = withdrawn.state["participant_id"]
    r = client.request(
        "DELETE",
        f"/api/admin/studies/{study}/participants/{pid}",
        json={"reason": "asked"},
        headers=ADMIN,
    )
    assert r.status_code == 200, r.text
    done = Player(client, study)
    done.finish(clock)
    practice.refresh()  # still active: the others' play took a few minutes of the clock

    f = monitor()
    assert list(f) == ["enrolled", "practice", "block1", "block2", "block3", "finished"]
    reached = {step: f[step]["reached"] for step in f}
    assert reached == {
        "enrolled": 5, "practice": 4, "block1": 2, "block2": 1, "block3": 1, "finished": 1
    }  # fmt: skip
    assert (f["enrolled"]["active"], f["enrolled"]["abandoned"]) == (1, 0)
    assert (f["practice"]["active"], f["practice"]["abandoned"]) == (1, 1)
    assert f["block1"]["withdrawn"] == 1 and f["block1"]["active"] == 0
    assert f["finished"]["finished"] == 1


def test_success_over_rounds_is_pooled_per_round_and_kept_a_few_seconds(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice: not in the plot

    def plot():
        r = client.get(f"/api/admin/studies/{study}/success-over-rounds", headers=ADMIN)
        assert r.status_code == 200, r.text
        return r.json()

    assert plot()["cells"] == []
    player.play_block(clock)  # block 1: 4 rounds
    assert plot()["cells"] == [], "kept for a few seconds"
    clock.advance(5)
    p = plot()
    assert p["rounds"] == 4 and p["opponents"] == ["non_te", "pos_te", "neg_te"]
    exported = client.get(f"/api/admin/studies/{study}/export/rounds.csv", headers=ADMIN).text
    rows = [line.split(",") for line in exported.splitlines()[1:]]
    cells = sorted(p["cells"], key=lambda c: c["round_index"])
    assert [(c["opponent"], c["condition"], c["round_index"], c["successes"]) for c in cells] == [
        (r[1], r[2], int(r[4]), int(r[6])) for r in rows
    ]
    assert all(c["rounds"] == 1 for c in cells)


@pytest.fixture
def seeded(client, db_url, tmp_path):
    """A study of 12 finished participants (20 rounds a block, seeded in bulk), one more who is
    still playing, and one withdrawn; SQLite only (the seeder writes SQLite)."""
    if not db_url.startswith("sqlite"):
        pytest.skip("the seeder writes SQLite")
    from bots.seed import seed_finished_participants

    code = create_study(client, protocol_content(tmp_path, blocks={"rounds": 20}))
    seed_finished_participants(db_url, code, 12, seed=3)
    return code


def test_the_report_is_the_analysis_of_the_finished_participants(client, seeded, clock):
    late = Player(client, seeded)
    late.to_play()
    late.play_block(clock)
    late.play_block(clock)  # block 1 played: in the unfinished report only
    r = client.get(f"/api/admin/studies/{seeded}/report.html", headers=ADMIN)
    assert r.status_code == 200, r.text
    page = r.text
    assert r.headers["content-type"].startswith("text/html")
    assert "<style" not in page and "style=" not in page and "<script" not in page
    assert 'href="http://testserver/api/report.css"' in page
    assert "(study " + seeded + ")" in page and "12 participants" in page
    everybody = client.get(
        f"/api/admin/studies/{seeded}/report.html?include_unfinished=true", headers=ADMIN
    )
    assert everybody.status_code == 200 and "13 participants" in everybody.text
    css = client.get("/api/report.css")  # public: the page is opened from a blob, without token
    assert css.status_code == 200 and css.headers["content-type"].startswith("text/css")


def test_no_report_before_the_data_allow_one(client, study):
    r = client.get(f"/api/admin/studies/{study}/report.html", headers=ADMIN)
    assert r.status_code == 409 and r.json()["detail"].startswith("no report yet: ")


def _seeded_study(client, db_url, tmp_path, participants: int, **sections) -> str:
    if not db_url.startswith("sqlite"):
        pytest.skip("the seeder writes SQLite")
    from bots.seed import seed_finished_participants

    code = create_study(client, protocol_content(tmp_path, blocks={"rounds": 20}, **sections))
    seed_finished_participants(db_url, code, participants, seed=3)
    return code


def test_the_report_fits_the_model_the_protocol_names(client, db_url, tmp_path):
    """The protocol's analysis.formula is the report's model, and the archive's command says it."""
    formula = "success ~ opponent + condition + factor(block_order) + (1 | participant_id)"
    code = _seeded_study(client, db_url, tmp_path, 12, analysis={"formula": formula})
    page = client.get(f"/api/admin/studies/{code}/report.html", headers=ADMIN)
    assert page.status_code == 200, page.text
    assert f"Formula: {formula}" in page.text and "factor(block_order)2" in page.text
    assert "opponent × condition" not in page.text  # not the paper's model
    r = client.get(f"/api/admin/studies/{code}/archive.zip", headers=ADMIN)
    with zipfile.ZipFile(io.BytesIO(r.content)) as archive:
        readme = archive.read(f"corridor-{code}/README.md").decode()
    assert shlex.quote(formula) in readme


def test_a_pilot_no_model_fits_yet_gets_the_descriptive_report(client, db_url, tmp_path):
    """One finished participant (issue 26): a page, not a 409; success by opponent and
    condition, and why there is no model yet."""
    code = _seeded_study(client, db_url, tmp_path, 1)
    page = client.get(f"/api/admin/studies/{code}/report.html", headers=ADMIN)
    assert page.status_code == 200, page.text
    assert "No model yet" in page.text and "one participant_id only" in page.text
    assert "Success by opponent and condition" in page.text and "Fixed effects" not in page.text


def test_the_archive_makes_the_same_report_again(client, seeded, clock, tmp_path):
    import corridor

    withdrawn = Player(client, seeded)
    pid = withdrawn.state["participant_id"]
    client.request("DELETE", f"/api/admin/studies/{seeded}/participants/{pid}", headers=ADMIN)
    r = client.get(f"/api/admin/studies/{seeded}/archive.zip", headers=ADMIN)
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    folder = f"corridor-{seeded}"
    with zipfile.ZipFile(io.BytesIO(r.content)) as archive:
        archive.extractall(tmp_path)
        names = sorted(n.removeprefix(folder + "/") for n in archive.namelist())
    assert names == sorted(
        ["rounds.csv", "turns.csv", "surveys.csv", "participants.csv", "analysis/rounds.csv",
         "analysis/surveys.csv", "analysis/funnel.csv", "protocol.json", "opponents.json",
         "withdrawals.csv", "README.md", "SHA256SUMS"]
    )  # fmt: skip
    root = tmp_path / folder
    for line in (root / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split("  ")
        assert hashlib.sha256((root / name).read_bytes()).hexdigest() == digest, name
    assert len(root.joinpath("SHA256SUMS").read_text().splitlines()) == len(names) - 1
    exported = client.get(f"/api/admin/studies/{seeded}/export/turns.csv", headers=ADMIN)
    assert (root / "turns.csv").read_text() == exported.text
    assert json.loads((root / "protocol.json").read_text())["blocks"]["rounds"] == 20
    opponents = json.loads((root / "opponents.json").read_text())
    assert {k: len(v) for k, v in opponents.items()} == {"non_te": 2, "pos_te": 2, "neg_te": 2}
    assert all(len(a["sha256"]) == 64 for v in opponents.values() for a in v)
    assert (root / "withdrawals.csv").read_text().splitlines()[1].startswith(f"{pid},")
    readme = (root / "README.md").read_text()
    assert "12 finished, 0 active, 0 abandoned; 1 withdrawn" in readme
    command = next(line.strip() for line in readme.splitlines() if "corridor analyze" in line)

    page = client.get(f"/api/admin/studies/{seeded}/report.html", headers=ADMIN).text
    assert command.startswith("corridor analyze report --rounds analysis/rounds.csv ")
    assert "--funnel analysis/funnel.csv" in command
    funnel = (root / "analysis" / "funnel.csv").read_text().splitlines()
    assert funnel[0] == "step,reached,active,abandoned,withdrawn,finished"
    assert funnel[1].startswith("enrolled,13,") and funnel[-1] == "finished,12,0,0,0,12"
    assert '<section id="funnel">' in page  # the report shows who got how far
    cwd = os.getcwd()
    os.chdir(root)
    try:
        assert corridor.main(shlex.split(command)[1:]) == 0
    finally:
        os.chdir(cwd)
    again = (root / "report" / "report.html").read_text()

    def body(html):  # the numbers, tables and figures, without the page's head and timestamp
        start = html.index("<body")
        return "\n".join(line for line in html[start:].splitlines() if "Generated" not in line)

    assert body(again) == body(page)
