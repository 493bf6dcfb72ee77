"""A restart is not the participant's timeout: the turn open when the server stopped reopens in
full; what expired while it was up stays the participant's timeout (services.restarts)."""

from __future__ import annotations

import csv
import io
from datetime import timedelta

from server.models import ServerHeartbeat
from server.services.restarts import reopen_interrupted_turns
from tests.server.conftest import ADMIN, Player


def restart(app, stopped, now, start_id="start-2") -> int:
    """As ``corridor serve`` coming back at ``now`` after a stop at ``stopped``."""
    with app.state.sessions() as session:
        row = session.get(ServerHeartbeat, 1)
        row.alive_at, row.start_id = stopped, "start-1"
        return reopen_interrupted_turns(session, app.state.pool, now, start_id)


def turns(client, study):
    text = client.get(f"/api/admin/studies/{study}/export/turns.csv", headers=ADMIN).text
    return list(csv.DictReader(io.StringIO(text)))


def test_the_turn_open_at_a_stop_reopens_in_full(app, client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    player.move("left")  # turn 1 played; turn 2 opens now, deadline in 5 s
    clock.advance(2)
    stopped = clock.now
    clock.advance(60)  # down for a minute: turn 2's deadline passed meanwhile
    assert restart(app, stopped, clock.now) == 1
    game = player.refresh()["game"]
    assert (game["turn"], game["seconds_left"]) == (2, 5.0)
    clock.advance(4.5)
    player.move("right")  # in time: 4.5 s into the reopened turn
    second = turns(client, study)[1]
    assert (second["participant_action"], second["timed_out"]) == ("right", "0")
    assert second["reopened_after_restart"] == "1"
    assert turns(client, study)[0]["reopened_after_restart"] == "0"


def test_what_expired_while_the_server_was_up_stays_a_timeout(app, client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()  # turn 1 opens now; the participant goes away
    opened = clock.now
    stopped = opened + timedelta(seconds=12)  # turns 1 and 2 expired while the server was up
    clock.advance(100)
    assert restart(app, stopped, clock.now) == 1
    clock.advance(1)
    assert player.refresh()["game"]["turn"] == 3
    player.move("left")  # the reopened turn 3
    rows = turns(client, study)
    assert [(r["turn_index"], r["timed_out"], r["reopened_after_restart"]) for r in rows] == [
        ("1", "1", "0"),
        ("2", "1", "0"),
        ("3", "0", "1"),
    ]
    assert rows[0]["resolved_at"] == (opened + timedelta(seconds=5.3)).isoformat()


def test_only_the_first_worker_of_a_start_reopens(app, client, study, clock):
    player = Player(client, study)
    player.to_play()
    player.start()
    stopped = clock.now
    clock.advance(30)
    assert restart(app, stopped, clock.now, start_id="s") == 1
    clock.advance(3)
    with app.state.sessions() as session:  # the second worker of the same start
        assert reopen_interrupted_turns(session, app.state.pool, clock.now, "s") == 0
    assert player.refresh()["game"]["seconds_left"] == 2.0  # not reopened again
