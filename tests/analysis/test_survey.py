"""Within-subject survey tests against R (aov with an error stratum, car's sphericity,
friedman.test, wilcox.test(paired = TRUE) with the rank-biserial r, t.test(paired = TRUE) with d_z,
p.adjust) on every survey fixture, and their handling of real data: dropouts, blank answers,
experimenters' own items, two opponents."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.data import SURVEY_ITEMS, DataError, load_surveys, validate_surveys
from analysis.survey import holm, survey_tests
from corridor import main
from tests.analysis.reference import FIXTURES, SURVEY_DATASETS, SURVEY_RTOL, survey_reference


def _close(ours, theirs):
    if theirs is None:  # undefined in R (Mauchly's test with two opponents)
        return ours is None or np.isnan(ours)
    return ours == pytest.approx(theirs, rel=SURVEY_RTOL, abs=1e-12)


@pytest.fixture(scope="module", params=SURVEY_DATASETS)
def case(request):
    name = request.param
    ours = {t.item: t for t in survey_tests(load_surveys(FIXTURES / f"{name}.csv.gz"))}
    return name, ours, survey_reference(name)["items"]


def test_every_item_is_tested_on_the_participants_who_rated_every_opponent(case):
    _, ours, expected = case
    assert sorted(ours) == sorted(row["item"] for row in expected)
    for row in expected:
        mine = ours[row["item"]]
        assert (mine.n_participants, mine.n_excluded) == (row["n_participants"], row["n_excluded"])


def test_repeated_measures_anova_and_sphericity_match_aov_and_car(case):
    _, ours, expected = case
    for row in expected:
        mine = ours[row["item"]].rm_anova
        for key, theirs in row["rm_anova"].items():
            assert _close(getattr(mine, key), theirs), (row["item"], key, getattr(mine, key))


def test_friedman_and_kendalls_w_match_friedman_test(case):
    _, ours, expected = case
    for row in expected:
        mine = ours[row["item"]].friedman
        for key, theirs in row["friedman"].items():
            assert _close(getattr(mine, key), theirs), (row["item"], key)


def test_pairwise_signed_rank_tests_and_holm_match_wilcox_test_and_p_adjust(case):
    _, ours, expected = case
    for row in expected:
        mine = ours[row["item"]]
        assert [(p.a, p.b) for p in mine.pairwise] == [(p["a"], p["b"]) for p in row["pairwise"]]
        for pair, theirs in zip(mine.pairwise, row["pairwise"], strict=True):
            assert pair.exact == theirs["exact"]
            for key in ("statistic", "p", "p_holm"):
                assert _close(getattr(pair, key), theirs[key]), (row["item"], pair, key)
        assert _close(mine.p_holm_items, row["p_holm_items"])


def test_rank_biserial_r_matches_r(case):
    """(T+ - T-) / (T+ + T-) of the signed ranks (effectsize::rank_biserial); undefined when
    every difference is zero."""
    _, ours, expected = case
    for row in expected:
        for pair, theirs in zip(ours[row["item"]].pairwise, row["pairwise"], strict=True):
            assert _close(pair.r, theirs["r"]), (row["item"], pair)


def test_paired_t_tests_intervals_d_z_and_holm_match_t_test(case):
    _, ours, expected = case
    for row in expected:
        mine = ours[row["item"]].paired_t
        assert [(p.a, p.b) for p in mine] == [(p["a"], p["b"]) for p in row["paired_t"]]
        for pair, theirs in zip(mine, row["paired_t"], strict=True):
            assert pair.df == theirs["df"]
            for key in ("t", "p", "p_holm", "d_z", "mean_difference", "ci_low", "ci_high"):
                assert _close(getattr(pair, key), theirs[key]), (row["item"], pair, key)


def test_effect_sizes_have_the_sign_of_the_first_opponent_minus_the_second():
    """Every participant rates Pos-TE two points above Neg-TE but one: d_z and r are negative for
    neg_te - pos_te, and r is -1 less the one reversed pair's share of the ranks."""
    rows = []
    for p in range(10):
        low = 2 if p else 4
        for opponent, answer in (("neg_te", low), ("non_te", 3), ("pos_te", 4 if p else 2)):
            rows.append((f"P{p}", opponent, 1, "trust", answer))
    frame = pd.DataFrame(rows, columns=["participant_id", "opponent", "block_order", "item",
                                        "response"])  # fmt: skip
    [test] = survey_tests(validate_surveys(frame))
    pair = next(t for t in test.pairwise if (t.a, t.b) == ("neg_te", "pos_te"))
    t = next(t for t in test.paired_t if (t.a, t.b) == ("neg_te", "pos_te"))
    assert t.d_z < 0 and t.t < 0
    # ten differences of size 2, all tied (rank 5.5); one positive: (5.5 - 49.5) / 55
    assert pair.r == pytest.approx(-0.8)


