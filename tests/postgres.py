"""A throwaway PostgreSQL server for the tests: Debian's binaries, a cluster in a temporary
folder, listening on a free loopback port, stopped at the end of the session.

PostgreSQL refuses to run as root, so as root the cluster belongs to the ``postgres`` system user
(which Debian's package creates). Each test gets a database of its own.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from itertools import count
from pathlib import Path

from bots.local import free_port


def binaries() -> Path | None:
    """The folder holding initdb and pg_ctl, or None when PostgreSQL is not installed."""
    found = shutil.which("initdb") or shutil.which("pg_ctl")
    if found:
        return Path(found).resolve().parent  # the Debian folder, with pg_restore and psql
    for folder in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if os.access(Path(folder) / "initdb", os.X_OK):
            return Path(folder)
    return None


class PostgresCluster:
    """``durable``: PostgreSQL's own defaults (each commit waits for its log to reach the disk),
    for benchmarks; the tests' cluster does without fsync, which only slows them."""

    def __init__(self, bin_dir: Path, durable: bool = False):
        self.durable = durable
        self.bin = bin_dir
        self.folder = Path(tempfile.mkdtemp(prefix="corridor-pg-"))
        self.data = self.folder / "data"
        self.port = free_port()
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            shutil.chown(self.folder, "postgres", "postgres")
            self.as_user = ["runuser", "-u", "postgres", "--"]
        self._names = count(1)
        self._migrated: str | None = None
        self._shared = False

    @classmethod
    def running(cls, folder: Path) -> PostgresCluster:
        """The cluster another process started in ``folder`` (its ``folder``), to share: its
        databases are made as in one's own, and ``stop`` leaves it running."""
        cluster = cls.__new__(cls)
        cluster.folder, cluster.data = Path(folder), Path(folder) / "data"
        cluster.durable, cluster.bin, cluster.as_user = False, None, []
        # postmaster.pid: the pid, the data folder, the start time, the port, ...
        cluster.port = int((cluster.data / "postmaster.pid").read_text().split("\n")[3])
        cluster._names, cluster._migrated, cluster._shared = count(1), None, True
        return cluster

    def _run(self, *args: str) -> None:
        done = subprocess.run(
            [*self.as_user, *args], capture_output=True, text=True, timeout=120, cwd=self.folder
        )
        if done.returncode != 0:
            raise RuntimeError(f"{args[0]} failed: {done.stderr or done.stdout}")

    def start(self) -> PostgresCluster:
        self._run(str(self.bin / "initdb"), "-D", str(self.data), "-U", "postgres",
                  "--auth=trust", "-E", "UTF8", "--no-sync")  # fmt: skip
        options = f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.folder} "
        if not self.durable:
            options += "-c fsync=off -c synchronous_commit=off -c full_page_writes=off "
        options += "-c max_connections=200"
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-o", options,
                  "-l", str(self.folder / "server.log"), "-w", "start")  # fmt: skip
        return self

    def url(self, database: str = "postgres") -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{database}"

    def new_database(self, migrated: bool = False, **settings: str) -> str:
        """The URL of a new, empty database; ``settings`` are its own (``ALTER DATABASE SET``).

        ``migrated``: a copy of one database Alembic migrated once for the session (``CREATE
        DATABASE ... TEMPLATE``, a fortieth of a migration's time), as the app finds it after
        its first start."""
        import psycopg

        name = f"t{os.getpid()}_{next(self._names)}"
        # FILE_COPY: a copy of the files, not PostgreSQL 15's default of every page through the
        # write-ahead log (a tenth faster for a template this small).
        template = f' TEMPLATE "{self._template()}" STRATEGY FILE_COPY' if migrated else ""
        with psycopg.connect(self.url(), autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"{template}')
            for key, value in settings.items():
                connection.execute(f'ALTER DATABASE "{name}" SET {key} = {value}')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        """Drop a database ``new_database`` made, closing whatever connections it still has."""
        import psycopg

        name = url.rsplit("/", 1)[1]
        with psycopg.connect(self.url(), autocommit=True) as connection:
            connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def _template(self) -> str:
        """The session's migrated database (no connection stays open on it: a template must
        have none while it is copied)."""
        if self._migrated is None:
            from server.db import migrate

            name = self.new_database().rsplit("/", 1)[1]
            migrate(self.url(name))
            self._migrated = name
        return self._migrated

    @property
    def pid(self) -> int:
        """The postmaster's process (the server processes are its children)."""
        return int((self.data / "postmaster.pid").read_text().split()[0])

    def stop(self) -> None:
        if self._shared:
            return
        try:
            self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)
