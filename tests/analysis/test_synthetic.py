"""The seeded generator behind the fixtures: same seed, same study; the committed files are what it
writes, so R and Python provably read the same rows."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.data import validate_rounds, validate_surveys
from analysis.reference.make_datasets import DATASETS, write_datasets
from analysis.synthetic import synthetic_rounds, synthetic_surveys
from tests.analysis.reference import FIXTURES


def test_same_seed_same_study_other_seed_other_study():
    pd.testing.assert_frame_equal(synthetic_rounds(4, 8, seed=2), synthetic_rounds(4, 8, seed=2))
    assert not synthetic_rounds(4, 8, seed=2).equals(synthetic_rounds(4, 8, seed=3))


def test_design_follows_the_protocol():
    rounds = validate_rounds(synthetic_rounds(6, 8, seed=1))
    blocks = rounds.groupby("participant_id")[["opponent", "block_order"]].apply(
        lambda f: tuple(f.drop_duplicates().sort_values("block_order")["opponent"])
    )
    assert len(set(blocks)) == 6  # all six block orders, one per participant
    # Every 4 rounds hold each objective pair once: two collaborations, two competitions.
    per_four = rounds.groupby(["participant_id", "block_order", (rounds["round_index"] - 1) // 4])
    assert (per_four["condition"].apply(lambda c: (c == "collaboration").sum()) == 2).all()
    validate_surveys(synthetic_surveys(rounds, seed=1))


@pytest.mark.slow
def test_committed_datasets_are_what_the_generator_writes(tmp_path):
    write_datasets(tmp_path)
    written = sorted(p.name for p in tmp_path.glob("*.csv.gz"))
    assert written == sorted(p.name for p in FIXTURES.glob("*.csv.gz"))
    for name in written:
        assert (tmp_path / name).read_bytes() == (FIXTURES / name).read_bytes(), name
    assert {f"{name}.csv.gz" for name in DATASETS} <= set(written)
