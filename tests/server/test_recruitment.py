"""The everyday recruitment tasks of a real study (issue 26): texts that follow the settings,
the recruitment id in the monitor, the bonus file, links refused before consent, finishers
who come back, topping up a study that closed at its target, test data, Prolific's statuses."""

from __future__ import annotations

from tests.conftest import new_person
from tests.server.conftest import ADMIN, ONE_ROUND, Player, create_study, protocol_content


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


def arrive(client, code, params, expect=200):
    r = client.post(f"/api/studies/{code}/arrivals", json={"url_params": params})
    assert r.status_code == expect, r.text
    return r.json()


def monitor(client, code, **query):
    r = client.get(f"/api/admin/studies/{code}/monitor", params=query, headers=ADMIN)
    assert r.status_code == 200, r.text
    return r.json()


def set_study(client, code, expect=200, **body):
    r = client.patch(f"/api/admin/studies/{code}", json=body, headers=ADMIN)
    assert r.status_code == expect, r.text
    return r.json()


def test_the_monitor_shows_the_recruitment_id_and_withdraws_by_it(client, clock, study):
    player = Player(client, study, {"PROLIFIC_PID": "60ffe5c8a1b2", "SESSION_ID": "s-1"})
    other = Player(client, study)
    [row] = [
        p for p in monitor(client, study)["participants"] if p["recruitment_id"] == "60ffe5c8a1b2"
    ]
    assert row["participant_id"] == player.state["participant_id"]
    r = client.request(
        "DELETE", f"/api/admin/studies/{study}/participants/60FFE5C8A1B2", headers=ADMIN
    )  # as the platform's message spells it
    assert r.status_code == 200 and r.json()["participant_public_id"] == row["participant_id"]
    left = [p["participant_id"] for p in monitor(client, study)["participants"]]
    assert left == [other.state["participant_id"]]
    r = client.request("DELETE", f"/api/admin/studies/{study}/participants/nobody", headers=ADMIN)
    assert r.status_code == 404 and "code or recruitment id" in r.json()["detail"]


def test_a_link_that_cannot_enrol_is_refused_at_arrival_before_the_consent(client, clock, tmp_path):
    code = create_study(client, protocol_content(tmp_path, **ONE_ROUND))
    assert arrive(client, code, new_person()) == {"returning": False, "token": None, "state": None}
    missing = arrive(client, code, {"SESSION_ID": "s"}, expect=400)
    assert "must carry your PROLIFIC_PID" in missing["detail"]
    # A finisher: with their session they see their completion page again; without, refused.
    ids = new_person()
    finisher = Player(client, code, ids)
    finisher.finish(clock)
    back = arrive(client, code, ids)
    assert back["returning"] and back["state"]["stage"] == "complete"
    assert back["state"]["completion"]["code"] == "DONE-123"
    refused = arrive(client, code, {**ids, "SESSION_ID": "another"}, expect=409)
    assert "already completed" in refused["detail"]
    assert finisher.state["participant_id"] not in refused["detail"]
    assert "DONE-123" not in refused["detail"]
    # An unfinished participant's session resumes them, with their own token.
    ids2 = new_person()
    started = Player(client, code, ids2)
    again = arrive(client, code, ids2)
    assert (
        again["returning"] and again["state"]["participant_id"] == started.state["participant_id"]
    )
    set_study(client, code, status="paused")
    paused = arrive(client, code, new_person(), expect=409)
    assert "not taking new participants at the moment" in paused["detail"]
    assert arrive(client, code, ids2)["returning"]  # those in play on
    set_study(client, code, status="closed")
    assert "has closed" in arrive(client, code, new_person(), expect=409)["detail"]
    reasons = monitor(client, code)["refusals"]["counts"]
    assert reasons["missing_id"] == 1 and reasons["finished"] == 1


def test_a_study_that_closed_at_its_target_reopens_with_a_higher_one(client, clock, tmp_path):
    code = create_study(
        client, protocol_content(tmp_path, **ONE_ROUND, participation={"target_finished": 2})
    )
    first, second = Player(client, code), Player(client, code)
    first.finish(clock)
    second.finish(clock)
    study = client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()
    assert study["status"] == "closed"
    closed = monitor(client, code)
    assert closed["closed_at_target"] and closed["target_finished"] == 2
    r = client.request(
        "DELETE",
        f"/api/admin/studies/{code}/participants/{first.state['participant_id']}",
        headers=ADMIN,
    )
    assert r.status_code == 200
    # One finisher left of two: the same target tops up; a target at the finishers refused.
    low = set_study(client, code, expect=409, target_finished=1, status="open")
    assert "has 1 finished participants" in low["detail"]
    opened = set_study(client, code, target_finished=3, status="open")
    assert opened["status"] == "open" and opened["target_finished"] == 3
    topping = [Player(client, code) for _ in range(2)]
    for player in topping:
        player.finish(clock)
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["status"] == "closed"


