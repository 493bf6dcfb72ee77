"""Enrolment and the participant's pages: demographics, instructions, survey, debrief."""

from fastapi import APIRouter, Header

from server import schemas
from server.deps import DatabaseDep, NowDep, PoolDep, TokenDep
from server.services import game, participants, views
from server.services.studies import study_by_code

router = APIRouter(prefix="/api", tags=["participant"])


@router.get("/studies/{code}", response_model=schemas.StudyPublic)
async def read_study(code: str, db: DatabaseDep):
    def work(session):
        return views.study_public(study_by_code(session, code))

    return await db.run(work)


@router.post(
    "/studies/{code}/participants", response_model=schemas.ParticipantEnrolled, status_code=201
)
async def enroll(
    code: str,
    body: schemas.ParticipantCreate,
    db: DatabaseDep,
    now: NowDep,
    user_agent: str | None = Header(default=None),
):
    def work(session):
        study = study_by_code(session, code)
        participant, token = participants.enroll(session, study, body.url_params, user_agent, now)
        return schemas.ParticipantEnrolled(
            token=token, state=views.participant_state(session, participant, now)
        )

    return await db.run(work)


@router.get("/participant", response_model=schemas.ParticipantState)
async def read_state(token: TokenDep, db: DatabaseDep, pool: PoolDep, now: NowDep):
    def work(session):
        participant = participants.by_token(session, token)
        game.advance(session, pool, participant, now)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post("/participant/demographics", response_model=schemas.ParticipantState)
async def demographics(body: schemas.Demographics, token: TokenDep, db: DatabaseDep, now: NowDep):
    def work(session):
        participant = participants.by_token(session, token)
        participants.record_demographics(session, participant, body.age, body.gender)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post("/participant/instructions", response_model=schemas.ParticipantState)
async def instructions(token: TokenDep, db: DatabaseDep, now: NowDep):
    def work(session):
        participant = participants.by_token(session, token)
        participants.finish_instructions(session, participant)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post("/participant/survey", response_model=schemas.ParticipantState)
async def survey(body: schemas.SurveySubmit, token: TokenDep, db: DatabaseDep, now: NowDep):
    def work(session):
        participant = participants.by_token(session, token)
        participants.record_survey(session, participant, body.block, body.responses, now)
        return views.participant_state(session, participant, now)

    return await db.run(work)


@router.post("/participant/debrief", response_model=schemas.ParticipantState)
async def debrief(token: TokenDep, db: DatabaseDep, now: NowDep):
    def work(session):
        participant = participants.by_token(session, token)
        participants.finish_debrief(session, participant, now)
        return views.participant_state(session, participant, now)

    return await db.run(work)
