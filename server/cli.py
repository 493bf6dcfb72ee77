"""``corridor serve``: migrate the database, make sure a study of the protocol exists, serve."""

from __future__ import annotations

import argparse
import json
import os
import secrets
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path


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
    parser.add_argument(
        "--workers",
        type=int,
        help="uvicorn worker processes (default 1; more need PostgreSQL, see docs/deployment.md)",
    )
    parser.add_argument(
        "--trusted-proxies",
        metavar="ADDRESSES",
        help="comma-separated addresses of reverse proxies whose X-Forwarded-For names the "
        "client (default: none, the header is ignored; see docs/deployment.md)",
    )
    parser.set_defaults(run=serve)

    backup_parser = subparsers.add_parser(
        "backup",
        help="copy a live study database consistently",
        description="Copy the database as of one moment while the server keeps running: SQLite "
        "through its online backup API (then integrity-checked), PostgreSQL through pg_dump.",
    )
    backup_parser.add_argument("destination", help="new file to write")
    backup_parser.add_argument("--db", help="database URL (default: CORRIDOR_DATABASE_URL)")
    backup_parser.set_defaults(run=run_backup)

    restore_parser = subparsers.add_parser(
        "restore",
        help="restore a backup into a new database; withdrawn participants stay deleted",
        description="Copy a backup made by `corridor backup` into a new SQLite file or an empty "
        "PostgreSQL database, then delete again every participant withdrawn in the given logs "
        "and the backup's own (a SQLite database's log file beside the new file is read too).",
    )
    restore_parser.add_argument("backup", help="file written by corridor backup")
    restore_parser.add_argument(
        "--db", help="database to restore into (default: CORRIDOR_DATABASE_URL); must be new"
    )
    restore_parser.add_argument(
        "--withdrawals",
        action="append",
        default=[],
        metavar="LOG",
        help="the live database's URL, or a withdrawal log file, whose withdrawals to re-apply "
        "(may be repeated)",
    )
    restore_parser.set_defaults(run=run_restore)

    check_parser = subparsers.add_parser(
        "check",
        help="verify a study database's integrity",
        description="Check every round has 5 turns that follow the rules, scores add up, and "
        "blocks are complete or flagged. Exit status 1 when an error is found.",
    )
    check_parser.add_argument("--db", help="database URL (default: CORRIDOR_DATABASE_URL)")
    check_parser.add_argument("--json", action="store_true", help="print the report as JSON")
    check_parser.set_defaults(run=run_check)

    export_parser = subparsers.add_parser(
        "export",
        help="write a study's exports (rounds, turns, surveys, participants) or its archive",
        description="The study's exports as the console's download buttons give them, from one "
        "snapshot of the database (the server may keep running): rounds.csv, turns.csv, "
        "surveys.csv and participants.csv into --out; or, with --archive, the ZIP archive "
        "from which `corridor analyze report` makes the study's report again.",
    )
    export_parser.add_argument("--study", required=True, metavar="CODE", help="the study's code")
    export_parser.add_argument("--db", help="database URL (default: CORRIDOR_DATABASE_URL)")
    target = export_parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--out", type=Path, help="folder for the four CSV files")
    target.add_argument("--archive", type=Path, help="ZIP file to write (de-identified)")
    export_parser.add_argument(
        "--include-unfinished",
        action="store_true",
        help="also the participants who did not finish (the CSVs hold everybody's rows anyway; "
        "this is for --archive, whose analysis/ holds the finished participants' by default)",
    )
    export_parser.add_argument(
        "--include-simulated",
        action="store_true",
        help="also simulated participants (test data; marked in participants.csv)",
    )
    export_parser.set_defaults(run=run_export)


def settings_problem(error) -> str:
    """A settings validation error (an option or CORRIDOR_* variable) in one line."""
    return "; ".join(
        f"{'.'.join(str(p) for p in e['loc'])}: {e['msg'].removeprefix('Value error, ')}"
        for e in error.errors()
    )


@contextmanager
def secret_errors():
    """The server's secret cannot be read or made: one line naming the file or variable."""
    from corridor import CommandError
    from server.keys import SecretError

    try:
        yield
    except SecretError as error:
        raise CommandError(str(error)) from None