def test_a_study_the_experimenter_closed_stays_closed(client, clock, tmp_path):
    code = create_study(
        client, protocol_content(tmp_path, **ONE_ROUND, participation={"target_finished": 5})
    )
    set_study(client, code, status="closed")
    r = set_study(client, code, expect=409, target_finished=10, status="open")
    assert "a study you closed stays closed" in r["detail"]


def test_simulated_participants_are_test_data_left_out_unless_asked_for(client, clock, tmp_path):
    code = create_study(
        client, protocol_content(tmp_path, **ONE_ROUND, participation={"target_finished": 1})
    )
    bots = []
    for _ in range(2):
        r = client.post(
            f"/api/studies/{code}/participants",
            json={"consent": True, "url_params": new_person(), "simulated": True},
        )
        assert r.status_code == 201
        bot = Player.__new__(Player)
        bot.client, bot.token = client, r.json()["token"]
        bot.headers, bot.state = {"Authorization": f"Bearer {bot.token}"}, r.json()["state"]
        bot.finish(clock)
        bots.append(bot.state["participant_id"])
    # Two finished bots: the target of one is not reached, the monitor counts nobody.
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["status"] == "open"
    shown = monitor(client, code)
    assert shown["participants"] == [] and shown["statuses"]["finished"] == 0
    assert shown["simulated"] == 2 and shown["balance"]["block_orders"] == {}
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["participants"] == 0
    every = monitor(client, code, include_simulated="true")
    assert [p["participant_id"] for p in every["participants"]] == bots
    assert all(p["simulated"] for p in every["participants"])
    export = client.get(f"/api/admin/studies/{code}/export/participants.csv", headers=ADMIN)
    assert export.text.splitlines()[1:] == []
    marked = client.get(
        f"/api/admin/studies/{code}/export/participants.csv",
        params={"include_simulated": "true"},
        headers=ADMIN,
    ).text.splitlines()
    header = marked[0].split(",")
    assert [row.split(",")[header.index("simulated")] for row in marked[1:]] == ["1", "1"]
    real = Player(client, code)
    real.finish(clock)
    assert client.get(f"/api/admin/studies/{code}", headers=ADMIN).json()["status"] == "closed"
    report = client.get(f"/api/admin/studies/{code}/export/rounds.csv", headers=ADMIN).text
    assert real.state["participant_id"] in report and bots[0] not in report


def test_the_bonus_file_pays_each_finisher_their_points_at_the_protocols_rate(
    client, clock, tmp_path
):
    code = create_study(
        client, protocol_content(tmp_path, **ONE_ROUND, participation={"bonus_per_point": 0.25})
    )
    finishers = []
    for pid in ("60aaa1", "60bbb2"):
        player = Player(client, code, {"PROLIFIC_PID": pid, "SESSION_ID": "s"})
        player.finish(clock)
        finishers.append(player)
    Player(client, code)  # not finished: no bonus
    summary = client.get(f"/api/admin/studies/{code}/bonus", headers=ADMIN).json()
    r = client.get(f"/api/admin/studies/{code}/export/bonus.csv", headers=ADMIN)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    lines = r.text.splitlines()
    assert lines[0] == "participant_id,amount"
    rounds = client.get(f"/api/admin/studies/{code}/export/rounds.csv", headers=ADMIN).text
    header, *rows = [line.split(",") for line in rounds.splitlines()]
    points = {}
    for row in rows:
        who = row[header.index("participant_id")]
        points[who] = points.get(who, 0) + int(row[header.index("success")])
    expected = [
        f"{pid},{0.25 * points[p.state['participant_id']]:.2f}"
        for pid, p in zip(("60aaa1", "60bbb2"), finishers, strict=True)
    ]
    assert lines[1:] == expected
    assert summary["participants"] == 2 and summary["without_id"] == 0
    assert summary["total"] == round(sum(float(x.split(",")[1]) for x in expected), 2)
    none = create_study(client, protocol_content(tmp_path / "b", **ONE_ROUND))
    r = client.get(f"/api/admin/studies/{none}/export/bonus.csv", headers=ADMIN)
    assert r.status_code == 409 and "bonus_per_point" in r.json()["detail"]


