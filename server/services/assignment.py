"""Counterbalancing: block orders, artefacts, objectives and start columns (SPEC §3).

- Block order: each arriving participant gets the permutation of the protocol's opponent types
  used least often among the study's participants (withdrawn ones no longer count), ties broken
  in a per-study shuffled order, so the 6 orders stay equally used even when people drop out.
- Artefact: for each opponent type, the shipped seed used least often so far, same rule.
- Objectives: every ``objective_group`` (4) consecutive rounds of a block hold each
  (participant, opponent) objective pair once, in a shuffled order; a last, shorter group takes
  the first pairs of its shuffle. Start columns are uniform and independent.
All draws come from the participant's seed, so a round replays the same after a restart.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from agents.rules import COLUMNS, OBJECTIVES
from server.models import Block, Participant, Study

OBJECTIVE_PAIRS = tuple(itertools.product(OBJECTIVES, OBJECTIVES))  # (participant, opponent)


def _least_used(candidates: list, counts: Counter, tie_rng: np.random.Generator):
    order = list(tie_rng.permutation(len(candidates)))
    return min((candidates[i] for i in order), key=lambda c: counts[c])


def choose_block_order(session: Session, study: Study, opponents: tuple[str, ...]) -> list[str]:
    orders = list(itertools.permutations(opponents))
    used = Counter(
        tuple(order)
        for order in session.scalars(
            select(Participant.block_order).where(Participant.study_id == study.id)
        )
    )
    return list(_least_used(orders, used, np.random.default_rng([study.seed, 1])))


def choose_artefact(session: Session, study: Study, opponent: str) -> str:
    hashes = [a["sha256"] for a in study.artefacts[opponent]]
    rows = session.execute(
        select(Block.artefact_sha256, func.count())
        .join(Participant)
        .where(Participant.study_id == study.id, Block.opponent == opponent)
        .group_by(Block.artefact_sha256)
    )
    used = Counter(dict(rows.all()))
    return _least_used(hashes, used, np.random.default_rng([study.seed, 2]))


def round_setup(seed: int, block: int, round_index: int, group: int) -> tuple[str, str, int, int]:
    """(participant objective, opponent objective, participant start, opponent start)."""
    g, k = divmod(round_index - 1, group)
    pairs = np.random.default_rng([seed, block, g, 0]).permutation(len(OBJECTIVE_PAIRS))
    mine, theirs = OBJECTIVE_PAIRS[pairs[k % len(OBJECTIVE_PAIRS)]]
    starts = np.random.default_rng([seed, block, round_index, 1]).integers(COLUMNS, size=2)
    return mine, theirs, int(starts[0]), int(starts[1])
