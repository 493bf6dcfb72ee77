"""The experimenter's API: token, studies from protocols, monitor, withdrawal."""

from __future__ import annotations

import re
from contextlib import contextmanager

from sqlalchemy import Engine, event

from server.models import Base
from server.services.export import EXPORTS
from tests.server.conftest import ADMIN, Player

#: The tables a withdrawal deletes from, as ``rows_deleted`` counts them.
ERASED = ("turns", "rounds", "survey_responses", "blocks", "participants")
#: ... and those of an in-person robot session (none for a web participant).
ROBOT_ERASED = ("robot_track", "robot_steps", "robot_trials", "robot_sessions")
#: ... and a human block's lobby entries and seats in pairs (none without a human block).
PAIR_ERASED = ("lobby_entries", "pair_seats", "partner_ids")


@contextmanager
def statements():
    """The SQL statements every engine runs meanwhile."""
    seen: list[str] = []

    def note(_conn, _cursor, statement, *_args):
        seen.append(statement)

    event.listen(Engine, "before_cursor_execute", note)
    try:
        yield seen
    finally:
        event.remove(Engine, "before_cursor_execute", note)


def test_the_admin_area_needs_the_token(client, study):
    for headers in ({}, {"Authorization": "Bearer wrong"}):
        r = client.get("/api/admin/studies", headers=headers)
        assert r.status_code == 401 and "experimenter token" in r.json()["detail"]
        assert (
            client.get(f"/api/admin/studies/{study}/export/rounds.csv", headers=headers).status_code
            == 401
        )


def test_a_study_records_its_protocol_hash_and_gives_a_participant_link(client, study):
    (s,) = client.get("/api/admin/studies", headers=ADMIN).json()
    assert s["code"] == study and len(s["protocol_sha256"]) == 64
    # Ready to paste into Prolific, which fills in the ids it passes.
    assert s["participant_link"].endswith(
        f"/?study={study}&PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&SESSION_ID={{{{%SESSION_ID%}}}}"
    )
    assert {k: len(v) for k, v in s["artefacts"].items()} == {"non_te": 2, "pos_te": 2, "neg_te": 2}


def test_a_bad_protocol_is_refused_with_the_reason(client):
    r = client.post(
        "/api/admin/studies",
        json={"protocol": {"name": "x", "blocks": {"rounds": 0}}},
        headers=ADMIN,
    )
    assert r.status_code == 400 and "blocks.rounds" in r.json()["detail"]
    r = client.post(
        "/api/admin/studies",
        json={
            "protocol": {
                "name": "x",
                "blocks": {"opponents": ["non_te"]},
                "opponents": {"non_te": {"artefacts": ["missing.npz"]}},
            }
        },
        headers=ADMIN,
    )
    assert r.status_code == 400 and "not one this server can serve" in r.json()["detail"]