def test_identical_ratings_have_no_test_and_no_effect_size():
    """Everyone rates Neg-TE and Pos-TE alike (Non-TE varies): R's t.test refuses such
    differences as "essentially constant" and r has no ranks, so both are undefined; the mean
    difference is 0."""
    rows = []
    for p, answer in enumerate((1, 2, 4, 5, 3, 2)):
        for opponent, value in (("neg_te", 3), ("non_te", answer), ("pos_te", 3)):
            rows.append((f"P{p}", opponent, 1, "trust", value))
    frame = pd.DataFrame(rows, columns=["participant_id", "opponent", "block_order", "item",
                                        "response"])  # fmt: skip
    [test] = survey_tests(validate_surveys(frame))
    same = next(t for t in test.paired_t if (t.a, t.b) == ("neg_te", "pos_te"))
    assert same.mean_difference == 0
    assert all(np.isnan(v) for v in (same.t, same.p, same.d_z, same.ci_low, same.ci_high))
    assert np.isnan(next(t for t in test.pairwise if (t.a, t.b) == ("neg_te", "pos_te")).r)
    assert np.isfinite(next(t for t in test.paired_t if t.b == "non_te").t)


def test_the_fixtures_reach_both_wilcoxon_branches_and_the_two_opponent_case():
    """The exact branch needs tie-free differences (tiny_surveys), the k = 2 branch two opponents
    (pair_surveys); a fixture set without them would leave that code untested."""
    pairs = [
        p
        for name in SURVEY_DATASETS
        for i in survey_reference(name)["items"]
        for p in i["pairwise"]
    ]
    assert {p["exact"] for p in pairs} == {True, False}
    mauchly = [i["rm_anova"]["mauchly_w"] for i in survey_reference("pair_surveys")["items"]]
    assert mauchly and all(w is None for w in mauchly)
    excluded = [i["n_excluded"] for i in survey_reference("dropouts_surveys")["items"]]
    assert min(excluded) > 0 and len(set(excluded)) == 2  # one item has an extra blank answer


def test_the_within_subject_test_removes_between_participant_variance():
    """The fixtures' participants lean up or down on every answer: the repeated-measures error df
    are (k - 1)(n - 1), not the one-way test's N - k, and the error shrinks accordingly."""
    surveys = load_surveys(FIXTURES / "paper_surveys.csv.gz")
    test = next(t for t in survey_tests(surveys) if t.item == "enjoyment").rm_anova
    assert (test.df1, test.df2) == (2, 50)
    assert test.generalized_eta_sq < test.partial_eta_sq


def test_holm_is_step_down_and_ignores_missing_p_values():
    """p.adjust(c(0.01, 0.04, NA, 0.03), "holm") = 0.03, 0.06, NA, 0.06."""
    adjusted = holm([0.01, 0.04, np.nan, 0.03])
    np.testing.assert_allclose(adjusted[[0, 1, 3]], [0.03, 0.06, 0.06])
    assert np.isnan(adjusted[2])
    assert holm([0.5, 0.9])[1] == 1.0  # capped


def _surveys(items: list[str]) -> pd.DataFrame:
    rows = []
    rng = np.random.default_rng(4)
    for p in range(8):
        for block, opponent in enumerate(("pos_te", "neg_te", "non_te"), start=1):
            rows += [(f"P{p}", opponent, block, item, int(rng.integers(1, 6))) for item in items]
    return pd.DataFrame(
        rows, columns=["participant_id", "opponent", "block_order", "item", "response"]
    )


def test_any_item_key_is_accepted_and_default_items_keep_their_order():
    items = ["trust", "humanness", "intent_clarity", "effort", "enjoyment"]
    surveys = validate_surveys(_surveys(items))
    expected = ["intent_clarity", "enjoyment", "humanness", "trust", "effort"]
    assert list(surveys["item"].cat.categories) == expected
    assert [t.item for t in survey_tests(surveys)] == expected
    assert set(SURVEY_ITEMS) > {"intent_clarity", "enjoyment", "humanness"}


def test_a_repeated_answer_is_refused_with_its_participant_named():
    frame = _surveys(["trust"])
    with pytest.raises(DataError, match="participant P0 answered trust twice for pos_te"):
        validate_surveys(pd.concat([frame, frame.iloc[:1]]))


