"""The experimenter's side: the live monitor, the overdue-turn sweep and withdrawals.

The monitor reads from a snapshot without the write lock (``Sessions.read``), and its cost does
not grow with the rounds played: each block row carries its own counters (rounds played,
successes, timeouts, inactive rounds), kept by the turn state machine as rounds end.
"""

from __future__ import annotations

from collections import Counter
from datetime import datetime, timedelta
from types import SimpleNamespace

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server import schemas
from server.db import Sessions
from server.keys import ServerKey
from server.models import (
    Block,
    EnrolmentRefusal,
    LobbyEntry,
    Pair,
    Participant,
    Study,
    Turn,
    Withdrawal,
)
from server.opponents import OpponentPool
from server.play import machine
from server.play.store import with_open_turn
from server.play.unit import participant_work
from server.robot.monitor import robot_monitor
from server.services import erasure, ratelimit
from server.services.assignment import abandoned_before, is_abandoned
from server.services.studies import protocol_of, target_of
from study_protocol import OPPONENT_TYPES


def shipped_opponents() -> list[schemas.ShippedOpponent]:
    """Every shipped study opponent (none when the manifest is missing)."""
    from agents.opponent import MANIFEST, shipped_artefacts

    if not MANIFEST.exists():
        return []
    return [
        schemas.ShippedOpponent(
            agent_type=a.agent_type,
            seed=a.seed,
            sha256=a.sha256,
            phi=a.phi,
            history=a.history,
            episodes=a.episodes,
            success_collaboration=a.metrics["srcl"],
            success_competition=a.metrics["srcp_p2"],
        )
        for a in sorted(
            shipped_artefacts(role="p2"), key=lambda a: (OPPONENT_TYPES.index(a.agent_type), a.seed)
        )
    ]


def overdue(session: Session, study: Study, now: datetime) -> list[int]:
    """Playing participants whose open turn's deadline has passed (their timeouts are due)."""
    return list(
        session.scalars(
            select(Participant.id).where(
                Participant.id.in_(with_open_turn(Turn.deadline < now)),
                Participant.study_id == study.id,
                Participant.stage == "play",
                Participant.paused.is_(False),
            )
        )
    )


def resolve_overdue(db: Sessions, pool: OpponentPool, study: Study, now: datetime) -> int:
    """Resolve the timeouts that fell due, one participant per short transaction, so that what
    the experimenter sees or exports is current without holding up anybody's move for long.
    Returns how many participants had any."""
    with db.read() as session:
        due = overdue(session, study, now)
    for participant_id in due:
        with participant_work(db, pool, participant_id, now) as unit:
            if unit is not None:  # withdrawn meanwhile
                machine.advance(unit)
    return len(due)


def funnel_step(participant: Participant) -> str:
    """How far the participant has come: enrolled (consented; demographics and instructions),
    practice, block1..blockN (a block's survey belongs to it, the debrief to the last), finished."""
    if participant.stage == "complete":
        return "finished"
    if participant.stage in ("demographics", "instructions"):
        return "enrolled"
    if participant.stage == "debrief":
        return f"block{max(b.position for b in participant.blocks)}"
    return "practice" if participant.current_block == 0 else f"block{participant.current_block}"


def funnel_steps(study: Study) -> list[str]:
    p = protocol_of(study)
    practice = ["practice"] if p.practice.rounds else []
    blocks = [f"block{k}" for k in range(1, len(p.blocks.opponents) + 1)]
    return ["enrolled", *practice, *blocks, "finished"]


def funnel(
    study: Study,
    stopped: dict[str, Counter[str]],
    withdrawn: dict[str | None, int],
    skipped: Counter[str] | None = None,
) -> list[schemas.FunnelStep]:
    """Per step, how many reached it and, of those who went no further, how many are still
    there (active), abandoned it or withdrew there. ``stopped``: status -> step -> count;
    ``skipped``: step -> participants who skipped its block (a human block nobody came to)."""
    steps = funnel_steps(study)
    here = {
        step: {
            "active": stopped["active"][step],
            "abandoned": stopped["abandoned"][step],
            "withdrawn": withdrawn.get(step, 0),
            "finished": stopped["finished"][step],
        }
        for step in steps
    }
    rows, beyond = [], 0
    for step in reversed(steps):
        beyond += sum(here[step].values())
        rows.append(
            schemas.FunnelStep(
                step=step, reached=beyond, skipped=(skipped or {}).get(step, 0), **here[step]
            )
        )
    return rows[::-1]


