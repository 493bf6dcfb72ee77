"""``corridor backup``: a consistent copy of a live database; ``corridor restore``: a copy back
into a new database, with every withdrawal logged since re-applied.

SQLite: the online backup API copies every page under one read transaction, so the copy is the
database as of one moment even while the server writes (WAL mode lets those writes go on); the
copy is then checked with ``PRAGMA integrity_check``. PostgreSQL: ``pg_dump`` (one snapshot),
``pg_restore`` back.

A backup older than a withdrawal still holds the participant's rows. The restore therefore
re-applies the withdrawal logs it is given (the live database's, or its log file; and the
backup's own) to the restored copy, then rewrites the copy so that the deleted bytes are gone
(SQLite VACUUM, PostgreSQL VACUUM FULL).
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import subprocess
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine, create_engine, inspect
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError

from server.db import Sessions, driver_url, make_engine, migrate
from server.keys import private_file
from server.services import erasure


class BackupError(Exception):
    pass


#: ``scheme://user:PASSWORD@``: what to mask in a URL that does not parse.
_PASSWORD = re.compile(r"(://[^:/@]*:)[^@]*@")


def parse(url: str) -> URL:
    """The URL as SQLAlchemy reads it (``postgres://`` too); a clear error if it is none."""
    try:
        return make_url(driver_url(url))
    except (ArgumentError, ValueError, TypeError) as error:
        raise BackupError(f"not a database URL: {_masked(url)!r} ({error})") from None


def _masked(url: str) -> str:
    return _PASSWORD.sub(r"\1***@", url)


def display(url: str) -> str:
    """The URL for messages: its password masked."""
    try:
        return parse(url).render_as_string(hide_password=True)
    except BackupError:
        return _masked(url)


def sqlite_path(url: str) -> Path:
    database = parse(url).database
    if not database or database == ":memory:":
        raise BackupError(f"{url} is not a SQLite file")
    return Path(database)


def backup(url: str, destination: Path) -> Path:
    destination = Path(destination)
    if destination.exists():
        raise BackupError(f"{destination} exists already; choose a new file")
    kind = parse(url).get_backend_name()
    if kind == "sqlite":
        return _backup_sqlite(sqlite_path(url), destination)
    if kind == "postgresql":
        return _backup_postgresql(url, destination)
    raise BackupError(f"no backup for {kind} databases")


def _backup_sqlite(source: Path, destination: Path) -> Path:
    if not source.is_file():
        raise BackupError(f"no database file {source}")
    partial = destination.with_name(destination.name + ".partial")
    private_file(partial)  # every participant's data: the owner's alone
    src = sqlite3.connect(source, timeout=30)
    try:
        tables = {r[0] for r in src.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "turns" not in tables:
            raise BackupError(f"{source} is not a Corridor database (no turns table)")
        dst = sqlite3.connect(partial)
        try:
            src.backup(dst)  # all pages in one step: one consistent snapshot
            result = dst.execute("PRAGMA integrity_check").fetchone()[0]
            dst.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
        finally:
            dst.close()
    except sqlite3.DatabaseError as error:
        partial.unlink(missing_ok=True)
        raise BackupError(f"cannot back up {source}: {error}") from None
    finally:
        src.close()
    if result != "ok":
        partial.unlink(missing_ok=True)
        raise BackupError(f"the copy failed SQLite's integrity check: {result}")
    partial.rename(destination)
    return destination


def _backup_postgresql(url: str, destination: Path) -> Path:
    private_file(destination)  # pg_dump writes into it, keeping its mode
    try:
        _pg_tool("pg_dump", url, "--format=custom", "--file", str(destination))
    except BackupError:
        destination.unlink(missing_ok=True)
        raise
    return destination


def _pg_tool(name: str, url: str, *args: str) -> None:
    """Run pg_dump or pg_restore on the database at ``url``; its complaint in one line."""
    tool = shutil.which(name)
    if tool is None:
        raise BackupError(f"{name} is not installed (Debian: postgresql-client)")
    parsed = parse(url)
    # The password goes in the environment, not on a command line other users can read.
    env = dict(os.environ)
    if parsed.password is not None:
        env["PGPASSWORD"] = str(parsed.password)
    plain = parsed.set(drivername="postgresql", password=None).render_as_string()
    try:
        done = subprocess.run(
            [tool, "--dbname", plain, *args], capture_output=True, text=True, timeout=3600, env=env
        )
    except subprocess.TimeoutExpired:
        raise BackupError(f"{name} took more than an hour; stopped") from None
    if done.returncode != 0:
        reason = " ".join((done.stderr or done.stdout).split())  # one line
        raise BackupError(f"{name} failed: {reason}")


@dataclass
class Restored:
    logs: list[str]  # the withdrawal logs read besides the backup's own
    entries: int  # withdrawals logged in all the logs together
    erased: list[str]  # public ids of the participants the backup still held


SQLITE_HEADER = b"SQLite format 3\x00"
PG_DUMP_HEADER = b"PGDMP"


def restore(backup_file: Path, url: str, logs: list[str]) -> Restored:
    """Restore a backup into a new database at ``url`` and re-apply the withdrawal ``logs``
    (database URLs or log files) and the backup's own: no withdrawn participant comes back."""
    backup_file = Path(backup_file)
    if not backup_file.is_file():
        raise BackupError(f"no backup file {backup_file}")
    with backup_file.open("rb") as f:
        header = f.read(len(SQLITE_HEADER))
    kind = parse(url).get_backend_name()
    made_by = {SQLITE_HEADER: "sqlite", PG_DUMP_HEADER: "postgresql"}
    found = next((k for h, k in made_by.items() if header.startswith(h)), None)
    if found is None:
        raise BackupError(f"{backup_file} is neither a SQLite database nor a pg_dump archive")
    if found != kind:
        raise BackupError(f"{backup_file} is a {found} backup; restore it into a {found} database")
    if kind == "sqlite":
        target = sqlite_path(url)
        for path in (target, *_sqlite_companions(target)):
            if path.exists():
                raise BackupError(f"{path} exists already; restore into a new file")
        beside = erasure.log_file(url)
        if beside.is_file():  # restoring into the place of a lost database: its log is here
            logs = [str(beside), *logs]
    entries = [entry for source in logs for entry in _read_log(source)]
    if kind == "sqlite":
        erased, count = _restore_sqlite(backup_file, target, entries)
    elif kind == "postgresql":
        erased, count = _restore_postgresql(backup_file, url, entries)
    else:
        raise BackupError(f"no restore for {kind} databases")
    return Restored([display(log) for log in logs], count, erased)


def _sqlite_companions(database: Path) -> list[Path]:
    return [database.with_name(database.name + suffix) for suffix in ("-wal", "-shm")]


def _read_log(source: str) -> list[erasure.Entry]:
    """A withdrawal log: a log file, or a database's table (and, for SQLite, its log file)."""
    try:
        if "://" not in source:
            path = Path(source)
            if not path.is_file():
                raise BackupError(f"no withdrawal log file {path}")
            return erasure.read_log_file(path)
        parse(source)
        beside = erasure.log_file(source)
        entries = erasure.read_log_file(beside) if beside and beside.is_file() else []
        if beside and not sqlite_path(source).is_file():
            if beside.is_file():
                return entries  # the database is lost; its log file is what is left
            raise BackupError(f"no database file {sqlite_path(source)} nor log file {beside}")
        engine = _read_only(sqlite_path(source)) if beside else make_engine(source)
        try:
            if "withdrawals" not in inspect(engine).get_table_names():
                raise BackupError(f"{display(source)} is not a Corridor database")
            with Sessions(engine)() as session:
                return entries + erasure.read_log_table(session)
        finally:
            engine.dispose()
    except (OSError, ValueError, SQLAlchemyError) as error:
        reason = " ".join(str(error).split())
        raise BackupError(f"cannot read the withdrawal log {display(source)}: {reason}") from None


def _read_only(database: Path) -> Engine:
    """An engine that cannot change the file (the live database, or a backup), nor its mode."""
    return create_engine("sqlite://", creator=lambda: sqlite3.connect(_ro_uri(database), uri=True))


def _ro_uri(database: Path) -> str:
    return f"{database.resolve().as_uri()}?mode=ro"


def _reapply(url: str, entries: list[erasure.Entry]) -> tuple[list[str], list[erasure.Entry]]:
    """Migrate the restored copy, delete the logged participants it holds, complete its log.
    Returns the public ids deleted and every entry of all the logs, the copy's own included."""
    migrate(url)
    engine = make_engine(url)
    try:
        with Sessions(engine)() as session:
            entries = _distinct(entries + erasure.read_log_table(session))
            return erasure.apply_log(session, entries), entries
    finally:
        engine.dispose()


def _distinct(entries: list[erasure.Entry]) -> list[erasure.Entry]:
    """One entry per participant, the first given (the live logs come first)."""
    first: dict[tuple[str, str], erasure.Entry] = {}
    for entry in entries:
        first.setdefault((entry.study, entry.participant_public_id), entry)
    return list(first.values())


def _restore_sqlite(backup_file: Path, target: Path, entries: list[erasure.Entry]):
    partial = target.with_name(target.name + ".partial")
    private_file(partial)
    try:
        source = sqlite3.connect(_ro_uri(backup_file), uri=True)
        try:
            tables = {r[0] for r in source.execute("SELECT name FROM sqlite_master")}
            if "turns" not in tables:
                raise BackupError(f"{backup_file} is not a Corridor database (no turns table)")
            copy = sqlite3.connect(partial)
            try:
                source.backup(copy)
            finally:
                copy.close()
        finally:
            source.close()
        erased, entries = _reapply(f"sqlite:///{partial}", entries)
        copy = sqlite3.connect(partial, isolation_level=None)
        try:
            if erased:
                copy.execute("VACUUM")  # every page rewritten: no byte of theirs stays
            copy.execute("PRAGMA journal_mode=DELETE")  # one self-contained file, as backed up
        finally:
            copy.close()
        partial.rename(target)
    except (sqlite3.DatabaseError, SQLAlchemyError) as error:
        raise BackupError(f"cannot restore {backup_file}: {' '.join(str(error).split())}") from None
    finally:
        for path in (partial, *_sqlite_companions(partial)):
            path.unlink(missing_ok=True)
    # The restored database's log file holds every entry too, for the next restore here.
    beside = erasure.log_file(f"sqlite:///{target}")
    kept = erasure.read_log_file(beside) if beside.is_file() else []
    private_file(beside)
    with beside.open("a", encoding="utf-8") as log:
        for entry in _distinct(kept + entries)[len(_distinct(kept)) :]:  # those it lacks
            log.write(entry.to_json() + "\n")
    return erased, len(entries)


def _restore_postgresql(backup_file: Path, url: str, entries: list[erasure.Entry]):
    engine = make_engine(url)
    try:
        tables = inspect(engine).get_table_names()
    except SQLAlchemyError as error:
        raise BackupError(f"cannot open {display(url)}: {' '.join(str(error).split())}") from None
    finally:
        engine.dispose()
    if tables:
        raise BackupError(f"{display(url)} is not empty; restore into a new database (createdb)")
    _pg_tool("pg_restore", url, "--no-owner", "--exit-on-error", str(backup_file))
    try:
        erased, entries = _reapply(url, entries)
        if erased:  # rewrite the tables: the deleted rows are not left dead in their pages
            engine = make_engine(url)
            try:
                with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
                    c.exec_driver_sql("VACUUM FULL")
            finally:
                engine.dispose()
    except SQLAlchemyError as error:
        raise BackupError(f"cannot restore {backup_file}: {' '.join(str(error).split())}") from None
    return erased, len(entries)
