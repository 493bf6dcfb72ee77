"""``corridor serve``: migrate the database, make sure a study of the protocol exists, serve."""

from __future__ import annotations

import argparse
from datetime import UTC, datetime


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the study server and participant web UI",
        description="Run the study server. Settings also come from CORRIDOR_* variables "
        "(CORRIDOR_DATABASE_URL, CORRIDOR_ADMIN_TOKEN, ...); options given here win.",
    )
    parser.add_argument("--host", help="interface to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port (default 8000)")
    parser.add_argument("--db", help="SQLAlchemy database URL (default: ./corridor.sqlite)")
    parser.add_argument(
        "--protocol", help="protocol file of the study to run (default: the shipped default)"
    )
    parser.set_defaults(run=serve)


def ensure_study(sessions, loaded):
    """The newest study of this protocol, created when the database has none."""
    from sqlalchemy import select

    from server.models import Study
    from server.services.studies import create_study

    with sessions() as session:
        study = session.scalar(
            select(Study)
            .where(Study.protocol_sha256 == loaded.sha256)
            .order_by(Study.id.desc())
            .limit(1)
        )
        return study or create_study(session, loaded, datetime.now(UTC))


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from corridor import CommandError
    from server.app import create_app
    from server.settings import Settings
    from study_protocol import ProtocolError, load_protocol

    overrides = {
        key: value
        for key, value in (
            ("host", args.host),
            ("port", args.port),
            ("database_url", args.db),
            ("protocol_file", args.protocol),
        )
        if value is not None
    }
    settings = Settings(**overrides)
    try:
        loaded = load_protocol(settings.protocol_file)
    except ProtocolError as error:
        raise CommandError(str(error)) from None
    app = create_app(settings)
    study = ensure_study(app.state.sessions, loaded)
    base = f"http://{settings.host}:{settings.port}"
    print(f"Study {study.name!r} (code {study.code}, protocol {loaded.sha256[:12]})", flush=True)
    print(f"Experimenter: {base}/admin.html#token={app.state.admin_token}", flush=True)
    print(f"Participants: {base}/?study={study.code}", flush=True)
    # Browsers and bots keep connections open between turns; do not drop them after 5 s idle.
    uvicorn.run(
        app, host=settings.host, port=settings.port, log_level="warning", timeout_keep_alive=30
    )
    return 0