def status(participant: Participant, cutoff: datetime) -> str:
    if participant.stage == "complete":
        return "finished"
    return "abandoned" if is_abandoned(participant, cutoff) else "active"


_MONITORED = (
    "id", "public_id", "arrival_index", "stage", "current_block", "paused", "block_order",
    "consent_at", "completed_at", "last_seen_at", "recruitment_id", "simulated", "platform_status",
)  # fmt: skip
_BLOCK_COLUMNS = (
    "participant_id", "position", "opponent", "artefact_sha256", "rounds", "rounds_played",
    "participant_score", "timed_out_turns", "inactive_rounds", "pair_id", "partner_kind",
)  # fmt: skip


def _participants_with_blocks(
    session: Session, study: Study, include_simulated: bool
) -> list[SimpleNamespace]:
    """The study's participants in arrival order (test data only if asked), each with its
    blocks, read with two Core queries: through the ORM's identity map the same rows cost the
    monitor twice as long."""
    whom = Participant.study_id == study.id
    if not include_simulated:
        whom = whom & Participant.simulated.is_(False)
    people = {
        r.id: SimpleNamespace(**r._mapping, blocks=[])
        for r in session.execute(
            select(*(Participant.__table__.c[n] for n in _MONITORED))
            .where(whom)
            .order_by(Participant.arrival_index)
        )
    }
    in_study = select(Participant.id).where(whom)
    for b in session.execute(
        select(*(Block.__table__.c[n] for n in _BLOCK_COLUMNS))
        .where(Block.participant_id.in_(in_study))
        .order_by(Block.participant_id, Block.position)
    ):
        people[b.participant_id].blocks.append(b)
    return list(people.values())


def monitor(
    session: Session, study: Study, now: datetime, include_simulated: bool = False
) -> schemas.Monitor:
    """Progress as of now; simulated participants (test data) count only with
    ``include_simulated``."""
    cutoff = abandoned_before(study, now)
    totals: dict[str, list[int]] = {}
    orders: Counter[str] = Counter()
    artefacts: dict[str, Counter[str]] = {}
    statuses: Counter[str] = Counter()
    skipped: Counter[str] = Counter()  # funnel step -> human blocks skipped there
    partners: Counter[str] = Counter()
    fallback = protocol_of(study).fallback_agent
    stopped: dict[str, Counter[str]] = {k: Counter() for k in ("active", "abandoned", "finished")}
    people = []
    read = _participants_with_blocks(session, study, include_simulated)
    for p in read:
        state = status(p, cutoff)
        statuses[state] += 1
        stopped[state][funnel_step(p)] += 1
        if state == "finished":
            orders["|".join(p.block_order)] += 1
        blocks = []
        for b in p.blocks:
            human = b.opponent == machine.HUMAN
            if human and b.rounds == 0:
                skipped[f"block{b.position}"] += 1
            if b.position > 0:
                t = totals.setdefault(b.opponent, [0, 0])
                t[0] += b.rounds_played
                t[1] += b.participant_score
                if state == "finished" and b.artefact_sha256 != machine.HUMAN:
                    artefacts.setdefault(b.opponent, Counter())[b.artefact_sha256] += 1
                if state == "finished" and human:
                    partners[_partner_at_end(b, fallback)] += 1
            blocks.append(
                schemas.BlockProgress(
                    position=b.position,
                    opponent=b.opponent,
                    artefact_sha256=b.artefact_sha256,
                    rounds_played=b.rounds_played,
                    rounds=b.rounds,
                    success_rate=(b.participant_score / b.rounds_played)
                    if b.rounds_played
                    else None,
                    timed_out_turns=b.timed_out_turns,
                    inactive_rounds=b.inactive_rounds,
                )
            )
        people.append(
            schemas.ParticipantProgress(
                participant_id=p.public_id,
                recruitment_id=p.recruitment_id,
                simulated=p.simulated,
                platform_status=p.platform_status,
                arrival_index=p.arrival_index,
                stage=p.stage,
                status=state,
                current_block=p.current_block,
                paused=p.paused,
                block_order=p.block_order,
                consent_at=p.consent_at,
                completed_at=p.completed_at,
                last_activity=p.completed_at or p.last_seen_at or p.consent_at,
                blocks=blocks,
            )
        )
    withdrawn = dict(
        session.execute(
            select(Withdrawal.step, func.count())
            .where(Withdrawal.study_id == study.id)
            .group_by(Withdrawal.step)
        ).all()
    )
    statuses["withdrawn"] = sum(withdrawn.values())
    return schemas.Monitor(
        study=study.code,
        now=now,
        status=study.status,
        target_finished=target_of(study),
        closed_at_target=study.closed_at_target,
        opponents=list(protocol_of(study).blocks.opponents),
        funnel=funnel(study, stopped, withdrawn, skipped),
        participants=people,
        success_by_opponent={k: (w / n if n else None) for k, (n, w) in sorted(totals.items())},
        statuses={k: statuses[k] for k in ("active", "finished", "abandoned", "withdrawn")},
        balance=schemas.Balance(
            block_orders=dict(sorted(orders.items())),
            artefacts={k: dict(sorted(v.items())) for k, v in sorted(artefacts.items())},
            partners=dict(sorted(partners.items())),
        ),
        refusals=refusals(session, study),
        simulated=session.scalar(
            select(func.count()).where(
                Participant.study_id == study.id, Participant.simulated.is_(True)
            )
        ),
        robot=robot_monitor(session, study, now, include_simulated),  # issue 28
        lobby=lobby(session, study, now, read, include_simulated),
    )


