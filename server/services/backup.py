"""``corridor backup``: a consistent copy of a live database.

SQLite: the online backup API copies every page under one read transaction, so the copy is the
database as of one moment even while the server writes (WAL mode lets those writes go on); the
copy is then checked with ``PRAGMA integrity_check``. PostgreSQL: ``pg_dump`` (one snapshot).
"""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
from pathlib import Path

from sqlalchemy.engine import make_url


class BackupError(Exception):
    pass


def sqlite_path(url: str) -> Path:
    database = make_url(url).database
    if not database or database == ":memory:":
        raise BackupError(f"{url} is not a SQLite file")
    return Path(database)


def backup(url: str, destination: Path) -> Path:
    destination = Path(destination)
    if destination.exists():
        raise BackupError(f"{destination} exists already; choose a new file")
    kind = make_url(url).get_backend_name()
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
    plain = make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
    done = subprocess.run(
        [pg_dump, "--format=custom", "--file", str(destination), plain],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if done.returncode != 0:
        destination.unlink(missing_ok=True)
        raise BackupError(f"pg_dump failed: {done.stderr.strip()}")
    return destination
