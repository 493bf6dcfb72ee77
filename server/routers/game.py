"""Play: start a block, send the move for turn k, resume after a pause."""

from fastapi import APIRouter

from agents.rules import TURNS
from server import schemas
from server.deps import DatabaseDep, NowDep, PoolDep, SettingsDep, TokenDep
from server.errors import Conflict
from server.services import game, views
from server.services.participants import by_token

router = APIRouter(prefix="/api/game", tags=["game"])


@router.get("", response_model=schemas.GameView)
async def read_game(token: TokenDep, db: DatabaseDep, pool: PoolDep, now: NowDep):
    def work(session):
        participant = by_token(session, token)
        game.advance(session, pool, participant, now)
        if participant.stage != "play":
            raise Conflict(f"the participant is at {participant.stage}, not playing")
        return views.game_view(session, participant, now)

    return await db.run(work)


@router.post("/start", response_model=schemas.ParticipantState)
async def start_block(token: TokenDep, db: DatabaseDep, now: NowDep):
    def work(session):
        participant = by_token(session, token)
        game.start_block(session, participant, now)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post("/resume", response_model=schemas.ParticipantState)
async def resume(token: TokenDep, db: DatabaseDep, pool: PoolDep, now: NowDep):
    def work(session):
        participant = by_token(session, token)
        game.advance(session, pool, participant, now, commit=False)  # resume commits both
        game.resume(session, participant, now)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post(
    "/moves",
    response_model=schemas.MoveResult,
    responses={409: {"model": schemas.Message, "description": "the turn is not open"}},
)
async def move(
    body: schemas.MoveCreate,
    token: TokenDep,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
):
    def work(session):
        participant = by_token(session, token)
        turn = game.play_move(
            session, pool, participant, game.Move(**body.model_dump()), now,
            settings.move_rate_limit, settings.move_rate_window_seconds,
        )  # fmt: skip
        round_ = turn.round
        ended = turn.index == TURNS and round_.ended_at is not None
        return schemas.MoveResult(
            turn=views.turn_public(turn),
            round_result=views.round_result(participant, round_) if ended else None,
            state=views.participant_state(session, participant, now),
        )

    return await db.run(work)
