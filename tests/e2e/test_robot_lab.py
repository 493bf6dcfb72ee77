"""A whole small in-person study over real HTTP: ``corridor serve`` of study_protocol/robot.json
in a child process, ``corridor robot simulate`` driving it (link drops and tracker dropouts
on), the exports checked, and ``corridor analyze glmm`` fitting the two-opponent model."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pandas as pd
import pytest

import corridor
from bots.local import LocalServer
from study_protocol import DEFAULT_PROTOCOL

pytestmark = pytest.mark.slow  # a real server (and a bridge) for the module
PARTICIPANTS, TRIALS = 4, 6


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    protocol = json.loads((Path(DEFAULT_PROTOCOL).parent / "robot.json").read_text())
    folder = tmp_path_factory.mktemp("robot-lab")
    with LocalServer(folder / "server", protocol) as server:
        out = folder / "summary.json"
        code = corridor.main(
            [
                "robot", "simulate", "--url", server.base_url, "--participants",
                str(PARTICIPANTS), "--trials", str(TRIALS), "--admin-token", server.admin_token,
                "--json", str(out), "--export", str(folder / "export"), "--link-drops", "0.15",
                "--dropouts", "0.03", "--seed", "3",
            ]
        )  # fmt: skip
        assert code == 0
        summary = json.loads(out.read_text())
        headers = {"Authorization": f"Bearer {server.admin_token}"}
        summary["served_rounds"] = httpx.get(
            f"{server.base_url}/api/admin/studies/{server.study}/export/rounds.csv",
            headers=headers, timeout=60,
        ).text  # fmt: skip
        summary["default_rounds"] = httpx.get(
            summary["rounds_csv"], headers=headers, timeout=60
        ).text
        yield server, summary, folder / "export"


def test_a_rehearsal_study_of_its_own_leaves_the_served_study_untouched(lab):
    server, summary, _ = lab
    assert summary["study"] != server.study
    assert summary["served_rounds"].count("\n") == 1  # the header only
    # the rehearsal's participants are its data: the default export holds them all
    assert summary["default_rounds"].count("\n") == 1 + PARTICIPANTS * 2 * TRIALS


def test_every_participant_walks_both_policies(lab):
    _, summary, export = lab
    rounds = pd.read_csv(export / "rounds.csv")
    assert summary["participants"] == PARTICIPANTS and summary["trials"] == len(rounds)
    assert len(rounds) == PARTICIPANTS * 2 * TRIALS
    assert set(rounds["opponent"]) == {"pos_te", "neg_te"}
    per = rounds.groupby(["participant_id", "opponent"]).size()
    assert (per == TRIALS).all() and len(per) == 2 * PARTICIPANTS
    assert (rounds.groupby(["participant_id", "opponent"])["round_index"].max() == TRIALS).all()
    # each participant met both policies in one block each, in a counterbalanced order
    orders = rounds.groupby("participant_id").apply(
        lambda r: tuple(r.sort_values("block_order")["opponent"].drop_duplicates())
    )
    assert set(orders) == {("pos_te", "neg_te"), ("neg_te", "pos_te")}
    assert (rounds["success"] == (rounds["own_objective"] == rounds["outcome"])).all()
    assert (rounds["participant_status"] == "finished").all()


def test_link_drops_were_repeated_and_count_for_nothing(lab):
    _, summary, export = lab
    rounds = pd.read_csv(export / "rounds.csv")
    steps = pd.read_csv(export / "turns.csv")
    assert summary["interrupted_attempts"] > 0
    assert rounds["interrupted_attempts"].sum() == summary["interrupted_attempts"]
    interrupted = steps[steps["trial_status"] == "interrupted"]
    assert len(interrupted) > 0 and not set(interrupted["trial_id"]) & set(rounds["trial_id"])
    # every counted trial has its five decisions, the participant's row level with the robot's
    counted = steps[steps["trial_id"].isin(rounds["trial_id"])]
    assert len(counted) == 5 * len(rounds)
    assert (counted["ideal_participant_y"] == 10 - counted["turn_index"]).all()
    assert (counted["opponent_y_before"] == counted["turn_index"]).all()


def test_the_tracker_dropouts_were_held_and_the_track_kept(lab):
    _, summary, export = lab
    track = pd.read_csv(export / "track.csv")
    rounds = pd.read_csv(export / "rounds.csv")
    assert summary["held_positions"] == rounds["held_positions"].sum() > 0
    # a counted trial's holds: its streamed ones, and any decision made on a held position
    counted = track[track["trial_id"].isin(rounds["trial_id"])]
    assert 0 < counted["held"].sum() <= summary["held_positions"]
    assert track["human_x_m"].isna().sum() == track["held"].sum()


def test_surveys_after_each_policy(lab):
    _, _, export = lab
    surveys = pd.read_csv(export / "surveys.csv")
    assert len(surveys) == PARTICIPANTS * 2 * 5
    assert set(surveys["opponent"]) == {"pos_te", "neg_te"}


def test_the_glmm_fits_the_two_opponent_design(lab, capsys):
    _, _, export = lab
    capsys.readouterr()
    assert corridor.main(["analyze", "glmm", "--rounds", str(export / "rounds.csv")]) == 0
    text = capsys.readouterr().out
    assert "neg_te - pos_te" in text
    assert text.count("neg_te - pos_te") >= 2  # collaboration and competition
