"""``corridor check``: what must hold in a study database, checked row by row.

Errors (the data is wrong): an ended round without exactly 5 resolved turns 1..5, positions that
do not chain from turn to turn, an outcome or success that the rules do not give, scores that do
not add up (per round, cumulative, and per block), a finished block without all its rounds, an
unfinished block the participant has moved past, an
unended round anywhere but at the front of a participant's current block, a completed
participant with an unfinished block or a missing survey. A robot study's blocks hold trials,
not rounds (:func:`_check_robot_block`): each trial ended once (its interrupted attempts count
for nothing) with its 5 decisions, an outcome and successes that the rules give, the block's
score and count adding up, a trial open only at the front of the participant's current block.
Flags (worth a look, not wrong): blocks left incomplete by participants who stopped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from agents import rules
from server.models import Block, Participant, Round, Study, SurveyResponse
from server.robot.models import RobotSession, Step, Trial


@dataclass
class Report:
    studies: int = 0
    participants: int = 0
    blocks: int = 0
    rounds: int = 0
    turns: int = 0
    trials: int = 0  # a robot study's (attempts included)
    errors: list[str] = field(default_factory=list)
    flags: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_dict(self) -> dict:
        return {**self.__dict__, "ok": self.ok}

    def to_text(self) -> str:
        lines = [
            f"{self.studies} studies, {self.participants} participants, {self.blocks} blocks, "
            f"{self.rounds} rounds, {self.turns} turns"
            + (f", {self.trials} robot trials" if self.trials else "")
            + " checked: "
            + ("OK" if self.ok else f"{len(self.errors)} errors"),
            *(f"error: {e}" for e in self.errors),
            *(f"flag: {f}" for f in self.flags),
        ]
        return "\n".join(lines)


def _check_round(where: str, r: Round, report: Report) -> None:
    turns = [t for t in r.turns if t.resolved_at is not None]
    report.turns += len(turns)
    expected = list(range(1, (rules.TURNS if r.ended_at else len(turns)) + 1))
    if [t.index for t in turns] != expected:
        report.errors.append(
            f"{where}: resolved turns {[t.index for t in turns]}, not {expected[0]}..{expected[-1]}"
            if expected
            else f"{where}: no turn resolved"
        )
        return
    if r.ended_at is None and len(r.turns) - len(turns) != 1:
        report.errors.append(f"{where}: open round without exactly one open turn")
        return
    if r.ended_at is not None and len(r.turns) != rules.TURNS:
        report.errors.append(f"{where}: {len(r.turns)} turns, not {rules.TURNS}")
        return
    p1, p2 = (
        rules.start_position("p1", r.participant_start),
        rules.start_position("p2", r.opponent_start),
    )
    for t in turns:
        before = (t.participant_x_before, t.participant_y_before, t.opponent_x_before)
        if before != (p1.x, p1.y, p2.x) or t.opponent_y_before != p2.y:
            report.errors.append(f"{where} turn {t.index}: positions do not chain")
            return
        p1 = rules.move("p1", p1, t.participant_action)
        p2 = rules.move("p2", p2, t.opponent_action)
        if (p1.x, p1.y, p2.x, p2.y) != (
            t.participant_x_after,
            t.participant_y_after,
            t.opponent_x_after,
            t.opponent_y_after,
        ):
            report.errors.append(f"{where} turn {t.index}: positions after differ from the rules")
            return
    if r.ended_at is None:
        return
    outcome = rules.outcome(p1, p2)
    if r.outcome != outcome:
        report.errors.append(f"{where}: outcome {r.outcome}, the rules give {outcome}")
    if r.participant_success != rules.success(r.participant_objective, outcome) or (
        r.opponent_success != rules.success(r.opponent_objective, outcome)
    ):
        report.errors.append(f"{where}: success does not follow from objectives and outcome")
    if r.timed_out_turns != sum(bool(t.timed_out) for t in turns):
        report.errors.append(f"{where}: timed_out_turns does not count the timed-out turns")


def _check_robot_block(
    who: str, p: Participant, b: Block, trials: list, steps: dict[int, int], report: Report
) -> list:
    """A robot block's trials (by index, then attempt): the ended ones, checked."""
    where = f"{who} block {b.position}"
    report.trials += len(trials)
    ended = [t for t in trials if t.status == "ended"]
    if [t.index for t in ended] != list(range(1, len(ended) + 1)):
        report.errors.append(f"{where}: ended trials are not numbered 1, 2, ... once each")
    mine = theirs = 0
    for t in trials:
        at = f"{where} trial {t.index} attempt {t.attempt}"
        if t.status in ("ready", "running"):
            front = t is trials[-1] and p.stage == "play" and p.current_block == b.position
            if not front:
                report.errors.append(f"{at}: {t.status}, and not the trial being run")
            continue
        if t.status != "ended":
            continue  # interrupted: kept, counts for nothing
        if steps.get(t.id, 0) != rules.TURNS:
            report.errors.append(
                f"{at}: ended with {steps.get(t.id, 0)} of {rules.TURNS} decisions"
            )
        if t.final_outcome not in ("meet", "pass") or t.judged_outcome not in ("meet", "pass"):
            report.errors.append(f"{at}: ended without a judged and a final outcome")
            continue
        if (t.participant_success, t.opponent_success) != (
            rules.success(t.participant_objective, t.final_outcome),
            rules.success(t.opponent_objective, t.final_outcome),
        ):
            report.errors.append(f"{at}: success does not follow from objectives and outcome")
        mine += int(bool(t.participant_success))
        theirs += int(bool(t.opponent_success))
    if (b.participant_score, b.opponent_score) != (mine, theirs):
        report.errors.append(
            f"{where}: block score {b.participant_score}:{b.opponent_score}, "
            f"its trials add up to {mine}:{theirs}"
        )
    if b.rounds_played != len(ended):
        report.errors.append(f"{where}: {b.rounds_played} trials counted, {len(ended)} ended")
    return ended