def _partner_at_end(block, fallback: str | None) -> str:
    """Who sat across a finished human block at its end (see ``schemas.Balance.partners``)."""
    if block.rounds == 0:
        return "skipped"
    if block.partner_kind == machine.HUMAN:
        return "human"
    return "ended_early" if fallback is None else "agent_fallback"


def _seconds(later: datetime, earlier: datetime) -> float:
    return round(max(0.0, (later - earlier).total_seconds()), 1)


def lobby(
    session: Session, study: Study, now: datetime, people: list, include_simulated: bool
) -> schemas.Lobby | None:
    """The lobby of the study's human blocks as of ``now`` (SPEC §7), per block position: who
    waits, the pairs made and their state, the waits that ended without a partner, and the
    waits' mean and longest. Read on the monitor's request from the lobby entries and pairs
    (one query each) and the blocks the monitor read (``people``); None without human blocks."""
    p = protocol_of(study)
    if not p.has_human_block:
        return None
    whom = [] if include_simulated else [Participant.simulated.is_(False)]
    entries = session.execute(
        select(
            Participant.public_id,
            Block.position,
            LobbyEntry.entered_at,
            LobbyEntry.seen_at,
            LobbyEntry.left_at,
            LobbyEntry.outcome,
        )
        .join_from(LobbyEntry, Participant, Participant.id == LobbyEntry.participant_id)
        .join(Block, Block.id == LobbyEntry.block_id)
        .where(LobbyEntry.study_id == study.id, *whom)
        .order_by(LobbyEntry.entered_at, LobbyEntry.id)
    ).all()
    codes = {person.id: person.public_id for person in people}
    seat_of: dict[int, int] = {}  # pair -> block position, from either seat's block
    lost: Counter[int] = Counter()  # block position -> paired blocks now with the agent
    positions: set[int] = set()
    for person in people:
        for b in person.blocks:
            if b.opponent != machine.HUMAN:
                continue
            positions.add(b.position)
            if b.pair_id is not None:
                seat_of[b.pair_id] = b.position
                lost[b.position] += b.partner_kind == "agent_fallback"
    pairs = session.execute(
        select(Pair.id, Pair.made_at, Pair.first_id, Pair.second_id, Pair.ended_at, Pair.end_reason)
        .where(Pair.study_id == study.id)
        .order_by(Pair.made_at, Pair.id)
    ).all()
    blocks = {
        k: schemas.LobbyBlock(
            block=k,
            waiting=[],
            pairs_made=0,
            pairs=[],
            fallbacks=schemas.LobbyFallbacks(
                agent=0, skipped=0, partner_lost=lost[k], left=0, idle=0
            ),
            waits=0,
            mean_wait_seconds=None,
            max_wait_seconds=None,
        )
        for k in sorted(positions | {e.position for e in entries})
    }
    waits: dict[int, list[float]] = {k: [] for k in blocks}
    fresh = now - timedelta(seconds=p.human.lobby_idle_seconds)
    for e in entries:
        block = blocks[e.position]
        if e.outcome is None:
            block.waiting.append(
                schemas.LobbyWaiter(
                    participant_id=e.public_id,
                    block=e.position,
                    waited_seconds=_seconds(now, e.entered_at),
                    seen_seconds_ago=_seconds(now, e.seen_at),
                    silent=e.seen_at < fresh,
                )
            )
            continue
        if e.outcome in ("paired", "fallback", "skip"):
            waits[e.position].append((e.left_at - e.entered_at).total_seconds())
        field = {"fallback": "agent", "skip": "skipped"}.get(e.outcome, e.outcome)
        if field in ("agent", "skipped", "left", "idle"):
            setattr(block.fallbacks, field, getattr(block.fallbacks, field) + 1)
    for pair in pairs:
        if pair.id not in seat_of:
            continue  # both seats withdrawn, or test data left out
        seats = [codes.get(pair.first_id), codes.get(pair.second_id)]
        if None in (pair.first_id, pair.second_id) and pair.end_reason != "finished":
            state = "withdrawn"
        else:
            state = "playing" if pair.ended_at is None else pair.end_reason
        block = blocks[seat_of[pair.id]]
        block.pairs.append(
            schemas.LobbyPair(
                block=block.block, made_at=pair.made_at, participant_ids=seats, state=state
            )
        )
        block.pairs_made += 1
    for k, block in blocks.items():
        block.waiting.sort(key=lambda w: -w.waited_seconds)
        if waits[k]:
            block.waits = len(waits[k])
            block.mean_wait_seconds = round(sum(waits[k]) / len(waits[k]), 1)
            block.max_wait_seconds = round(max(waits[k]), 1)
    return schemas.Lobby(
        max_wait_seconds=p.human.max_wait_seconds,
        lobby_idle_seconds=p.human.lobby_idle_seconds,
        fallback=p.human.fallback,
        blocks=list(blocks.values()),
    )


