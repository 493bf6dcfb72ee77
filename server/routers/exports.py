"""CSV exports for the experimenter (behind the admin token), streamed from a child process."""

from typing import Literal

from fastapi import APIRouter
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from server.deps import AdminDep, DatabaseDep, JobsDep, NowDep, PoolDep, SettingsDep
from server.services import admin, export, studies

router = APIRouter(prefix="/api/admin/studies", tags=["export"], dependencies=[AdminDep])


@router.get(
    "/{code}/export/{kind}.csv",
    response_class=StreamingResponse,
    response_model=None,  # CSV text, described below rather than by a JSON schema
    responses={200: {"content": {"text/csv": {}}, "description": "one CSV table"}},
)
async def export_csv(
    code: str,
    kind: Literal["rounds", "turns", "surveys", "participants"],
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
    settings: SettingsDep,
    jobs: JobsDep,
) -> StreamingResponse:
    """The table as of now: timeouts that fell due are resolved first (a participant at a
    time), then one snapshot is written out as it is read, without the write lock."""

    def prepare():
        with db.read() as session:
            study = studies.study_by_code(session, code)
        admin.resolve_overdue(db, pool, study, now)
        return study

    study = await run_in_threadpool(prepare)
    rows = jobs.stream(
        export.write_export, settings.database_url, study.code, kind, now.isoformat()
    )
    return StreamingResponse(
        rows,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{study.code}-{kind}.csv"'},
    )
