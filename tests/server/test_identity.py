"""Who can be whom, and what leaves the server: one test (or more) per point, each failing when
its protection goes. On SQLite and PostgreSQL where the database is involved (the ``client``
fixture runs on both)."""

from __future__ import annotations

import csv
import io
import json
import os
import stat
import zipfile
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from agents.qtable import sha256_of
from server.app import create_app
from server.keys import ServerKey
from server.models import EnrolmentLimit, Study
from server.play.views import PREVIEW_CODE
from server.services import ratelimit
from server.services.export import IDENTIFYING
from server.services.participants import normalise_id
from server.services.studies import PREVIEW_LIFETIME
from server.settings import Settings
from study_protocol.schema import Protocol
from tests.conftest import ADMIN_TOKEN, make_artefacts
from tests.server.conftest import ADMIN, ONE_ROUND, Player, create_study, protocol_content


def enrol(client, code, params, expect, **body):
    r = client.post(
        f"/api/studies/{code}/participants",
        json={"consent": True, "url_params": params, **body},
    )
    assert r.status_code == expect, r.text
    return r.json()


# --- Study validity ----------------------------------------------------------------------------


def study_protocol(client, code):
    """The study's protocol, as the server parsed it."""
    saved = client.get(f"/api/admin/studies/{code}/protocol.json", headers=ADMIN).json()
    return Protocol.model_validate(saved)


def later_texts(protocol) -> list[str]:
    """Every text of the protocol that a participant meets after the consent page, as shown."""
    t = protocol.shown_texts
    texts = [t.instructions, t.practice_done, t.block_start, t.idle_prompt, t.debrief]
    texts += [t.opponent_success, t.opponent_failure]
    texts += [i.text for i in protocol.survey.items]
    texts += [protocol.survey.scale_min_label, protocol.survey.scale_max_label]
    return texts + list(protocol.demographics.genders)


def test_the_public_study_answer_holds_no_later_page_text(client, study):
    protocol = study_protocol(client, study)
    public = client.get(f"/api/studies/{study}").json()
    assert public["consent"] == protocol.shown_texts.consent
    body = json.dumps(public)
    for text in later_texts(protocol):
        assert text not in body and json.dumps(text)[1:-1] not in body, text


def test_each_page_text_reaches_the_participant_only_at_that_page(client, study, clock):
    debrief = study_protocol(client, study).shown_texts.debrief
    player = Player(client, study)
    assert player.state["page"]["kind"] == "demographics"
    seen = []
    while player.state["stage"] != "debrief":
        assert debrief not in json.dumps(player.state), player.state["stage"]
        seen.append(player.state["stage"])
        if player.state["stage"] == "demographics":
            player.to_play()
        elif player.state["stage"] == "play":
            assert player.state["page"] is None
            player.play_block(clock)
        else:
            assert player.state["page"]["kind"] == "survey"
            player.survey()
    assert player.state["page"] == {"kind": "debrief", "debrief": debrief}
    assert "survey" in seen and "play" in seen


def test_the_game_prompts_come_with_the_game(client, study, clock):
    protocol = study_protocol(client, study)
    player = Player(client, study)
    player.to_play()
    assert player.state["game"]["prompt"] == "First, a few practice rounds that do not count."
    player.play_block(clock)
    assert player.state["game"]["prompt"] == protocol.shown_texts.practice_done
    player.start()
    assert player.state["game"]["prompt"] is None  # nothing extra with every move


# --- Identity ----------------------------------------------------------------------------------


def test_a_finished_id_alone_gets_neither_code_nor_token(client, tmp_path, clock):
    code = create_study(client, protocol_content(tmp_path, **ONE_ROUND))
    person = {"PROLIFIC_PID": "done-1", "SESSION_ID": "sess-9"}
    player = Player(client, code, person)
    player.finish(clock)
    refused = enrol(client, code, {"PROLIFIC_PID": "done-1"}, 409)
    assert "already completed" in refused["detail"]
    assert player.state["participant_id"] not in refused["detail"]
    assert "DONE-123" not in json.dumps(refused)
    # The finisher who lost the redirect, back through the platform's link: the codes again.
    back = enrol(client, code, person, 200)
    assert back["state"]["completion"]["code"] == "DONE-123"
    assert back["state"]["participant_id"] == player.state["participant_id"]
    monitor = client.get(f"/api/admin/studies/{code}/monitor", headers=ADMIN).json()
    assert monitor["refusals"]["counts"]["finished"] == 1