#: How many of the latest refused enrolments the monitor lists.
RECENT_REFUSALS = 20


def refusals(session: Session, study: Study) -> schemas.Refusals:
    """Enrolments refused for who they claimed to be: counts by reason, and the latest."""
    counts = dict(
        session.execute(
            select(EnrolmentRefusal.reason, func.count())
            .where(EnrolmentRefusal.study_id == study.id)
            .group_by(EnrolmentRefusal.reason)
        ).all()
    )
    latest = session.execute(
        select(EnrolmentRefusal.at, EnrolmentRefusal.reason, EnrolmentRefusal.participant_public_id)
        .where(EnrolmentRefusal.study_id == study.id)
        .order_by(EnrolmentRefusal.id.desc())
        .limit(RECENT_REFUSALS)
    )
    return schemas.Refusals(
        counts={reason: counts.get(reason, 0) for reason in schemas.REFUSAL_REASONS},
        latest=[
            schemas.Refusal(at=at, reason=reason, participant_id=public_id)
            for at, reason, public_id in latest
        ],
    )


def withdraw(
    session: Session,
    keys: ServerKey,
    participant: Participant,
    reason: str,
    now: datetime,
    enrol_window: float,
) -> Withdrawal:
    """Delete every row of a participant's, so that their bytes go too (``services.erasure``),
    and log that (and only that) it happened; rate-limit rows whose window has passed go too.
    Then call ``erasure.empty_wal``."""
    step = funnel_step(participant)  # before their blocks go
    study, recruitment = participant.study, participant.recruitment_id
    log = Withdrawal(
        study_id=participant.study_id,
        participant_public_id=participant.public_id,
        withdrawn_at=now,
        reason=reason,
        rows_deleted=erasure.delete_rows(session, participant.id),
        step=step,
        recruitment_sha256=(
            keys.keyed_hash(study, "recruitment", recruitment) if recruitment else None
        ),
    )
    session.add(log)
    ratelimit.forget_expired(session, now, enrol_window)
    session.flush()
    erasure.give_back_pages(session)
    erasure.append_to_log_file(session, erasure.Entry.of(log, study.code))
    session.commit()
    session.expunge_all()
    return log


def withdrawals(session: Session, study: Study) -> list[Withdrawal]:
    return list(
        session.scalars(
            select(Withdrawal).where(Withdrawal.study_id == study.id).order_by(Withdrawal.id)
        )
    )
