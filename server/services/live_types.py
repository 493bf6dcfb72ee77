"""The monitor's live types: per participant and block, the posterior over agent types as rounds
end (issue 32; the inference of :mod:`analysis.types`, without its bootstrap and TE).

Off the move path: computed when the monitor asks (``GET /api/admin/studies/{code}/types``), from
a snapshot of the read-only engine, in the thread pool. Each block's summed log-likelihoods are
kept per server process with the index of the last round they hold (:class:`TypeCache`), so a
poll scores only the rounds that ended since the previous one (about 0.3 ms a round); a poll
stops scoring after ``budget`` seconds and says how many rounds are left for the next
(``pending_rounds``), so the first poll of a large study never holds the GIL for long.

The hypotheses are those of ``corridor analyze types``: each type's P1 agent against the
opponent each round was played against (an adaptive block's rounds after its switch against
the new one), uniform prior, lapse :data:`analysis.likelihood.LAPSE`. Opponents without P1 tables
(not shipped) have no hypotheses: their blocks show none.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from analysis.likelihood import LAPSE, moves_log_likelihood, posterior, type_policies
from server import schemas
from server.models import Block, Participant, Round, Study, Turn

HYPOTHESES = ("non_te", "pos_te", "neg_te", "random")
#: Seconds of scoring per poll at most; what is left waits for the next poll.
BUDGET_SECONDS = 0.25


@dataclass
class BlockTally:
    """A block's rounds scored so far: up to round ``last_index``."""

    last_index: int = 0
    rounds: int = 0
    moves: int = 0
    log_likelihood: np.ndarray = field(default_factory=lambda: np.zeros(len(HYPOTHESES)))
    missing: str | None = None  # why the block has no hypotheses


class TypeCache:
    """Blocks' tallies by (block id, participant), for one server process; one poll scores at a
    time."""

    def __init__(self):
        self.blocks: dict[tuple[int, str], BlockTally] = {}
        self.lock = threading.Lock()


def _policies(sha256: str, known: dict) -> dict | None:
    if sha256 not in known:
        try:
            known[sha256] = type_policies(sha256)
        except (LookupError, ValueError):
            known[sha256] = None
    return known[sha256]


def _score_block(
    session: Session, block_id: int, tally: BlockTally, artefact_of, known, deadline: float
) -> int:
    """Score the block's rounds ended after ``tally.last_index``, in order, until
    ``time.perf_counter()`` passes ``deadline``; returns how many."""
    rows = session.execute(
        select(
            Round.index,
            Round.participant_objective,
            Turn.participant_x_before,
            Turn.opponent_x_before,
            Turn.participant_action,
            Turn.timed_out,
        )
        .join(Turn, Turn.round_id == Round.id)
        .where(
            Round.block_id == block_id,
            Round.index > tally.last_index,
            Round.ended_at.is_not(None),
        )
        .order_by(Round.index, Turn.index)
    ).all()
    rounds: dict[int, list] = {}
    for row in rows:
        rounds.setdefault(row[0], []).append(row)
    scored = 0
    for index, turns in rounds.items():
        if time.perf_counter() > deadline:
            break
        policies = _policies(artefact_of(index), known)
        if policies is None:
            tally.missing = "the opponent has no P1 agents of each type (not a shipped one)"
        else:
            objective = turns[0][1]
            xs, ys = [t[2] for t in turns], [t[3] for t in turns]
            actions, timed_out = [t[4] for t in turns], [bool(t[5]) for t in turns]
            tally.log_likelihood += [
                moves_log_likelihood(policies[h], objective, xs, ys, actions, timed_out, LAPSE)
                for h in HYPOTHESES
            ]
            tally.moves += sum(not t for t in timed_out)
            tally.rounds += 1
        tally.last_index = index
        scored += 1
        time.sleep(0)  # hand the GIL over between rounds: a move waiting for it goes first
    return scored


def _summary(log_likelihood: np.ndarray, rounds: int, moves: int) -> dict:
    if not rounds:
        return {"rounds": 0, "moves": 0, "posterior": None, "closest": None, "gain_per_move": None}
    post = posterior(log_likelihood)
    best = int(post.argmax())
    gain = (log_likelihood[best] - log_likelihood[HYPOTHESES.index("random")]) / max(moves, 1)
    return {
        "rounds": rounds,
        "moves": moves,
        "posterior": dict(zip(HYPOTHESES, post.round(4).tolist(), strict=True)),
        "closest": HYPOTHESES[best],
        "gain_per_move": round(float(gain), 4),
    }


def study_types(
    session: Session,
    study: Study,
    cache: TypeCache,
    now: datetime,
    include_simulated: bool = False,
    budget: float | None = None,
    switches: dict | None = None,
) -> schemas.StudyTypes:
    """Each participant's posterior (all blocks) and each block's, as of the rounds ended now.

    ``switches``: {block id: (first round with the new opponent, its sha256)} of adaptive blocks
    (read here when not given)."""
    start = time.perf_counter()
    budget = BUDGET_SECONDS if budget is None else budget
    query = (
        select(
            Block.id,
            Participant.public_id,
            Participant.simulated,
            Block.position,
            Block.opponent,
            Block.artefact_sha256,
            Block.rounds_played,
        )
        .join(Participant, Block.participant_id == Participant.id)
        .where(Participant.study_id == study.id, Block.position > 0)
        .order_by(Participant.arrival_index, Block.position)
    )
    if not include_simulated:
        query = query.where(Participant.simulated.is_(False))
    blocks = session.execute(query).all()
    if switches is None:
        from server.play.adaptive import switches_of

        switches = switches_of(session, study)
    scored = pending = 0
    known: dict = {}
    people: dict[str, dict] = {}
    with cache.lock:
        for block_id, public_id, simulated, position, opponent, sha256, played in blocks:
            # keyed with the participant: SQLite may give a withdrawn participant's block id again
            tally = cache.blocks.setdefault((block_id, public_id), BlockTally())
            left = 0
            if played > tally.last_index:
                if time.perf_counter() - start < budget:
                    switch = switches.get(block_id)

                    def artefact_of(index, switch=switch, sha256=sha256):
                        if switch is None:
                            return sha256
                        first, before, after = switch
                        return after if index >= first else before

                    deadline = start + budget
                    scored += _score_block(session, block_id, tally, artefact_of, known, deadline)
                left = played - tally.last_index
                pending += left
            person = people.setdefault(
                public_id,
                {"participant_id": public_id, "simulated": bool(simulated), "blocks": [],
                 "ll": np.zeros(len(HYPOTHESES)), "rounds": 0, "moves": 0, "pending": 0},
            )  # fmt: skip
            person["blocks"].append(
                schemas.BlockTypes(
                    position=position,
                    opponent=opponent,
                    missing=tally.missing,
                    pending_rounds=left,
                    **_summary(tally.log_likelihood, tally.rounds, tally.moves),
                )
            )
            person["ll"] = person["ll"] + tally.log_likelihood
            person["rounds"] += tally.rounds
            person["moves"] += tally.moves
            person["pending"] += left
    participants = [
        schemas.ParticipantTypes(
            participant_id=p["participant_id"],
            simulated=p["simulated"],
            blocks=p["blocks"],
            pending_rounds=p["pending"],
            **_summary(p["ll"], p["rounds"], p["moves"]),
        )
        for p in people.values()
    ]
    return schemas.StudyTypes(
        study=study.code,
        as_of=now,
        hypotheses=list(HYPOTHESES),
        lapse=LAPSE,
        participants=participants,
        scored_rounds=scored,
        pending_rounds=pending,
        seconds=round(time.perf_counter() - start, 4),
    )