@pytest.mark.parametrize("again", ["pidd", "  PIDD ", "ＰＩＤＤ", "PIDD"])
def test_an_id_in_another_case_or_form_is_the_same_person(client, study, again):
    player = Player(client, study, {"PROLIFIC_PID": "pidD", "SESSION_ID": "s-1"})
    back = enrol(client, study, {"PROLIFIC_PID": again, "SESSION_ID": "s-1"}, 200)
    assert back["token"] == player.token
    enrol(client, study, {"PROLIFIC_PID": again}, 409)  # and the same person needs the session


def test_a_withdrawn_id_in_another_case_is_refused(client, study):
    gone = Player(client, study, {"PROLIFIC_PID": "Gone-Person"})
    pid = gone.state["participant_id"]
    client.delete(f"/api/admin/studies/{study}/participants/{pid}", headers=ADMIN)
    refused = enrol(client, study, {"PROLIFIC_PID": "gone-person"}, 409)
    assert "withdrawn" in refused["detail"]


def test_ids_are_normalised_as_unicode_case_and_space():
    assert normalise_id(" AbC ") == normalise_id("abc") == normalise_id("ＡＢＣ") == "abc"
    assert normalise_id("Straße") == normalise_id("STRASSE")
    assert normalise_id("a b") != normalise_id("ab")


def test_the_default_protocol_requires_the_id_and_names_the_session(client, study):
    refused = enrol(client, study, {}, 400)
    assert "PROLIFIC_PID" in refused["detail"]
    refused = enrol(client, study, {"STUDY_ID": "x"}, 400)
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert monitor["refusals"]["counts"]["missing_id"] == 2


def test_the_platforms_unfilled_placeholder_is_no_id(client, study):
    refused = enrol(client, study, {"PROLIFIC_PID": "{{%PROLIFIC_PID%}}"}, 400)
    assert "placeholder" in refused["detail"]


def test_a_preview_needs_no_recruitment_id(client, tmp_path):
    r = client.post(
        "/api/admin/previews", json={"protocol": protocol_content(tmp_path)}, headers=ADMIN
    )
    enrol(client, r.json()["code"], {}, 201)


# --- What is kept, and where -------------------------------------------------------------------


def test_the_keys_are_not_in_the_database(client, study, rows, app):
    Player(client, study)
    ((salt, in_database),) = rows(select(Study.token_key, Study.key_in_database))
    assert not in_database
    ((address_sha256,),) = rows(select(EnrolmentLimit.address_sha256))
    # What a copy of the database gives: the salt. HMAC with it finds no row, the server's
    # secret (outside the database) does.
    stolen = ServerKey(bytes(32))
    study_row = type("S", (), {"token_key": salt, "key_in_database": True})
    assert stolen.keyed_hash(study_row, "address", "testclient") != address_sha256
    keys = app.state.keys
    real = type("S", (), {"token_key": salt, "key_in_database": False})
    assert keys.keyed_hash(real, "address", "testclient") == address_sha256


def test_a_key_file_is_made_once_for_the_owner_alone(tmp_path, monkeypatch):
    monkeypatch.delenv("CORRIDOR_SECRET_KEY_FILE")
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    settings = Settings(database_url=url, admin_token=ADMIN_TOKEN)
    assert settings.key_file() == tmp_path / "study.sqlite.key"
    first = create_app(settings)
    mode = stat.S_IMODE(os.stat(tmp_path / "study.sqlite.key").st_mode)
    assert mode == 0o600
    for name in ("study.sqlite", "study.sqlite-wal", "study.sqlite-shm"):
        with first.state.engine.connect():
            assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o600, name
    again = create_app(settings)
    probe = type("S", (), {"token_key": "ab", "key_in_database": False})
    assert first.state.keys.derive_token(probe, "p1") == again.state.keys.derive_token(probe, "p1")
    assert Settings(database_url="postgresql://x/y").key_file().name == "corridor.key"
    for app in (first, again):
        app.state.engine.dispose()


def test_a_backup_is_for_the_owner_alone(tmp_path, client, study):
    import corridor

    copy = tmp_path / "copy.sqlite"
    url = str(client.app.state.engine.url)
    if not url.startswith("sqlite"):
        pytest.skip("pg_dump's file: the same private_file before it writes")
    assert corridor.main(["backup", str(copy), "--db", url]) == 0
    assert stat.S_IMODE(os.stat(copy).st_mode) == 0o600


def test_rate_limit_rows_go_once_their_window_has_passed(client, study, clock, rows, app):
    with app.state.sessions() as session:
        study_id = session.scalar(select(Study.id))
        session.add(
            EnrolmentLimit(
                study_id=study_id, address_sha256="x" * 64, window_start=clock(), count=1
            )
        )
        session.commit()
    Player(client, study)
    assert len(rows(select(EnrolmentLimit.address_sha256))) == 2
    clock.advance(61)
    pid = Player(client, study).state["participant_id"]  # the old windows go
    assert [r[0] != "x" * 64 for r in rows(select(EnrolmentLimit.address_sha256))] == [True]
    clock.advance(61)
    client.delete(f"/api/admin/studies/{study}/participants/{pid}", headers=ADMIN)
    assert rows(select(EnrolmentLimit.address_sha256)) == []  # a withdrawal sweeps them too


