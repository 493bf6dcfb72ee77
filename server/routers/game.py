"""Play: start a block, send the move for turn k, resume after a pause."""

import itertools
import os
import signal
import sys

from fastapi import APIRouter

from agents.rules import TURNS
from server import schemas
from server.deps import GameRoute, PlayDep
from server.errors import Conflict
from server.services import game, views
from server.services.participants import by_token

router = APIRouter(prefix="/api/game", tags=["game"], route_class=GameRoute)
_committed_moves = itertools.count(1)


@router.get("", response_model=schemas.GameView)
async def read_game(play: PlayDep):
    now = play.now

    def work(session):
        participant = by_token(session, play.token, now)
        game.advance(session, play.pool, participant, now, commit=False)
        session.commit()  # the timeouts resolved and the participant's activity
        if participant.stage != "play":
            raise Conflict(f"the participant is at {participant.stage}, not playing")
        return views.game_view(session, participant, now)

    return await play.db.run_core(work)


@router.post("/start", response_model=schemas.ParticipantState)
async def start_block(play: PlayDep):
    now = play.now

    def work(session):
        participant = by_token(session, play.token, now)
        game.start_block(session, participant, now)
        return views.participant_state(session, participant, now)

    return await play.db.run_core(work)


@router.post("/resume", response_model=schemas.ParticipantState)
async def resume(play: PlayDep):
    now = play.now

    def work(session):
        participant = by_token(session, play.token, now)
        game.advance(session, play.pool, participant, now, commit=False)  # resume commits both
        game.resume(session, participant, now)
        return views.participant_state(session, participant, now)

    return await play.db.run_core(work)


@router.post(
    "/moves",
    response_model=schemas.MoveResult,
    responses={409: {"model": schemas.Message, "description": "the turn is not open"}},
)
async def move(body: schemas.MoveCreate, play: PlayDep):
    now, settings = play.now, play.settings

    def work(session):
        participant = by_token(session, play.token, now)
        round_, turn = game.play_move(
            session, play.pool, participant, game.Move(**body.model_dump()), now,
            settings.move_rate_limit, settings.move_rate_window_seconds,
        )  # fmt: skip
        ended = turn.index == TURNS and round_.ended_at is not None
        return schemas.MoveResult(
            turn=views.turn_public(turn),
            round_result=views.round_result(participant, round_) if ended else None,
            state=views.participant_state(session, participant, now),
        )

    result = await play.db.run_core(work)
    if settings.test_crash_after_moves == next(_committed_moves):
        _crash_before_answering(result, body)
    return result


def _crash_before_answering(result: schemas.MoveResult, move: schemas.MoveCreate) -> None:
    """The test hook of ``Settings.test_crash_after_moves``: the move is committed, its answer
    is lost. Says which move on stderr, for the test to check."""
    key = f"{move.block} {move.round} {move.turn} {move.action}"
    print(f"crash-after-commit {result.state.participant_id} {key}", file=sys.stderr, flush=True)
    os.killpg(os.getpgrp(), signal.SIGKILL)
