"""Play: start a block, send the move for turn k, resume after a pause."""

from fastapi import APIRouter

from agents.rules import TURNS
from server import schemas
from server.deps import NowDep, ParticipantDep, PoolDep, SessionDep, SettingsDep
from server.errors import Conflict
from server.services import game, ratelimit, views

router = APIRouter(prefix="/api/game", tags=["game"])


@router.get("", response_model=schemas.GameView)
def read_game(participant: ParticipantDep, session: SessionDep, pool: PoolDep, now: NowDep):
    game.advance(session, pool, participant, now)
    if participant.stage != "play":
        raise Conflict(f"the participant is at {participant.stage}, not playing")
    return views.game_view(session, participant, now)


@router.post("/start", response_model=schemas.ParticipantState)
def start_block(participant: ParticipantDep, session: SessionDep, now: NowDep):
    game.start_block(session, participant, now)
    return views.participant_state(session, participant, now)


@router.post("/resume", response_model=schemas.ParticipantState)
def resume(participant: ParticipantDep, session: SessionDep, pool: PoolDep, now: NowDep):
    game.advance(session, pool, participant, now)
    game.resume(session, participant, now)
    return views.participant_state(session, participant, now)


@router.post(
    "/moves",
    response_model=schemas.MoveResult,
    responses={409: {"model": schemas.Message, "description": "the turn is not open"}},
)
def move(
    body: schemas.MoveCreate,
    participant: ParticipantDep,
    session: SessionDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
):
    ratelimit.spend_move(
        session, participant, now, settings.move_rate_limit, settings.move_rate_window_seconds
    )
    turn = game.submit_move(session, pool, participant, game.Move(**body.model_dump()), now)
    round_ = turn.round
    ended = turn.index == TURNS and round_.ended_at is not None
    return schemas.MoveResult(
        turn=views.turn_public(turn),
        round_result=views.round_result(participant, round_) if ended else None,
        state=views.participant_state(session, participant, now),
    )
