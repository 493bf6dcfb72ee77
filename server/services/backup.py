"""``corridor backup``: a consistent copy of a live database.

SQLite: the online backup API copies every page under one read transaction, so the copy is the
database as of one moment even while the server writes (WAL mode lets those writes go on); the
copy is then checked with ``PRAGMA integrity_check``. PostgreSQL: ``pg_dump`` (one snapshot).
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import subprocess
from pathlib import Path

from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError

from server.db import driver_url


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
    pg_dump = shutil.which("pg_dump")
    if pg_dump is None:
        raise BackupError("pg_dump is not installed (Debian: postgresql-client)")
    parsed = parse(url)
    # The password goes in the environment, not on a command line other users can read.
    env = dict(os.environ)
    if parsed.password is not None:
        env["PGPASSWORD"] = str(parsed.password)
    plain = parsed.set(drivername="postgresql", password=None).render_as_string()
    try:
        done = subprocess.run(
            [pg_dump, "--format=custom", "--file", str(destination), "--dbname", plain],
            capture_output=True,
            text=True,
            timeout=3600,
            env=env,
        )
    except subprocess.TimeoutExpired:
        destination.unlink(missing_ok=True)
        raise BackupError("pg_dump took more than an hour; stopped") from None
    if done.returncode != 0:
        destination.unlink(missing_ok=True)
        reason = " ".join((done.stderr or done.stdout).split())  # one line
        raise BackupError(f"pg_dump failed: {reason}")
    return destination