PROLIFIC_EXPORT = """\ufeffSubmission id,Participant id,Status,Started at
s1,60AAA1,RETURNED,2026-12-01
s2,60bbb2,APPROVED,2026-12-01
s3,60ccc3,TIMED-OUT,2026-12-01

"""


def test_the_platforms_statuses_mark_the_participants_they_name(client, clock, tmp_path):
    code = create_study(client, protocol_content(tmp_path, **ONE_ROUND))
    returned = Player(client, code, {"PROLIFIC_PID": "60aaa1", "SESSION_ID": "s"})
    Player(client, code, {"PROLIFIC_PID": "60bbb2", "SESSION_ID": "s"}).finish(clock)
    r = client.post(
        f"/api/admin/studies/{code}/platform-statuses",
        json={"csv": PROLIFIC_EXPORT},
        headers=ADMIN,
    )
    assert r.status_code == 200, r.text
    assert r.json() == {"matched": 2, "unmatched": 1, "statuses": {"RETURNED": 1, "APPROVED": 1}}
    statuses = {
        p["recruitment_id"]: p["platform_status"] for p in monitor(client, code)["participants"]
    }
    assert statuses == {"60aaa1": "RETURNED", "60bbb2": "APPROVED"}
    export = client.get(f"/api/admin/studies/{code}/export/participants.csv", headers=ADMIN).text
    header, *rows = [line.split(",") for line in export.splitlines()]
    mine = [r for r in rows if r[0] == returned.state["participant_id"]]
    assert mine[0][header.index("platform_status")] == "RETURNED"
    for bad, why in (
        ("Submission id,Status\ns1,RETURNED\n", "no participant id column"),
        ("Participant id,State\n60aaa1,RETURNED\n", "no status column"),
        ("Participant id,Status\n60aaa1\n", "row 2 has 1 cells"),
    ):
        r = client.post(
            f"/api/admin/studies/{code}/platform-statuses", json={"csv": bad}, headers=ADMIN
        )
        assert r.status_code == 400 and why in r.json()["detail"], r.text


def test_simulated_participants_are_balanced_among_themselves(client, clock, study):
    def enrol(simulated):
        r = client.post(
            f"/api/studies/{study}/participants",
            json={"consent": True, "url_params": new_person(), "simulated": simulated},
        )
        assert r.status_code == 201
        return r.json()["state"]["participant_id"]

    bots = {enrol(True) for _ in range(6)}
    people = [enrol(False) for _ in range(6)]
    rows = monitor(client, study, include_simulated="true")["participants"]
    orders = {p["participant_id"]: tuple(p["block_order"]) for p in rows}
    assert len({orders[b] for b in bots}) == 6  # every order once among the bots ...
    assert len({orders[p] for p in people}) == 6  # ... and among the people, as if alone


def test_the_archive_readme_says_how_to_install_the_version_that_made_it(client, clock, study):
    import io
    import subprocess
    import zipfile

    from server.version import ROOT

    for _ in range(2):
        Player(client, study).finish(clock)
    r = client.get(f"/api/admin/studies/{study}/archive.zip", headers=ADMIN)
    assert r.status_code == 200, r.text
    with zipfile.ZipFile(io.BytesIO(r.content)) as archive:
        [name] = [n for n in archive.namelist() if n.endswith("README.md")]
        readme = archive.read(name).decode()
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert f"commit `{head}`" in readme
    assert f'pip install "corridor @ git+<the Corridor repository\'s URL>@{head}"' in readme
    assert f"git checkout {head} && pip install ." in readme


def test_a_console_test_that_cannot_reach_the_server_is_logged_not_raised(client, tmp_path, caplog):
    """The console's test run plays over the server's own address; one it cannot reach (here
    TestClient's ``testserver``) is a warning in the server's log, not a thread's traceback."""
    import threading
    import time

    code = create_study(client, protocol_content(tmp_path, **ONE_ROUND))
    caplog.set_level("WARNING", logger="corridor.console")
    r = client.post(
        f"/api/admin/studies/{code}/simulations", json={"participants": 1}, headers=ADMIN
    )
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 30
    while any(t.name == "console-test" for t in threading.enumerate()):
        assert time.monotonic() < deadline, "the test run never ended"
        time.sleep(0.05)
    (record,) = [r for r in caplog.records if r.name == "corridor.console"]
    assert f"the test of study {code}: cannot reach http://testserver" in record.getMessage()
