"""The experimenter's area, behind the admin token: studies, links, monitor, withdrawals."""

from fastapi import APIRouter, Request

from server import schemas
from server.deps import AdminDep, DatabaseDep, NowDep, PoolDep
from server.errors import ServiceError
from server.models import Study
from server.services import admin, erasure, participants, studies
from study_protocol import ProtocolError, parse_protocol

router = APIRouter(prefix="/api/admin", tags=["admin"], dependencies=[AdminDep])


def _study_admin(request: Request, study: Study) -> schemas.StudyAdmin:
    return schemas.StudyAdmin(
        code=study.code,
        name=study.name,
        protocol_sha256=study.protocol_sha256,
        artefacts=study.artefacts,
        created_at=study.created_at,
        participant_link=f"{str(request.base_url).rstrip('/')}/?study={study.code}",
        participants=len(study.participants),
    )


@router.get("/studies", response_model=list[schemas.StudyAdmin])
def list_studies(request: Request, db: DatabaseDep):
    with db() as session:
        return [_study_admin(request, s) for s in studies.list_studies(session)]


@router.post("/studies", response_model=schemas.StudyAdmin, status_code=201)
def create_study(request: Request, body: schemas.StudyCreate, db: DatabaseDep, now: NowDep):
    try:
        loaded = parse_protocol(body.protocol)
    except ProtocolError as error:
        raise ServiceError(str(error)) from None
    with db() as session:
        return _study_admin(request, studies.create_study(session, loaded, now))


@router.get("/studies/{code}", response_model=schemas.StudyAdmin)
def read_study(request: Request, code: str, db: DatabaseDep):
    with db() as session:
        return _study_admin(request, studies.study_by_code(session, code))


@router.get("/studies/{code}/monitor", response_model=schemas.Monitor)
def monitor(code: str, db: DatabaseDep, pool: PoolDep, now: NowDep):
    """Progress as of now: timeouts that fell due are resolved first (one participant per short
    transaction), then read from a snapshot without the write lock."""
    with db.read() as session:
        study = studies.study_by_code(session, code)
    admin.resolve_overdue(db, pool, study, now)
    with db.read() as session:
        return admin.monitor(session, study, now)


@router.delete(
    "/studies/{code}/participants/{participant_id}",
    response_model=schemas.WithdrawalPublic,
    responses={503: {"model": schemas.Message, "description": "the log cannot be written"}},
)
def withdraw(
    code: str,
    participant_id: str,
    db: DatabaseDep,
    now: NowDep,
    body: schemas.Withdraw | None = None,
):
    reason = (body or schemas.Withdraw()).reason
    with db() as session:
        study = studies.study_by_code(session, code)
        participant = participants.find(session, study, participant_id)
        log = admin.withdraw(session, participant, reason, now)
    erasure.empty_wal(db)  # outside the session: it takes the lock for each try
    return log


@router.get("/studies/{code}/withdrawals", response_model=list[schemas.WithdrawalPublic])
def withdrawals(code: str, db: DatabaseDep):
    with db() as session:
        return [
            schemas.WithdrawalPublic.model_validate(w)
            for w in admin.withdrawals(session, studies.study_by_code(session, code))
        ]
