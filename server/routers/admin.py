"""The experimenter's area, behind the admin token: protocols, studies and their status,
previews, links, monitor, withdrawals."""

import json
import logging
import os
import threading

from fastapi import APIRouter, Request, Response

from server import schemas
from server.deps import AdminDep, DatabaseDep, KeysDep, NowDep, PoolDep, SettingsDep
from server.errors import ServiceError
from server.models import Study
from server.services import admin, erasure, participants, recruitment, studies
from study_protocol import ProtocolError, parse_protocol, texts
from study_protocol.loader import Untrusted, canonical_json

router = APIRouter(prefix="/api/admin", tags=["admin"], dependencies=[AdminDep])


def _study_admin(request: Request, study: Study) -> schemas.StudyAdmin:
    return schemas.StudyAdmin(
        code=study.code,
        name=study.name,
        protocol_sha256=study.protocol_sha256,
        artefacts=study.artefacts,
        created_at=study.created_at,
        participant_link=studies.participant_link(str(request.base_url).rstrip("/"), study),
        participants=sum(not p.simulated for p in study.participants),
        status=study.status,
        target_finished=studies.target_of(study),
    )


def _parse(protocol: dict, db, settings):
    """A protocol from the API, its artefacts only those this server may serve (see
    ``study_protocol.loader.Untrusted``)."""
    with db.read() as session:
        known = studies.served_artefacts(session)
    return parse_protocol(protocol, untrusted=Untrusted(settings.artefacts_dir, known))


def _loaded(protocol: dict, db, settings):
    try:
        return _parse(protocol, db, settings)
    except ProtocolError as error:
        raise ServiceError(str(error)) from None


@router.post("/protocols/check", response_model=schemas.ProtocolCheck)
def check_protocol(body: schemas.StudyCreate, db: DatabaseDep, settings: SettingsDep):
    """Validate a draft as a study would be made from it: every problem by its field, with the
    schema's message; or the protocol in full (defaults filled in), its hash, its expected
    duration and the texts' numbers that its settings contradict."""
    try:
        loaded = _parse(body.protocol, db, settings)
    except ProtocolError as error:
        return schemas.ProtocolCheck(
            problems=[
                schemas.ProtocolProblem(field=p.field, message=p.message) for p in error.problems
            ]
        )
    duration = texts.duration(loaded.protocol)
    return schemas.ProtocolCheck(
        problems=[],
        protocol=json.loads(canonical_json(loaded.protocol)),
        sha256=loaded.sha256,
        warnings=[
            schemas.ProtocolProblem(field=c.field, message=c.message)
            for c in texts.contradictions(loaded.protocol)
        ],
        minutes=round(duration.minutes, 1),
        at_most_minutes=round(duration.at_most_minutes, 1),
    )


@router.get("/opponents", response_model=list[schemas.ShippedOpponent])
def shipped_opponents():
    """The shipped study opponents (every seed of every type) a protocol may choose from."""
    return admin.shipped_opponents()


@router.get("/studies", response_model=list[schemas.StudyAdmin])
def list_studies(request: Request, db: DatabaseDep):
    with db() as session:
        return [_study_admin(request, s) for s in studies.list_studies(session)]


@router.post("/studies", response_model=schemas.StudyAdmin, status_code=201)
def create_study(
    request: Request,
    body: schemas.StudyCreate,
    db: DatabaseDep,
    now: NowDep,
    pool: PoolDep,
    settings: SettingsDep,
):
    loaded = _loaded(body.protocol, db, settings)
    with db() as session:
        study = studies.create_study(session, loaded, now)
        pool.preload(studies.opponent_artefacts(study))
        return _study_admin(request, study)


@router.post("/previews", response_model=schemas.StudyAdmin, status_code=201)
def create_preview(
    request: Request, body: schemas.StudyCreate, db: DatabaseDep, now: NowDep, settings: SettingsDep
):
    """A throwaway study of a draft, for the experimenter to play as a participant: never
    listed, exported or analysed with the studies, and deleted after a day."""
    loaded = _loaded(body.protocol, db, settings)
    with db() as session:
        studies.purge_previews(session, now)
        return _study_admin(request, studies.create_study(session, loaded, now, preview=True))


@router.get("/studies/{code}", response_model=schemas.StudyAdmin)
def read_study(request: Request, code: str, db: DatabaseDep):
    with db() as session:
        return _study_admin(request, studies.study_by_code(session, code))


@router.patch("/studies/{code}", response_model=schemas.StudyAdmin)
def change_status(request: Request, code: str, body: schemas.StudyStatus, db: DatabaseDep):
    """Open, pause or close the study, or raise its target. Paused and closed studies enrol
    nobody new (409, with a reason for the person refused); those already in play on. Closed is
    final, but for a study that closed itself at its target: raised, it may open again."""
    with db() as session:
        study = studies.study_by_code(session, code)
        study = studies.set_status(session, study, body.status, body.target_finished)
        return _study_admin(request, study)