@pytest.mark.parametrize(
    ("host", "counted"),
    [
        ("203.0.113.7", "203.0.113.7"),
        ("2001:db8:1:2:aaaa::1", "2001:db8:1:2::/64"),
        ("2001:db8:1:2:bbbb:cccc:dddd:eeee", "2001:db8:1:2::/64"),
        ("::ffff:203.0.113.7", "203.0.113.7"),
        ("testclient", "testclient"),
    ],
)
def test_ipv6_clients_are_counted_per_64(host, counted):
    assert ratelimit.client_network(host) == counted


def test_previews_are_purged_at_start_and_show_a_placeholder_code(client, tmp_path, clock, rows):
    protocol = protocol_content(tmp_path, **ONE_ROUND)
    code = client.post("/api/admin/previews", json={"protocol": protocol}, headers=ADMIN).json()
    player = Player(client, code["code"])
    player.finish(clock)
    assert player.state["completion"]["code"] == PREVIEW_CODE
    assert "DONE-123" not in json.dumps(player.state)
    clock.advance((PREVIEW_LIFETIME + timedelta(minutes=1)).total_seconds())
    refused = enrol(client, code["code"], {}, 409)  # a link passed around: expired
    assert "expired" in refused["detail"]
    # The test's clock is weeks behind the real one: a new server start finds it old.
    url = str(client.app.state.engine.url.render_as_string(hide_password=False))
    again = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    again.state.engine.dispose()
    assert rows("select count(*) from studies where preview") == [(0,)]
    assert rows("select count(*) from participants") == [(0,)]


@pytest.fixture
def archived(client, tmp_path, clock):
    """A study with one finished participant and one still playing (with their ids)."""
    code = create_study(client, protocol_content(tmp_path, **ONE_ROUND))
    done = Player(client, code, {"PROLIFIC_PID": "finisher-pid", "SESSION_ID": "sess-f"})
    done.finish(clock)
    playing = Player(client, code, {"PROLIFIC_PID": "player-pid", "SESSION_ID": "sess-p"})
    playing.to_play()
    return code, done.state["participant_id"], playing.state["participant_id"]


def _archive(client, code, query=""):
    r = client.get(f"/api/admin/studies/{code}/archive.zip{query}", headers=ADMIN)
    assert r.status_code == 200, r.text
    archive = zipfile.ZipFile(io.BytesIO(r.content))
    return {n.split("/", 1)[1]: archive.read(n).decode() for n in archive.namelist()}


def test_the_default_archive_is_de_identified(client, archived):
    code, done, playing = archived
    files = _archive(client, code)
    everything = "".join(files.values())
    for secret in ("finisher-pid", "player-pid", "sess-f", "sess-p", "testclient"):
        assert secret not in everything, secret
    (row,) = csv.DictReader(io.StringIO(files["participants.csv"]))
    assert row["participant_id"] == done and not set(IDENTIFYING) & set(row)
    assert playing not in everything  # only the participants the report is about
    assert "No recruitment id" in files["README.md"]


def test_the_archive_holds_identifiers_only_when_asked(client, archived):
    code, done, playing = archived
    files = _archive(client, code, "?identifiers=true&include_unfinished=true")
    rows = {r["participant_id"]: r for r in csv.DictReader(io.StringIO(files["participants.csv"]))}
    assert rows[done]["prolific_pid"] == "finisher-pid" and playing in rows
    assert "Identifiers" in files["README.md"]


# --- Bad input -----------------------------------------------------------------------------------


@pytest.fixture
def guarded(db_url, clock, tmp_path):
    """An app whose artefacts folder is its own (not the tests' temporary folder)."""
    folder = tmp_path / "artefacts"
    files = make_artefacts(folder, seeds=1)
    settings = Settings(database_url=db_url, admin_token=ADMIN_TOKEN, artefacts_dir=folder)
    app = create_app(settings)
    app.state.clock = clock
    with TestClient(app) as client:
        yield client, folder, files
    app.state.engine.dispose()


