"""The adaptive opponent (issue 32; exploratory, docs/types.md): a block ``adaptive`` starts
against an opponent of the protocol's ``adaptive.start`` type; when its round
``adaptive.warmup_rounds`` ends, the posterior over the participant's type from those rounds
(:mod:`analysis.likelihood`, the inference of ``corridor analyze types``) names the closest
type, and ``adaptive.rule`` the opponent type of the rest of the block. The decision is logged
once per block (:class:`server.models.OpponentSwitch`, also when the rule keeps the opponent)
and the block's ``artefact_sha256`` becomes the opponent played from then on: at most one
switch.

The machine calls :func:`after_round` when a round ends; nothing else of a move changes. The
decision reads the warm-up's rounds once (a few milliseconds, once per adaptive block).
"""

from __future__ import annotations

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from analysis.likelihood import LAPSE, moves_log_likelihood, posterior, type_policies
from server.models import Block, OpponentSwitch, Participant, Study
from server.play.store import row_class
from server.play.unit import Unit
from study_protocol.schema import ADAPTIVE

SWITCHES = OpponentSwitch.__table__
SwitchRow = row_class("SwitchRow", SWITCHES, tuple(SWITCHES.c))


def after_round(unit: Unit, block, round_) -> None:
    """When the warm-up of an adaptive block ends (round ``warmup_rounds``), decide its
    opponent for the rest of the block."""
    if block.opponent != ADAPTIVE or round_.index != unit.protocol.adaptive.warmup_rounds:
        return
    decide(unit, block, round_)


def _warmup_rounds(unit: Unit, block, last) -> list:
    """The block's rounds 1..``last.index``: the earlier ones read (written by earlier requests),
    the last as this request has it (ended, not written yet)."""
    earlier = [r for r in unit.store.rounds(block, 1, latest=True) if r.index < last.index]
    return [*sorted(earlier, key=lambda r: r.index), last]


def log_likelihoods(rounds, policies: dict) -> dict[str, float]:
    """Summed log-likelihood of the participant's moves in ``rounds`` under each policy."""
    totals = dict.fromkeys(policies, 0.0)
    for r in rounds:
        turns = sorted(r.turns, key=lambda t: t.index)
        xs = [t.participant_x_before for t in turns]
        ys = [t.opponent_x_before for t in turns]
        actions = [t.participant_action for t in turns]
        timed_out = [bool(t.timed_out) for t in turns]
        for name, policy in policies.items():
            totals[name] += moves_log_likelihood(
                policy, r.participant_objective, xs, ys, actions, timed_out, LAPSE
            )
    return totals


def target_artefact(unit: Unit, block, opponent: str) -> str:
    """The artefact of type ``opponent`` the block switches to: the one the participant meets in
    their own block of that type, else one of the study's of that type (by the participant's
    seed)."""
    for other in unit.participant.blocks:
        if other.opponent == opponent:
            return other.artefact_sha256
    entries = unit.study().artefacts[opponent]
    return entries[unit.participant.seed % len(entries)]["sha256"]


def _type_of(unit: Unit, sha256: str) -> str:
    for kind, entries in unit.study().artefacts.items():
        if any(e["sha256"] == sha256 for e in entries):
            return kind
    return unit.protocol.adaptive.start


def decide(unit: Unit, block, last) -> SwitchRow:
    """Score the warm-up, pick the opponent by the rule, log the decision, switch (or not)."""
    settings = unit.protocol.adaptive
    before = block.artefact_sha256
    from_type = _type_of(unit, before)
    try:
        policies = type_policies(before)
    except (LookupError, ValueError):
        policies = None  # not a shipped opponent: no hypotheses, the block keeps its opponent
    closest = chance = None
    to_type, after = from_type, before
    warmup = _warmup_rounds(unit, block, last) if policies is not None else []
    if not any(not t.timed_out for r in warmup for t in r.turns):
        policies = None  # no move of the participant's to go by (every turn timed out): keep
    if policies is not None:
        names = list(policies)
        totals = log_likelihoods(warmup, policies)
        post = posterior(np.array([totals[n] for n in names]))
        chance = dict(zip(names, post.round(6).tolist(), strict=True))
        closest = names[int(post.argmax())]
        to_type = getattr(settings.rule, closest)
        if to_type != from_type:
            after = target_artefact(unit, block, to_type)
    row = unit.store.insert(
        SwitchRow,
        block_id=block.id,
        round_index=last.index + 1,
        warmup_rounds=settings.warmup_rounds,
        closest=closest,
        posterior=chance,
        from_opponent=from_type,
        from_sha256=before,
        to_opponent=to_type,
        to_sha256=after,
        switched=after != before,
        decided_at=unit.now,
    )
    block.artefact_sha256 = after
    return row


def switches_of(session: Session, study: Study) -> dict[int, tuple[int, str, str]]:
    """{block id: (first round against the new opponent, sha256 before, sha256 after)} of the
    study's adaptive blocks that switched."""
    rows = session.execute(
        select(
            OpponentSwitch.block_id,
            OpponentSwitch.round_index,
            OpponentSwitch.from_sha256,
            OpponentSwitch.to_sha256,
        )
        .join(Block, Block.id == OpponentSwitch.block_id)
        .join(Participant, Participant.id == Block.participant_id)
        .where(Participant.study_id == study.id, OpponentSwitch.switched.is_(True))
    )
    return {block_id: (first, before, after) for block_id, first, before, after in rows}
