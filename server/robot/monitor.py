"""The experimenter's monitor, for a robot study: each session live (the monitor's ``robot``).

Per session: the participant, the block running and its policy, trials ended and interrupted
per block, the trial set up or running, the robot link's state and the last decision's time.
Read from the monitor's snapshot with five queries for the whole study, whatever its size;
the funnel and the participants' table count robot participants as any others (their blocks
carry the same counters).
"""

from __future__ import annotations

from collections import Counter
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server import schemas
from server.models import Block, Participant, Study
from server.robot.models import RobotSession, Step, Trial
from server.services.studies import protocol_of


def _link(seen: datetime | None, now: datetime, timeout: float) -> tuple[str, float | None]:
    """(never | connected | silent, seconds since the robot's last message), as the tablet."""
    if seen is None:
        return "never", None
    ago = (now - seen).total_seconds()
    return ("connected" if ago <= timeout else "silent"), round(ago, 1)


def robot_monitor(
    session: Session, study: Study, now: datetime, include_simulated: bool
) -> schemas.RobotMonitor | None:
    """The study's robot sessions as of now (None for a web study); simulated ones only with
    ``include_simulated``, as the participants."""
    protocol = protocol_of(study)
    if not protocol.is_robot:
        return None
    whom = RobotSession.study_id == study.id
    if not include_simulated:
        whom = whom & Participant.simulated.is_(False)
    sessions = session.execute(
        select(
            RobotSession.id,
            RobotSession.link_seen_at,
            RobotSession.pause_until,
            Participant.id.label("participant"),
            Participant.public_id,
            Participant.simulated,
            Participant.stage,
            Participant.current_block,
        )
        .join(Participant, Participant.id == RobotSession.participant_id)
        .where(whom)
        .order_by(RobotSession.id)
    ).all()
    ids = [s.id for s in sessions]
    blocks: dict[int, list] = {}
    for b in session.execute(
        select(Block.participant_id, Block.id, Block.position, Block.opponent, Block.rounds,
               Block.rounds_played, Block.artefact_sha256)
        .where(Block.participant_id.in_([s.participant for s in sessions]))
        .order_by(Block.participant_id, Block.position)
    ):  # fmt: skip
        blocks.setdefault(b.participant_id, []).append(b)
    counts: Counter[tuple[int, str]] = Counter()
    for block_id, status, n in session.execute(
        select(Trial.block_id, Trial.status, func.count())
        .where(Trial.session_id.in_(ids))
        .group_by(Trial.block_id, Trial.status)
    ):
        counts[block_id, status] = n
    open_trials = {
        t.session_id: t
        for t in session.execute(
            select(Trial.session_id, Trial.id, Trial.index, Trial.attempt, Trial.status,
                   Trial.block_id)
            .where(Trial.session_id.in_(ids), Trial.status.in_(("ready", "running")))
        )
    }  # fmt: skip
    last_decision = dict(
        session.execute(
            select(Trial.session_id, func.max(Step.received_at))
            .join(Trial, Trial.id == Step.trial_id)
            .where(Trial.session_id.in_(ids))
            .group_by(Trial.session_id)
        ).all()
    )
    timeout = protocol.robot.link_timeout_seconds
    rows, links = [], Counter()
    for s in sessions:
        link, ago = _link(s.link_seen_at, now, timeout)
        mine = blocks.get(s.participant, [])
        current = next((b for b in mine if b.position == s.current_block), None)
        trial = open_trials.get(s.id)
        decided = last_decision.get(s.id)
        if s.stage != "complete":
            links[link] += 1
        rows.append(
            schemas.RobotSessionProgress(
                session=s.id,
                participant_id=s.public_id,
                simulated=s.simulated,
                stage=s.stage,
                current_block=s.current_block,
                policy=current.opponent if current and s.stage != "complete" else None,
                artefact_sha256=current.artefact_sha256 if current else None,
                blocks=[
                    schemas.RobotBlockProgress(
                        position=b.position,
                        policy=b.opponent,
                        trials=b.rounds,
                        ended=b.rounds_played,
                        interrupted=counts[b.id, "interrupted"],
                    )
                    for b in mine
                ],
                trials_ended=sum(b.rounds_played for b in mine),
                trials_interrupted=sum(counts[b.id, "interrupted"] for b in mine),
                trial=(
                    schemas.RobotTrialNow(
                        id=trial.id, index=trial.index, attempt=trial.attempt, status=trial.status
                    )
                    if trial is not None
                    else None
                ),
                link=link,
                link_seconds_since=ago,
                last_decision_at=decided,
                last_decision_seconds_since=(
                    round((now - decided).total_seconds(), 1) if decided is not None else None
                ),
                pause_until=s.pause_until,
            )
        )
    return schemas.RobotMonitor(
        link_timeout_seconds=timeout,
        links={k: links[k] for k in ("connected", "silent", "never")},
        running=sum(1 for t in open_trials.values() if t.status == "running"),
        sessions=rows,
    )