@pytest.mark.parametrize(
    "reference",
    ["/etc/shadow", "/etc", "/proc/self/environ", "file:///etc/passwd", "a\u0000b", "../x.npz"],
)
def test_an_artefact_outside_the_folder_is_refused_naming_nothing(guarded, tmp_path, reference):
    client, _, _ = guarded
    outside = tmp_path / "outside"
    make_artefacts(outside, seeds=1)  # a real artefact, but not in the folder
    for ref in (reference, str(outside / "non_te-0.npz")):
        protocol = {"name": "x", "blocks": {"opponents": ["non_te"]}}
        protocol["opponents"] = {"non_te": {"artefacts": [ref]}}
        for route in ("/api/admin/studies", "/api/admin/previews"):
            r = client.post(route, json={"protocol": protocol}, headers=ADMIN)
            assert r.status_code == 400, r.text
            detail = r.json()["detail"]
            for told in (ref, "etc", "proc", "pickled", "exist", str(tmp_path), os.getcwd()):
                assert told not in detail, (ref, told, detail)


def test_artefacts_in_the_folder_or_by_known_hash_are_taken(guarded):
    client, folder, files = guarded
    protocol = {"name": "x", "blocks": {"opponents": ["non_te"]}}
    protocol["opponents"] = {"non_te": {"artefacts": [files["non_te"][0]]}}
    first = client.post("/api/admin/studies", json={"protocol": protocol}, headers=ADMIN)
    assert first.status_code == 201, first.text
    # Not shipped, but served by a study here: its hash names it (the console's "new study
    # from this one" of a study whose protocol file named files).
    protocol["opponents"] = {"non_te": {"artefacts": [sha256_of(folder / "non_te-0.npz")]}}
    again = client.post("/api/admin/studies", json={"protocol": protocol}, headers=ADMIN)
    assert again.status_code == 201, again.text
    unknown = {"non_te": {"artefacts": ["0" * 64]}}
    r = client.post("/api/admin/studies", json={"protocol": {**protocol, "opponents": unknown}},
                    headers=ADMIN)  # fmt: skip
    assert r.status_code == 400


@pytest.mark.parametrize(
    "params",
    [
        {"x" * 200_000: "a"},
        {"PROLIFIC_PID": "a\u0000b"},
        {"a\u0000b": "x"},
        {"has space": "x"},
        {"PROLIFIC_PID": "y" * 201},
    ],
)
def test_url_params_are_bounded_and_free_of_nul(client, study, params, rows):
    r = client.post(
        f"/api/studies/{study}/participants", json={"consent": True, "url_params": params}
    )
    assert r.status_code == 422 and "url_params" in r.json()["detail"]
    assert rows("select count(*) from participants") == [(0,)]


def test_a_gender_option_the_participant_could_not_send_is_refused_in_the_protocol(client):
    protocol = {"name": "x", "demographics": {"genders": ["Female", "g" * 65]}}
    r = client.post("/api/admin/protocols/check", json={"protocol": protocol}, headers=ADMIN)
    (problem,) = r.json()["problems"]
    assert problem["field"] == "demographics.genders.1"
    ok = {"name": "x", "demographics": {"genders": ["g" * 64]}}
    r = client.post("/api/admin/protocols/check", json={"protocol": ok}, headers=ADMIN)
    assert r.json()["problems"] == []


def test_malformed_json_to_an_admin_route_without_the_token_is_a_401(client):
    for headers in ({}, {"Authorization": "Bearer wrong-token"}):
        r = client.post(
            "/api/admin/studies",
            content=b"{not json",
            headers={**headers, "Content-Type": "application/json"},
        )
        assert r.status_code == 401, r.text


def test_wrong_admin_tokens_are_logged_and_throttled(db_url, caplog):
    app = create_app(Settings(database_url=db_url, admin_token=ADMIN_TOKEN, admin_token_failures=3))
    wrong = {"Authorization": "Bearer not-the-token"}
    with TestClient(app) as client, caplog.at_level("WARNING", logger="corridor"):
        statuses = [client.get("/api/admin/studies", headers=wrong).status_code for _ in range(5)]
        assert statuses == [401, 401, 401, 429, 429]
        throttled = client.get("/api/admin/studies", headers=ADMIN)  # even the right one waits
        assert throttled.status_code == 429 and int(throttled.headers["retry-after"]) > 0
    assert sum("refused" in r.getMessage() for r in caplog.records) == 3
    assert "testclient" in caplog.records[0].getMessage()
    app.state.engine.dispose()


def test_a_short_admin_token_is_refused_at_start(tmp_path, monkeypatch, capsys):
    import corridor

    monkeypatch.setenv("CORRIDOR_ADMIN_TOKEN", "short")
    with pytest.raises(SystemExit) as stop:
        corridor.main(["serve", "--db", f"sqlite:///{tmp_path / 'x.sqlite'}"])
    assert stop.value.code == 2
    assert "at least 16 characters" in capsys.readouterr().err