def test_the_command_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / "survey.json"
    path = FIXTURES / "dropouts_surveys.csv.gz"
    assert main(["analyze", "survey", "--surveys", str(path), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Friedman" in printed and "Wilcoxon" in printed
    written = json.loads(out.read_text())
    assert written["holm_items_of"] == "rm_anova.p_gg"
    first = written["items"][0]
    assert set(first) == {
        "item",
        "n_participants",
        "n_excluded",
        "rm_anova",
        "friedman",
        "pairwise",
        "paired_t",
        "p_holm_items",
    }  # and "clmm" with --model clmm (test_clmm)
    assert set(first["rm_anova"]) >= {
        "F",
        "df1",
        "df2",
        "p",
        "epsilon_gg",
        "p_gg",
        "epsilon_hf",
        "p_hf",
        "mauchly_w",
        "mauchly_p",
    }
    assert set(first["friedman"]) == {"chisq", "df", "p", "kendall_w"}
    assert set(first["pairwise"][0]) >= {"a", "b", "statistic", "p", "p_holm", "r"}
    assert set(first["paired_t"][0]) == {"a", "b", "t", "df", "p", "p_holm", "d_z",
                                         "mean_difference", "ci_low", "ci_high"}  # fmt: skip
    assert "d_z" in printed and "rank-biserial" in printed
    expected = survey_reference("dropouts_surveys")["items"]
    assert [i["n_excluded"] for i in written["items"]] == [i["n_excluded"] for i in expected]


def test_an_item_too_few_participants_completed_gives_null_statistics_not_an_error(tmp_path):
    """A live study early on: one participant has rated every opponent. Nothing to test, so the
    statistics are undefined (null in JSON), and the other items are still tested."""
    frame = _surveys(["trust", "effort"])
    frame = frame[(frame["item"] == "trust") | (frame["participant_id"] == "P0")]
    tests = {t.item: t for t in survey_tests(validate_surveys(frame))}
    assert tests["effort"].n_participants == 1 and np.isnan(tests["effort"].rm_anova.F)
    assert np.isfinite(tests["trust"].rm_anova.F)
    path, out = tmp_path / "s.csv", tmp_path / "s.json"
    frame.to_csv(path, index=False)
    assert main(["analyze", "survey", "--surveys", str(path), "--json", str(out)]) == 0
    written = json.loads(out.read_text(), parse_constant=pytest.fail)  # strict JSON: no NaN
    effort = written["items"][1]
    assert effort["item"] == "effort" and effort["rm_anova"]["F"] is None


def test_two_participants_have_no_huynh_feldt_epsilon_and_still_a_test():
    """Two participants' contrasts span one dimension: GG is 1 / p, Huynh-Feldt's epsilon 0 / 0
    (undefined, not a ZeroDivisionError: the report of a study of two was a 500)."""
    frame = _surveys(["trust"])
    frame = frame[frame["participant_id"].isin(sorted(frame["participant_id"].unique())[:2])]
    (test,) = survey_tests(validate_surveys(frame))
    assert test.n_participants == 2 and np.isfinite(test.rm_anova.F)
    assert test.rm_anova.epsilon_gg == pytest.approx(0.5) and np.isnan(test.rm_anova.epsilon_hf)


def test_the_command_names_a_bad_survey_file(tmp_path, capsys):
    path = tmp_path / "s.csv"
    path.write_text("participant_id,opponent,block_order,item,response\nP1,neg_te,1,x,9\n")
    with pytest.raises(SystemExit) as stop:
        main(["analyze", "survey", "--surveys", str(path)])
    assert stop.value.code == 2
    assert "response must hold 1..5" in capsys.readouterr().err


def test_human_blocks_are_a_level_and_two_of_them_one_mean_answer():
    """A study of two human blocks (paired anew in each) and an agent block: 'human' is an
    opponent level (it was refused as unknown, so the report of such a study was a 409), and a
    participant's two human-block answers to an item are one rating, their mean."""
    from analysis.data import validate_surveys
    from analysis.survey import survey_tests

    rng = np.random.default_rng(5)
    rows = [
        (f"p{k}", opponent, order, item, int(rng.integers(1, 6)))
        for k in range(8)
        for order, opponent in enumerate(("human", "human", "non_te"), start=1)
        for item in ("intent_clarity", "predictability")
    ]
    frame = pd.DataFrame(
        rows, columns=["participant_id", "opponent", "block_order", "item", "response"]
    )
    surveys = validate_surveys(frame)
    assert list(surveys["opponent"].cat.categories) == ["human", "neg_te", "non_te", "pos_te"]
    (first, _) = survey_tests(surveys)
    assert first.n_participants == 8
    assert {(t.a, t.b) for t in first.pairwise} == {("human", "non_te")}
    item = frame[frame.item == "intent_clarity"]
    human = item[item.opponent == "human"].groupby("participant_id")["response"].mean()
    agent = item[item.opponent == "non_te"].set_index("participant_id")["response"]
    (t,) = first.paired_t
    assert t.mean_difference == pytest.approx((human - agent).mean())
