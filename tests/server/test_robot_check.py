"""``corridor check`` on a robot study: its blocks hold trials, not rounds. A sound session
passes (interrupted attempts and the trial running included); each kind of wrong row is an
error (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest
from sqlalchemy import text

from server.services.integrity import check
from tests.server.conftest import create_study
from tests.server.robot_helpers import Lab, robot_protocol


@pytest.fixture
def lab(client, tmp_path):
    lab = Lab(client, create_study(client, robot_protocol(tmp_path / "protocol")))
    lab.run_trial()
    cut = lab.next_trial()
    lab.start(cut)
    lab.walk(cut, stop=2)
    lab.admin("POST", f"/trials/{cut['id']}/interrupt")
    lab.run_trial()  # its repeat
    running = lab.next_trial()
    lab.start(running)
    lab.walk(running, stop=1)
    return lab


def _report(app):
    with app.state.sessions() as session:
        return check(session)


def test_a_sound_robot_session_passes(app, lab):
    report = _report(app)
    assert report.ok, report.to_text()
    assert (report.trials, report.rounds) == (4, 0)
    assert "4 robot trials" in report.to_text()


@pytest.mark.parametrize(
    ("tamper", "error"),
    [
        ("UPDATE blocks SET participant_score = participant_score + 1 WHERE position = 1",
         "its trials add up to"),
        ("UPDATE blocks SET rounds_played = 3 WHERE position = 1", "3 trials counted, 2 ended"),
        ("DELETE FROM robot_steps WHERE step = 4 AND trial_id = "
         "(SELECT min(id) FROM robot_trials)", "ended with 4 of 5 decisions"),
        ("UPDATE robot_trials SET participant_success = NOT participant_success"
         " WHERE id = (SELECT min(id) FROM robot_trials)", "success does not follow"),
        ("UPDATE robot_trials SET status = 'ended' WHERE status = 'interrupted'",
         "not numbered 1, 2, ... once each"),
        ("UPDATE robot_trials SET status = 'running' WHERE id = (SELECT min(id) FROM robot_trials)",
         "running, and not the trial being run"),
    ],
)  # fmt: skip
def test_a_wrong_robot_row_is_an_error(app, lab, tamper, error):
    with app.state.engine.begin() as connection:
        connection.execute(text(tamper))
    report = _report(app)
    assert not report.ok and any(error in e for e in report.errors), report.to_text()