def _check_block(
    who: str,
    p: Participant,
    b: Block,
    report: Report,
    trials: list | None = None,
    steps: dict[int, int] | None = None,
) -> None:
    where = f"{who} block {b.position}"
    if trials is not None:  # a robot session's block
        ended = _check_robot_block(who, p, b, trials, steps, report)
        _check_block_end(where, p, b, ended, report, "trials")
        return
    mine = theirs = 0
    ended = [r for r in b.round_rows if r.ended_at is not None]
    report.rounds += len(b.round_rows)
    for position, r in enumerate(b.round_rows, start=1):
        at = f"{where} round {r.index}"
        if r.index != position:
            report.errors.append(f"{at}: rounds are not numbered 1, 2, ...")
        _check_round(at, r, report)
        if r.ended_at is None:
            front = r is b.round_rows[-1] and p.stage == "play" and p.current_block == b.position
            if not front:
                report.errors.append(f"{at}: not ended, and not the round being played")
            continue
        mine += int(bool(r.participant_success))
        theirs += int(bool(r.opponent_success))
        if (r.participant_score, r.opponent_score) != (mine, theirs):
            report.errors.append(f"{at}: scores {r.participant_score}:{r.opponent_score} after it, "
                                 f"the successes add up to {mine}:{theirs}")  # fmt: skip
    if (b.participant_score, b.opponent_score) != (mine, theirs):
        report.errors.append(
            f"{where}: block score {b.participant_score}:{b.opponent_score}, "
            f"its rounds add up to {mine}:{theirs}"
        )
    _check_block_end(where, p, b, ended, report, "rounds")


def _check_block_end(
    where: str, p: Participant, b: Block, ended: list, report: Report, what: str
) -> None:
    if b.finished_at is not None and len(ended) != b.rounds:
        report.errors.append(f"{where}: finished with {len(ended)} of {b.rounds} {what}")
    if b.finished_at is None:
        passed = b.position < p.current_block or (
            b.position == p.current_block and p.stage in ("survey", "debrief", "complete")
        )
        if passed:
            report.errors.append(f"{where}: unfinished, yet the participant moved past it")
        else:
            report.flags.append(
                f"{where}: incomplete ({len(ended)} of {b.rounds} {what}; participant at {p.stage})"
            )


def check(session: Session) -> Report:
    report = Report()
    report.studies = len(session.scalars(select(Study.id)).all())
    surveyed = {
        (pid, bid)
        for pid, bid in session.execute(
            select(SurveyResponse.participant_id, SurveyResponse.block_id).distinct()
        )
    }
    query = (
        select(Participant)
        .order_by(Participant.study_id, Participant.arrival_index)
        .options(
            selectinload(Participant.blocks)
            .selectinload(Block.round_rows)
            .selectinload(Round.turns)
        )
    )
    robot = set(session.scalars(select(RobotSession.participant_id)))
    trials: dict[int, list] = {}
    for t in session.scalars(select(Trial).order_by(Trial.block_id, Trial.index, Trial.attempt)):
        trials.setdefault(t.block_id, []).append(t)
    steps = dict(session.execute(select(Step.trial_id, func.count()).group_by(Step.trial_id)).all())
    for p in session.scalars(query):
        report.participants += 1
        who = f"participant {p.public_id}"
        for b in p.blocks:
            report.blocks += 1
            if p.id in robot:
                _check_block(who, p, b, report, trials.get(b.id, []), steps)
            else:
                _check_block(who, p, b, report)
            skipped = b.rounds == 0  # a human block nobody came to (human.fallback skip)
            if (
                p.stage == "complete"
                and b.position > 0
                and not skipped
                and (p.id, b.id) not in surveyed
            ):
                report.errors.append(f"{who} block {b.position}: completed without its survey")
    return report