def test_the_monitor_shows_progress_timeouts_and_success(client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice
    player.start()
    for _ in range(5):
        player.move("left")
    clock.advance(1.0 + 5.3)  # round 2 opens, its first turn times out
    m = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    (p,) = m["participants"]
    assert p["stage"] == "play" and p["current_block"] == 1
    practice, first = p["blocks"][0], p["blocks"][1]
    assert practice["rounds_played"] == 2 and practice["opponent"] == "random"
    assert first["rounds_played"] == 1 and first["success_rate"] in (0.0, 1.0)
    assert m["success_by_opponent"][first["opponent"]] == first["success_rate"]
    # The monitor resolved the expired turn (a lazy check): it is in the data now.
    assert (
        client.get(f"/api/admin/studies/{study}/export/turns.csv", headers=ADMIN).text.count("\n")
        == 1 + 10 + 5 + 1
    )


def test_the_monitors_work_does_not_grow_with_the_rounds_played(client, study, clock):
    """Block counters, not a scan of the rounds: the same statements after 1 round as after 3,
    and the rounds and turns are read only through the index of open turns."""
    player = Player(client, study)
    player.to_play()
    player.play_block(clock)  # practice
    player.start()

    def play_round():
        for _ in range(5):
            player.move("left")
        clock.advance(player.state["game"]["opens_in"] or 0)
        player.refresh()

    def monitor():
        with statements() as seen:
            m = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
        return m["participants"][0]["blocks"][1]["rounds_played"], seen

    play_round()
    played, first = monitor()
    for _ in range(2):
        play_round()
    later_played, later = monitor()
    assert (played, later_played) == (1, 3)
    assert later == first
    scans = [s for s in later if re.search(r"\b(FROM|JOIN) (rounds|turns)\b", s)]
    assert scans and all("turns.resolved_at IS NULL" in s for s in scans), scans


def _tables(rows) -> dict[str, list[tuple]]:
    """Every row of every table, and of the views analysis reads."""
    found = {}
    for table in Base.metadata.sorted_tables:
        key = ", ".join(c.name for c in table.primary_key.columns)
        found[table.name] = rows(f"select * from {table.name} order by {key}")
    for view in ("round_export", "survey_export"):
        found[view] = sorted(rows(f"select * from {view}"))
    return found


def _exports(client, study) -> dict[str, list[str]]:
    return {
        kind: client.get(
            f"/api/admin/studies/{study}/export/{kind}.csv", headers=ADMIN
        ).text.splitlines()
        for kind in EXPORTS
    }


def test_withdrawal_deletes_every_row_and_logs_it(client, study, clock, rows):
    """A participant who played a study block, answered its survey and is in the next block's
    open turn leaves nothing in any table, view or export; the other is untouched."""
    keep, gone = Player(client, study), Player(client, study)
    for player in (keep, gone):
        player.to_play()
        player.play_block(clock)  # practice
        player.play_block(clock)  # block 1
        player.survey(4)
    gone.start()
    gone.move("right")  # block 2, turn 2 of round 1 open
    pid = gone.state["participant_id"]
    ((who,),) = rows("select id from participants where public_id = :p", p=pid)
    blocks = {b for (b,) in rows("select id from blocks where participant_id = :w", w=who)}
    rounds = {r for (r,) in rows("select r.id from rounds r join blocks b on b.id = r.block_id "
                                 "where b.participant_id = :w", w=who)}  # fmt: skip
    theirs = {  # table: does a row belong to the participant (rows as ``select *`` gives them)
        "participants": lambda r: r[0] == who,
        "blocks": lambda r: r[0] in blocks,
        "rounds": lambda r: r[0] in rounds,
        "turns": lambda r: r[1] in rounds,
        "survey_responses": lambda r: r[1] == who,
        "round_export": lambda r: pid in r,
        "survey_export": lambda r: pid in r,
    }
    before, exported = _tables(rows), _exports(client, study)
    counts = {t: sum(map(theirs[t], before[t])) for t in theirs}
    assert min(counts.values()) > 0 and counts["turns"] == 5 * (2 + 4) + 2
    assert all(any(pid in line for line in lines) for lines in exported.values())

    r = client.request(
        "DELETE",
        f"/api/admin/studies/{study}/participants/{pid}",
        json={"reason": "asked by email"},
        headers=ADMIN,
    )
    assert r.status_code == 200, r.text
    assert r.json()["rows_deleted"] == {
        **dict.fromkeys((*ROBOT_ERASED, *PAIR_ERASED, "opponent_switches"), 0),
        **{t: counts[t] for t in ERASED},
    }
    after = _tables(rows)
    log = after.pop("withdrawals")
    assert before.pop("withdrawals") == [] and len(log) == 1
    assert after == {
        t: [r for r in v if not theirs.get(t, lambda _: False)(r)] for t, v in before.items()
    }
    assert _exports(client, study) == {
        kind: [line for line in lines if pid not in line] for kind, lines in exported.items()
    }
    monitor = client.get(f"/api/admin/studies/{study}/monitor", headers=ADMIN).json()
    assert [p["participant_id"] for p in monitor["participants"]] == [keep.state["participant_id"]]
    (logged,) = client.get(f"/api/admin/studies/{study}/withdrawals", headers=ADMIN).json()
    assert logged["participant_public_id"] == pid and logged["reason"] == "asked by email"
    assert client.get("/api/participant", headers=gone.headers).status_code == 401
    assert (
        client.delete(f"/api/admin/studies/{study}/participants/{pid}", headers=ADMIN).status_code
        == 404
    )
