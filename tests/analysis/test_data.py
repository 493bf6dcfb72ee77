"""Loading and validating exports: every problem a user can fix is named."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.data import (
    OPPONENTS,
    DataError,
    load_from_db,
    load_rounds,
    load_surveys,
    validate_rounds,
)
from analysis.synthetic import synthetic_rounds, synthetic_surveys


@pytest.fixture
def rounds():
    return synthetic_rounds(6, 8, seed=3)


def test_valid_export_keeps_the_spec_columns_in_r_level_order(rounds, tmp_path):
    rounds["opponent_artefact_sha256"] = "abc"  # extra export columns are ignored
    path = tmp_path / "rounds.csv"
    rounds.to_csv(path, index=False)
    loaded = load_rounds(path)
    assert "opponent_artefact_sha256" not in loaded.columns
    assert tuple(loaded["opponent"].cat.categories) == OPPONENTS
    assert loaded["success"].dtype == "int64"
    assert len(loaded) == len(rounds)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: f.drop(columns=["success", "condition"]), "lacks the column"),
        (lambda f: f.assign(opponent="robot"), "unknown opponent level"),
        (lambda f: f.assign(condition="coop"), "unknown condition level"),
        (lambda f: f.assign(block_order=7), "block_order must hold 1..6"),
        (lambda f: f.assign(success=2), "success must hold 0..1"),
        (lambda f: f.assign(success=f["success"].where(f.index > 0)), "empty value"),
        (lambda f: f.iloc[:0], "holds no rows"),
    ],
)
def test_bad_rounds_are_named(rounds, change, message):
    with pytest.raises(DataError, match=message):
        validate_rounds(change(rounds))


def test_rounds_of_human_partners_keep_their_partner_columns(rounds):
    """A study with human blocks (SPEC section 7): "human" is an opponent level, first in R's
    order, only where a round has it; partner_id and partner_kind are kept, blank where an agent
    sat across; an unknown partner kind is named."""
    assert "human" not in validate_rounds(rounds)["opponent"].cat.categories
    paired = rounds.assign(partner_id=None, partner_kind="agent")
    paired.loc[paired.index[:8], ["opponent", "partner_id", "partner_kind"]] = ["human", 7, "human"]
    loaded = validate_rounds(paired)
    assert tuple(loaded["opponent"].cat.categories) == ("human", *OPPONENTS)
    assert loaded["partner_id"].iloc[0] == "7" and pd.isna(loaded["partner_id"].iloc[-1])
    assert list(loaded["partner_kind"].cat.categories) == ["agent", "agent_fallback", "human"]
    with pytest.raises(DataError, match=r"unknown partner_kind level.*'robot'"):
        validate_rounds(paired.assign(partner_kind="robot"))


def test_missing_and_unreadable_files_are_named(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_rounds(tmp_path / "absent.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DataError, match="not a readable CSV"):
        load_rounds(empty)


def test_survey_responses_must_be_on_the_five_point_scale(rounds, tmp_path):
    surveys = synthetic_surveys(rounds, seed=1)
    path = tmp_path / "surveys.csv"
    surveys.assign(response=surveys["response"].where(surveys.index > 0, 6)).to_csv(
        path, index=False
    )
    with pytest.raises(DataError, match=r"response must hold 1\.\.5"):
        load_surveys(path)
    surveys.assign(item=surveys["item"].where(surveys.index > 0, " ")).to_csv(path, index=False)
    with pytest.raises(DataError, match="empty item key"):
        load_surveys(path)


def test_a_blank_survey_response_is_a_missing_answer_not_an_error(rounds, tmp_path):
    """An empty cell (or one of spaces) is an item left unanswered: that row goes, the rest stay;
    a file of blanks only has nothing to analyse and says so. Other missing cells still refuse."""
    surveys = synthetic_surveys(rounds, seed=1)
    path = tmp_path / "surveys.csv"
    blank = surveys["response"].astype(object)
    blank[[2, 5]] = ["", "  "]
    surveys.assign(response=blank).to_csv(path, index=False)
    loaded = load_surveys(path)
    assert len(loaded) == len(surveys) - 2
    kept = surveys.drop(index=[2, 5]).reset_index(drop=True)
    assert (loaded["response"].to_numpy() == kept["response"].to_numpy()).all()
    surveys.assign(response="").to_csv(path, index=False)
    with pytest.raises(DataError, match="every response is blank"):
        load_surveys(path)
    surveys.assign(item=surveys["item"].where(surveys.index != 3)).to_csv(path, index=False)
    with pytest.raises(DataError, match="item"):
        load_surveys(path)


def test_database_without_export_tables_says_it_is_not_supported_yet(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    with pytest.raises(DataError, match="not supported until the study database exists"):
        load_from_db(url)


@pytest.mark.parametrize(
    ("url", "message"),
    [("notaurl", "ArgumentError"), ("postgresql+nosuchdriver://u@127.0.0.1:1/x", "cannot read")],
)
def test_unusable_database_urls_are_named(url, message):
    with pytest.raises(DataError, match=message):
        load_from_db(url)


def test_database_export_tables_are_read_and_validated(rounds, tmp_path):
    import sqlalchemy

    url = f"sqlite:///{tmp_path / 'study.sqlite'}"
    engine = sqlalchemy.create_engine(url)
    rounds.to_sql("round_export", engine, index=False)
    synthetic_surveys(rounds, seed=2).to_sql("survey_export", engine, index=False)
    engine.dispose()
    loaded, surveys = load_from_db(url)
    pd.testing.assert_frame_equal(loaded, validate_rounds(rounds))
    assert len(surveys) == 5 * 3 * rounds["participant_id"].nunique()


def test_the_server_exports_every_round_column_the_analysis_reads():
    """One contract, stated on both sides: the export leads with the analysis's columns."""
    from analysis.data import ROUND_COLUMNS as READ
    from server.services.export import ROUND_COLUMNS as WRITTEN

    assert WRITTEN[: len(READ)] == READ


def test_the_analysis_takes_as_many_blocks_as_a_protocol_may_have():
    from analysis.data import MAX_BLOCKS
    from study_protocol.schema import MAX_BLOCKS as PROTOCOL_MAX_BLOCKS

    assert MAX_BLOCKS == PROTOCOL_MAX_BLOCKS