def ensure_study(sessions, loaded):
    """The newest study of this protocol, created when the database has none."""
    from sqlalchemy import select

    from server.models import Study
    from server.services.studies import create_study

    with sessions() as session:
        study = session.scalar(
            select(Study)
            .where(Study.protocol_sha256 == loaded.sha256, Study.preview.is_(False))
            .order_by(Study.id.desc())
            .limit(1)
        )
        return study or create_study(session, loaded, datetime.now(UTC))


def warn_without_completion(sessions) -> None:
    """One line per study still enrolling that gives its participants neither a completion
    code nor a redirect: a recruitment platform would not know they finished."""
    from server.services.studies import list_studies, protocol_of

    with sessions() as session:
        for study in list_studies(session):
            protocol = protocol_of(study)
            completion = protocol.completion
            if (
                not protocol.is_robot  # a lab session: the experimenter sees it through
                and study.status != "closed"
                and completion.code is None
                and completion.redirect_url is None
            ):
                print(
                    f"Warning: study {study.code} ({study.name!r}) gives participants no "
                    "completion code or redirect (protocol: completion.code, .redirect_url)",
                    flush=True,
                )


@contextmanager
def database_errors(url: str, verb: str):
    """A database URL that does not parse or a database that cannot be reached: one line."""
    from sqlalchemy.exc import SQLAlchemyError

    from corridor import CommandError
    from server.services.backup import BackupError, display, parse

    try:
        parse(url)
        yield
    except (BackupError, SQLAlchemyError) as error:
        reason = " ".join(str(error).split())
        raise CommandError(f"cannot {verb} {display(url)}: {reason}") from None


def serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from corridor import CommandError
    from server.app import create_app, freeze_startup_heap
    from server.services.studies import participant_link
    from server.settings import Settings
    from study_protocol import ProtocolError, load_protocol

    overrides = {
        key: value
        for key, value in (
            ("host", args.host),
            ("port", args.port),
            ("database_url", args.db),
            ("protocol_file", args.protocol),
            ("workers", args.workers),
            ("trusted_proxies", args.trusted_proxies),
        )
        if value is not None
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as error:
        raise CommandError(settings_problem(error)) from None
    try:
        loaded = load_protocol(settings.protocol_file)
    except ProtocolError as error:
        raise CommandError(str(error)) from None
    # This start's id: its first worker to serve reopens the turns a stop cut off.
    settings = settings.model_copy(update={"start_id": secrets.token_hex(8)})
    with database_errors(settings.database_url, "open"), secret_errors():
        app = create_app(settings)
        study = ensure_study(app.state.sessions, loaded)
        warn_without_completion(app.state.sessions)
    base = f"http://{settings.host}:{settings.port}"
    print(f"Study {study.name!r} (code {study.code}, protocol {loaded.sha256[:12]})", flush=True)
    # A token of one's own (the environment's) is not printed: logs and terminals are seen.
    token = "***" if settings.admin_token else app.state.admin_token
    mask = " (the token in CORRIDOR_ADMIN_TOKEN)" if settings.admin_token else ""
    print(f"Experimenter: {base}/admin.html#token={token}{mask}", flush=True)
    if loaded.protocol.is_robot:
        print(f"Trial runner (tablet): {base}/robot.html#token={token}{mask}", flush=True)
    else:
        print(f"Participants: {participant_link(base, study)}", flush=True)
    # Browsers and bots keep connections open between turns; do not drop them after 5 s idle.
    # Warnings only, and no access log: below that level it was never shown, yet each answer
    # still built its line's parts.
    options = {"host": settings.host, "port": settings.port, "log_level": "warning"}
    options.update(access_log=False, timeout_keep_alive=30)
    # uvicorn trusts X-Forwarded-For from 127.0.0.1 unless told otherwise: behind a proxy that
    # passes the header on, one client could then be any number of addresses.
    proxies = settings.trusted_proxies.strip()
    options.update(proxy_headers=bool(proxies), forwarded_allow_ips=proxies or None)
    if settings.workers > 1:
        # Each worker builds its own app from the same settings, handed over in the
        # environment; the token is fixed here so that every worker accepts the same one.
        settings = settings.model_copy(update={"admin_token": app.state.admin_token})
        os.environ.update(settings.as_environment())
        app.state.engine.dispose()
        uvicorn.run(
            "server.app:create_served_app", factory=True, workers=settings.workers, **options
        )
    else:
        freeze_startup_heap()
        uvicorn.run(app, **options)
    return 0


def _database_url(args) -> str:
    from server.settings import Settings

    return args.db or Settings().database_url


def run_backup(args: argparse.Namespace) -> int:
    from corridor import CommandError
    from server.services.backup import BackupError, backup, display

    url = _database_url(args)
    try:
        written = backup(url, Path(args.destination))
    except BackupError as error:
        raise CommandError(str(error)) from None
    print(f"backed up {display(url)} to {written} ({written.stat().st_size} bytes)")
    return 0


def run_restore(args: argparse.Namespace) -> int:
    from corridor import CommandError
    from server.services.backup import BackupError, display, restore

    url = _database_url(args)
    try:
        restored = restore(Path(args.backup), url, args.withdrawals)
    except BackupError as error:
        raise CommandError(str(error)) from None
    print(f"restored {args.backup} to {display(url)}")
    print(f"withdrawal logs read: the backup's, {', '.join(restored.logs) or 'no other'}")
    erased = ", ".join(restored.erased) or "none was in the backup"
    print(f"{restored.entries} participants withdrawn in all; deleted again: {erased}")
    if not restored.logs:
        print("no log newer than the backup: name the live database with --withdrawals")
    return 0


def run_check(args: argparse.Namespace) -> int:
    from sqlalchemy import inspect

    from corridor import CommandError
    from server.db import Sessions, make_engine
    from server.services.backup import display, sqlite_path
    from server.services.integrity import check

    url = _database_url(args)
    with database_errors(url, "read"):
        if url.startswith("sqlite") and not sqlite_path(url).is_file():
            raise CommandError(f"no database file {sqlite_path(url)}")
        engine = make_engine(url)
        if "turns" not in inspect(engine).get_table_names():
            raise CommandError(f"{display(url)} is not a Corridor database (no turns table)")
        with Sessions(engine)() as session:
            report = check(session)
    print(json.dumps(report.to_dict(), indent=2) if args.json else report.to_text())
    return 0 if report.ok else 1


def run_export(args: argparse.Namespace) -> int:
    from sqlalchemy import inspect, select
    from sqlalchemy.orm import Session

    from corridor import CommandError
    from server.db import make_engine
    from server.models import Study
    from server.services import report
    from server.services.backup import display, sqlite_path
    from server.services.export import exports_of, real_participants, write_csv

    url = _database_url(args)
    now = datetime.now(UTC)
    with database_errors(url, "read"):
        if url.startswith("sqlite") and not sqlite_path(url).is_file():
            raise CommandError(f"no database file {sqlite_path(url)}")
        engine = make_engine(url, read_only=True)
        try:
            if "studies" not in inspect(engine).get_table_names():
                raise CommandError(f"{display(url)} is not a Corridor database (no studies table)")
            with engine.connect() as connection, connection.begin():
                study = Session(connection).scalar(select(Study).where(Study.code == args.study))
                if study is None:
                    raise CommandError(f"{display(url)} has no study {args.study!r}")
                if args.archive is None:
                    keep = None if args.include_simulated else real_participants(connection, study)
                    args.out.mkdir(parents=True, exist_ok=True)
                    counts = {}
                    for kind in exports_of(study):
                        with open(args.out / f"{kind}.csv", "wb") as out:
                            counts[kind] = write_csv(connection, study, kind, now, out, keep)
        finally:
            engine.dispose()
    if args.archive is not None:
        if args.include_simulated:
            raise CommandError("--include-simulated goes with --out: the archive is of real data")
        args.archive.parent.mkdir(parents=True, exist_ok=True)
        with open(args.archive, "wb") as out:
            report.write_archive(out, url, args.study, now.isoformat(), args.include_unfinished)
        print(f"wrote {args.archive}")
        return 0
    print(
        f"wrote {', '.join(f'{kind}.csv ({n} rows)' for kind, n in counts.items())} in {args.out}"
    )
    return 0
