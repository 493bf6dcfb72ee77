"""The app factory: migrations first, then the API under /api and the participant UI at /."""

from __future__ import annotations

import asyncio
import gc
import logging
import secrets
from contextlib import asynccontextmanager, suppress
from datetime import UTC, datetime

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from server.db import Checkpointer, Sessions, make_engine, migrate
from server.deps import system_clock
from server.errors import ServiceError, TooManyRequests
from server.faults import CrashAfterMoves
from server.keys import ServerKey
from server.offload import Jobs
from server.opponents import OpponentPool
from server.play import routes as play
from server.robot import router as robot_routes
from server.routers import admin, exports, participants
from server.schemas import Message
from server.security import AdminGate, SecurityMiddleware
from server.services import studies
from server.services.live_types import TypeCache
from server.services.progress import Recent
from server.services.restarts import HEARTBEAT_SECONDS, beat, reopen_interrupted_turns
from server.settings import Settings, get_settings

log = logging.getLogger("corridor")

#: Every error an API route may answer with: a JSON body with a readable ``detail``.
ERROR_RESPONSES = {
    code: {"model": Message, "description": why}
    for code, why in (
        (400, "the request breaks a rule of the study"),
        (401, "token missing or wrong"),
        (404, "no such study or participant"),
        (409, "the request does not fit the current state"),
        (413, "body too large"),
        (415, "body not JSON"),
        (422, "body or parameters malformed"),
        (429, "too many requests"),
    )
}


async def _beat(sessions: Sessions) -> None:
    try:
        await sessions.run(lambda session: beat(session, datetime.now(UTC)))
    except Exception:  # a busy or lost database: the next beat will do
        log.exception("heartbeat not written")


#: A served app deletes the previews past their lifetime this often (and as it starts).
PURGE_SECONDS = 600.0


def _purge_previews(session) -> None:
    studies.purge_previews(session, datetime.now(UTC))
    session.commit()


@asynccontextmanager
async def _heartbeat(app: FastAPI):
    """Reopen the turns a stop cut off (the first worker of a start), then note every few
    seconds while serving that the server is up (see services.restarts). Only for a server
    that ``corridor serve`` started (it names the start); an app in a test does neither."""
    start_id = app.state.settings.start_id
    if start_id is None:
        yield
        return
    reopened = await app.state.sessions.run(
        lambda session: reopen_interrupted_turns(
            session, app.state.pool, datetime.now(UTC), start_id
        )
    )
    if reopened:
        print(f"Reopened {reopened} turns left open when the server stopped", flush=True)

    async def beating():
        while True:
            await _beat(app.state.sessions)
            await asyncio.sleep(HEARTBEAT_SECONDS)

    async def purging():
        while True:
            await asyncio.sleep(PURGE_SECONDS)
            try:
                await app.state.sessions.run(_purge_previews)
            except Exception:  # a busy database: the next round will do
                log.exception("previews not purged")

    task = asyncio.create_task(beating())
    purge = asyncio.create_task(purging())
    try:
        yield
    finally:
        for running in (task, purge):
            running.cancel()
            with suppress(asyncio.CancelledError):
                await running
        await _beat(app.state.sessions)  # a clean stop: up until now


@asynccontextmanager
async def _lifespan(app: FastAPI):
    """While serving: SQLite's log checkpointed apart from the requests (server.db.Checkpointer),
    the opponents of the studies in use loaded in the background, and the heartbeat of a
    server that ``corridor serve`` started."""
    engine = app.state.engine
    if app.state.pool.preloads:
        app.state.pool.preload(await app.state.sessions.run(studies.artefacts_in_use))
    checkpointer = None
    if engine.dialect.name == "sqlite" and engine.url.database not in (None, "", ":memory:"):
        checkpointer = Checkpointer(engine.url.database)
        checkpointer.start()
    try:
        async with _heartbeat(app):
            yield
    finally:
        if checkpointer is not None:
            checkpointer.stop()


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    migrate(settings.database_url)
    keys = ServerKey.load(settings.secret_key, settings.key_file())
    app = FastAPI(
        title="Corridor study server",
        description="Participants play the corridor dilemma against shipped opponents; "
        "experimenters create studies, monitor them and export the data.",
        version="1",
        lifespan=_lifespan,
    )
    app.state.settings = settings
    app.state.clock = system_clock  # what a request's time is (tests set their own clock)
    app.state.engine = make_engine(settings.database_url)
    app.state.sessions = Sessions(
        app.state.engine, make_engine(settings.database_url, read_only=True)
    )
    # A server that ``corridor serve`` started loads its studies' opponents before their first
    # moves; an app in a test loads each on first use (most never play against one).
    app.state.pool = OpponentPool(preloads=settings.start_id is not None)
    app.state.jobs = Jobs(niceness=settings.job_niceness)
    app.state.recent = Recent()
    app.state.type_cache = TypeCache()  # the monitor's live types (services.live_types)
    app.state.admin_token = settings.admin_token or secrets.token_urlsafe(18)
    app.state.started_at = datetime.now(UTC)
    app.state.keys = keys
    with app.state.sessions() as session:  # a preview link passed around stops enrolling
        _purge_previews(session)

    @app.exception_handler(ServiceError)
    def _service_error(_request: Request, error: ServiceError):
        headers = None
        if isinstance(error, TooManyRequests):
            headers = {"Retry-After": str(error.retry_after)}
        return JSONResponse(
            {"detail": error.message}, status_code=error.status_code, headers=headers
        )

    @app.exception_handler(RequestValidationError)
    def _validation_error(_request: Request, error: RequestValidationError):
        detail = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in error.errors()
        )
        return JSONResponse({"detail": detail or "invalid request"}, status_code=422)

    # The participant's routes first: a request is matched against the routes in order, and
    # most are moves.
    for router in (play.router, participants.router, admin.router, exports.router, exports.public):
        app.include_router(router, responses=ERROR_RESPONSES)
    robot_routes.mount(app, ERROR_RESPONSES)

    @app.get("/admin", include_in_schema=False)
    def _admin_page():
        return RedirectResponse("/admin.html")

    app.mount("/", StaticFiles(directory=settings.static_dir, html=True), name="static")
    if settings.test_crash_after_moves is not None:  # tests only (server.faults)
        app.add_middleware(CrashAfterMoves, n=settings.test_crash_after_moves)
    # The last added is the outermost: the security headers go on the gate's answers too.
    app.add_middleware(AdminGate, token=app.state.admin_token, limit=settings.admin_token_failures)
    app.add_middleware(SecurityMiddleware, max_body_bytes=settings.max_body_bytes)
    return app


def freeze_startup_heap() -> None:
    """Keep what start-up made (modules, the ORM's mappers, caches) out of full collections.

    A full garbage collection walks every tracked object; under load on the test machine one
    such walk of the start-up heap (~200k objects) stopped the event loop for 90–160 ms every
    half minute or so, and the moves caught behind it made the p99. Frozen objects are skipped.
    """
    gc.collect()
    gc.freeze()


def create_served_app() -> FastAPI:
    """The app of a uvicorn worker process: :func:`create_app`, its start-up heap frozen."""
    app = create_app()
    freeze_startup_heap()
    return app
