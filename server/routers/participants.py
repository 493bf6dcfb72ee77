"""A study's public page, a link's arrival and enrolment (the participant's later requests:
``server.play.routes``)."""

from fastapi import APIRouter, Header, Request, Response

from server import schemas
from server.deps import DatabaseDep, KeysDep, NowDep, PoolDep, SettingsDep
from server.errors import ServiceError
from server.play import unit, views
from server.services import participants, ratelimit
from server.services.studies import study_by_code

router = APIRouter(prefix="/api", tags=["participant"])


@router.get("/studies/{code}", response_model=schemas.StudyPublic)
async def read_study(code: str, db: DatabaseDep):
    def work(session):
        return views.study_public(study_by_code(session, code))

    return await db.run(work)


def _counted(session, code, network, now, settings, keys, decide):
    """The study locked, one enrolment request of ``network`` counted against its limit, then
    ``decide(study)``: ``(study, its answer)``. A refusal is committed with its count (and the
    refusal's log row) before it is raised, so refused requests count against the limit too."""
    study = study_by_code(session, code)
    participants.lock_study(session, study)
    try:
        ratelimit.spend_enrolment(
            session, study, keys.keyed_hash(study, "address", network), now,
            settings.enrol_rate_limit, settings.enrol_rate_window_seconds,
        )  # fmt: skip
        return study, decide(study)
    except ServiceError:
        session.commit()
        raise


@router.post(
    "/studies/{code}/participants",
    response_model=schemas.ParticipantEnrolled,
    status_code=201,
    responses={200: {"model": schemas.ParticipantEnrolled, "description": "already enrolled"}},
)
async def enroll(
    code: str,
    body: schemas.ParticipantCreate,
    request: Request,
    response: Response,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    keys: KeysDep,
    user_agent: str | None = Header(default=None),
):
    """Enrol on consent. A retried request (same request id) is the same participant (200,
    same token), and so is a returner whose link carries the recruitment id *and* the session
    id of their first enrolment; the recruitment id alone is refused (409), as are finished
    and withdrawn people."""
    network = ratelimit.client_network(request.client.host if request.client else "unknown")

    def work(session):
        _, enrolment = _counted(
            session, code, network, now, settings, keys,
            lambda study: participants.enroll(
                session, keys, study, body.url_params, body.request_id, user_agent, now,
                simulated=body.simulated,
                address_sha256=keys.keyed_hash(study, "address", network),
            ),
        )  # fmt: skip
        return enrolment

    enrolment = await db.run(work)
    if not enrolment.new:
        response.status_code = 200
    state = await unit.run(db, pool, enrolment.token, now, views.participant_state)
    return schemas.ParticipantEnrolled(token=enrolment.token, state=state)


@router.post("/studies/{code}/arrivals", response_model=schemas.Arrived)
async def arrive(
    code: str,
    body: schemas.Arrival,
    request: Request,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    keys: KeysDep,
):
    """A link opened, before its consent page: refused now (4xx, the reason in words) if it
    cannot enrol — the study paused or closed, a finished or withdrawn id, a required id
    missing — so nobody reads and agrees to a consent for nothing. A returner whose link
    proves them (recruitment id and the session id of their first enrolment) gets their token
    back and carries on. Counts against the enrolment rate limit like an enrolment."""
    network = ratelimit.client_network(request.client.host if request.client else "unknown")

    def work(session):
        study, returning = _counted(
            session, code, network, now, settings, keys,
            lambda study: participants.admit(session, keys, study, body.url_params, None, now),
        )  # fmt: skip
        if returning is None:
            session.commit()
            return None
        return participants.returner(session, keys, study, returning, now)

    enrolment = await db.run(work)
    if enrolment is None:
        return schemas.Arrived(returning=False)
    state = await unit.run(db, pool, enrolment.token, now, views.participant_state)
    return schemas.Arrived(returning=True, token=enrolment.token, state=state)