@router.get("/studies/{code}/protocol.json", response_model=dict)
def study_protocol(code: str, db: DatabaseDep):
    """The study's protocol as it was made (every field), to save or to start a new one from."""
    with db.read() as session:
        return json.loads(studies.study_by_code(session, code).protocol_json)


@router.get("/studies/{code}/monitor", response_model=schemas.Monitor)
def monitor(
    code: str, db: DatabaseDep, pool: PoolDep, now: NowDep, include_simulated: bool = False
):
    """Progress as of now: timeouts that fell due are resolved first (one participant per short
    transaction), then read from a snapshot without the write lock. Simulated participants
    (test data) are left out of the counts unless ``include_simulated``."""
    with db.read() as session:
        study = studies.study_by_code(session, code)
    admin.resolve_overdue(db, pool, study, now)
    with db.read() as session:
        return admin.monitor(session, study, now, include_simulated)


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
    keys: KeysDep,
    settings: SettingsDep,
    body: schemas.Withdraw | None = None,
):
    reason = (body or schemas.Withdraw()).reason
    with db() as session:
        study = studies.study_by_code(session, code)
        participant = participants.find(session, study, participant_id)
        log = admin.withdraw(
            session, keys, participant, reason, now, settings.enrol_rate_window_seconds
        )
    erasure.empty_wal(db)  # outside the session: it takes the lock for each try
    return log


@router.get("/studies/{code}/withdrawals", response_model=list[schemas.WithdrawalPublic])
def withdrawals(code: str, db: DatabaseDep):
    with db() as session:
        return [
            schemas.WithdrawalPublic.model_validate(w)
            for w in admin.withdrawals(session, studies.study_by_code(session, code))
        ]


@router.get("/studies/{code}/bonus", response_model=schemas.BonusSummary)
def bonus_summary(code: str, db: DatabaseDep):
    """What the bonus file pays: finishers, total (409 when the protocol sets no bonus)."""
    with db.read() as session:
        b = recruitment.bonus(session, studies.study_by_code(session, code))
    return schemas.BonusSummary(
        bonus_per_point=b.rate,
        participants=len(b.rows),
        total=b.total_cents / recruitment.CENTS,
        without_id=b.without_id,
    )


@router.get(
    "/studies/{code}/export/bonus.csv",
    response_class=Response,
    response_model=None,
    responses={200: {"content": {"text/csv": {}}, "description": "participant_id,amount"}},
)
def bonus_file(code: str, db: DatabaseDep) -> Response:
    """The bonus file for the platform's bulk bonus: ``participant_id,amount``, one line per
    finisher with a recruitment id (their points times ``participation.bonus_per_point``)."""
    with db.read() as session:
        study = studies.study_by_code(session, code)
        b = recruitment.bonus(session, study)
    return Response(
        b.csv(),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{study.code}-bonus.csv"'},
    )


@router.post("/studies/{code}/platform-statuses", response_model=schemas.PlatformStatusesImported)
def import_platform_statuses(code: str, body: schemas.PlatformStatuses, db: DatabaseDep):
    """Mark participants with their submission's status from the platform's export (Prolific:
    RETURNED, TIMED-OUT, APPROVED, ...), shown in the monitor and participants.csv."""
    with db() as session:
        study = studies.study_by_code(session, code)
        result = recruitment.import_statuses(session, study, body.csv)
    return schemas.PlatformStatusesImported(
        matched=result.matched, unmatched=result.unmatched, statuses=result.statuses
    )


#: How fast the console's simulated participants answer: a tenth of a person's reaction time.
TEST_TIME_SCALE = 0.1


@router.post(
    "/studies/{code}/simulations", response_model=schemas.SimulationStarted, status_code=202
)
def start_simulation(
    request: Request, code: str, body: schemas.SimulationRequest, db: DatabaseDep,
    settings: SettingsDep,
):  # fmt: skip
    """Test the study (or a preview of a draft) with a handful of simulated participants, who
    play it through over this server's own HTTP API in the background (``corridor simulate``'s
    bots, marked as test data: the monitor shows them with "include simulated")."""
    from bots.driver import Simulation, SimulationError, policy_named, simulate

    with db.read() as session:
        study = studies.study_by_code(session, code)
        if study.status != "open":
            raise ServiceError(f"study {code} is {study.status}: it enrols nobody, test data too")
    sim = Simulation(
        base_url=str(request.base_url).rstrip("/"),
        study=study.code,
        participants=body.participants,
        policy=policy_named("non_te"),
        concurrency=body.participants,
        seed=int.from_bytes(os.urandom(4)),
        time_scale=TEST_TIME_SCALE,
        admin_token=settings.admin_token,
    )

    def run() -> None:
        try:
            simulate(sim)
        except SimulationError as error:  # the server's log says why; the monitor shows who played
            logging.getLogger("corridor.console").warning("the test of study %s: %s", code, error)

    threading.Thread(target=run, daemon=True, name="console-test").start()
    return schemas.SimulationStarted(
        participants=body.participants,
        message=f"{body.participants} simulated participants are playing study {code}",
    )
