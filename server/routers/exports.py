"""CSV exports for the experimenter (behind the admin token)."""

from typing import Literal

from fastapi import APIRouter
from fastapi.responses import Response

from server.deps import AdminDep, DatabaseDep, NowDep, PoolDep
from server.services import admin, export, studies

router = APIRouter(prefix="/api/admin/studies", tags=["export"], dependencies=[AdminDep])


@router.get(
    "/{code}/export/{kind}.csv",
    response_class=Response,
    response_model=None,  # CSV text, described below rather than by a JSON schema
    responses={200: {"content": {"text/csv": {}}, "description": "one CSV table"}},
)
def export_csv(
    code: str,
    kind: Literal["rounds", "turns", "surveys", "participants"],
    db: DatabaseDep,
    pool: PoolDep,
    now: NowDep,
) -> Response:
    with db() as session:
        study = studies.study_by_code(session, code)
        admin.advance_study(session, pool, study, now)
        text = export.export_csv(session, study, kind)
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{study.code}-{kind}.csv"'},
    )
