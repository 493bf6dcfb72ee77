"""The study's data for the experimenter (behind the admin token): CSV exports, the report, the
archive, each made in a child process; and the monitor's live plot. The report's stylesheet is
public (it is the analysis package's CSS, nothing of a study's)."""

from importlib import resources
from typing import Literal

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from server import schemas
from server.deps import AdminDep, DatabaseDep, JobsDep, NowDep, PoolDep, RecentDep, SettingsDep
from server.errors import Conflict
from server.models import Study
from server.services import admin, export, live_types, progress, report, studies

router = APIRouter(prefix="/api/admin/studies", tags=["export"], dependencies=[AdminDep])
public = APIRouter(prefix="/api", tags=["export"])


async def _current(code: str, db, pool, now) -> Study:
    """The study, its timeouts that fell due resolved first (a participant at a time), so that
    what is read next is as of now."""

    def prepare():
        with db.read() as session:
            study = studies.study_by_code(session, code)
        admin.resolve_overdue(db, pool, study, now)
        return study

    return await run_in_threadpool(prepare)


@router.get(
    "/{code}/export/{kind}.csv",
    response_class=StreamingResponse,
    response_model=None,  # CSV text, described below rather than by a JSON schema
    responses={200: {"content": {"text/csv": {}}, "description": "one CSV table"}},
)
async def export_csv(
    code: str,
    kind: Literal["rounds", "turns", "surveys", "participants", "switches", "track"],
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    jobs: JobsDep,
    include_simulated: bool = False,
) -> StreamingResponse:
    """The table as of now, one snapshot written out as it is read, without the write lock.
    Simulated participants (test data) only with ``include_simulated``, marked in
    participants.csv's ``simulated`` column."""
    study = await _current(code, db, pool, now)
    if kind not in export.sources_of(study):
        if kind == "switches":
            raise Conflict(f"study {code} has no adaptive block: it has no switches export")
        raise Conflict(f"study {code} is a web study: it has no {kind} export (a robot study's)")
    rows = jobs.stream(
        export.write_export,
        settings.database_url,
        study.code,
        kind,
        now.isoformat(),
        include_simulated,
    )
    return StreamingResponse(
        rows,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{study.code}-{kind}.csv"'},
    )


@router.get(
    "/{code}/report.html",
    response_class=Response,  # HTML, described below (errors stay JSON, as everywhere)
    response_model=None,
    responses={200: {"content": {"text/html": {}}, "description": "the analysis report"}},
)
async def report_page(
    request: Request,
    code: str,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    jobs: JobsDep,
    include_unfinished: bool = False,
    include_simulated: bool = False,
) -> HTMLResponse:
    """`corridor analyze report` of the study's data as of now: the finished participants'
    (``include_unfinished``: everybody's; simulated ones only with ``include_simulated``).
    409 while the data cannot be analysed, with why."""
    study = await _current(code, db, pool, now)
    job = jobs.stream(
        report.write_report,
        settings.database_url,
        study.code,
        now.isoformat(),
        include_unfinished,
        str(request.url_for("report_stylesheet")),
        include_simulated,
    )
    status, _, page = b"".join([chunk async for chunk in job]).partition(b"\n")
    if status != b"200":
        raise Conflict(page.decode())
    return HTMLResponse(page)


@router.get(
    "/{code}/archive.zip",
    response_class=StreamingResponse,
    response_model=None,
    responses={200: {"content": {"application/zip": {}}, "description": "the study's archive"}},
)
async def archive(
    code: str,
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    jobs: JobsDep,
    include_unfinished: bool = False,
    identifiers: bool = False,
) -> StreamingResponse:
    """Everything needed to make the report again elsewhere: the exports and the analysed rows
    of the finished participants (``include_unfinished``: everybody), protocol, opponents,
    withdrawals, README. De-identified unless ``identifiers``: no recruitment id, link
    parameter or user agent."""
    study = await _current(code, db, pool, now)
    data = jobs.stream(
        report.write_archive,
        settings.database_url,
        study.code,
        now.isoformat(),
        include_unfinished,
        identifiers,
    )
    return StreamingResponse(
        data,
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="corridor-{study.code}.zip"'},
    )


@router.get("/{code}/success-over-rounds", response_model=schemas.SuccessOverRounds)
async def success_over_rounds(code: str, db: DatabaseDep, now: NowDep, recent: RecentDep):
    """The monitor's live plot: success per opponent, condition and round index, kept for a few
    seconds (see ``services.progress``)."""

    def read():
        with db.read() as session:
            return progress.success_over_rounds(session, studies.study_by_code(session, code), now)

    return await recent.get(code, now, lambda: run_in_threadpool(read))


@router.get("/{code}/types", response_model=schemas.StudyTypes)
async def types(
    code: str, request: Request, db: DatabaseDep, now: NowDep, include_simulated: bool = False
):
    """The monitor's live types: per participant and block, the posterior over the agent types
    they play like, from the rounds ended so far (each poll scores only the rounds that ended
    since the last, within a time budget; see ``services.live_types``). Simulated participants
    only with ``include_simulated``."""
    cache = request.app.state.type_cache

    def read():
        with db.read() as session:
            study = studies.study_by_code(session, code)
            return live_types.study_types(session, study, cache, now, include_simulated)

    return await run_in_threadpool(read)


@public.get(
    "/report.css",
    name="report_stylesheet",
    response_class=Response,
    response_model=None,
    responses={200: {"content": {"text/css": {}}, "description": "the report's CSS"}},
)
async def report_stylesheet() -> Response:
    """``analysis.report.stylesheet()``, read from the package without importing the analysis
    into the server process."""
    css = resources.files("analysis").joinpath("report.css").read_text()
    return Response(css, media_type="text/css")
