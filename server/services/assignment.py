"""Counterbalancing: block orders, artefacts, objectives and start columns (SPEC §3).

- Block order: each arriving participant gets the permutation of the protocol's opponent types
  used least often among the participants who count — those who finished or are still active;
  withdrawn and abandoned ones (no request for the protocol's ``abandon_after_minutes`` before
  finishing) give theirs back — ties broken in a per-study shuffled order, so the finishers'
  6 orders stay balanced even when people drop out.
- Artefact: for each opponent type, the shipped seed used least often so far, same rule.
- Objectives: every ``objective_group`` (4) consecutive rounds of a block hold each
  (participant, opponent) objective pair once, in a shuffled order; a last, shorter group takes
  the first pairs of its shuffle. Start columns are uniform and independent.
All draws come from the participant's seed, so a round replays the same after a restart.
"""

from __future__ import annotations

import itertools
import json
from collections import Counter
from datetime import datetime, timedelta

import numpy as np
from sqlalchemy import ColumnElement, String, cast, func, or_, select
from sqlalchemy.orm import Session

from agents.rules import COLUMNS, OBJECTIVES
from server.models import Block, Participant, Study
from server.services.studies import protocol_of

OBJECTIVE_PAIRS = tuple(itertools.product(OBJECTIVES, OBJECTIVES))  # (participant, opponent)


def _least_used(candidates: list, counts: Counter, tie_rng: np.random.Generator):
    order = list(tie_rng.permutation(len(candidates)))
    return min((candidates[i] for i in order), key=lambda c: counts[c])


def abandoned_before(study: Study, now: datetime) -> datetime:
    """A participant not seen since this time, and not finished, is abandoned."""
    minutes = protocol_of(study).participation.abandon_after_minutes
    return now - timedelta(minutes=minutes)


def is_abandoned(participant: Participant, cutoff: datetime) -> bool:
    seen = participant.last_seen_at or participant.consent_at
    return participant.stage != "complete" and seen < cutoff


def counted(study: Study, now: datetime, simulated: bool = False) -> ColumnElement[bool]:
    """The study's participants who count for balance: finished, or still active. Real and
    simulated participants are balanced apart: test data never shift a real one's order, and
    a handful of simulated ones still meet every order."""
    return (
        (Participant.study_id == study.id)
        & Participant.simulated.is_(simulated)
        & or_(
            Participant.stage == "complete",
            Participant.last_seen_at >= abandoned_before(study, now),
        )
    )


def choose_block_order(
    session: Session, study: Study, opponents: tuple[str, ...], now: datetime, simulated=False
) -> list[str]:
    orders = list(itertools.permutations(opponents))
    # Counted by the database (as JSON text, the same for the same order): decoding every
    # participant's order made an enrolment's cost grow with the study (9 ms at 500).
    text = cast(Participant.block_order, String)
    rows = session.execute(
        select(text, func.count()).where(counted(study, now, simulated)).group_by(text)
    )
    used: Counter[tuple] = Counter()
    for order, n in rows:
        used[tuple(json.loads(order))] += n
    return list(_least_used(orders, used, np.random.default_rng([study.seed, 1])))


def choose_artefact(
    session: Session,
    study: Study,
    opponent: str,
    now: datetime,
    simulated: bool = False,
    block: str | None = None,
) -> str:
    """The least used of the ``opponent`` type's artefacts among the study's blocks of type
    ``block`` (default: ``opponent``): a human block's fallback agent, or an adaptive block's
    start, is balanced over the human (adaptive) blocks, not over the blocks of its type."""
    hashes = [a["sha256"] for a in study.artefacts[opponent]]
    rows = session.execute(
        select(Block.artefact_sha256, func.count())
        .join(Participant)
        .where(counted(study, now, simulated), Block.opponent == (block or opponent))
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
