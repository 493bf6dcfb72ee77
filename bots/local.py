"""A real study server in a child process on a loopback port, for reproductions, tests and
benchmarks: `corridor serve` on a database and protocol of the caller's choosing."""

from __future__ import annotations

import json
import os
import secrets
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from bots.driver import SimulationError

LOOPBACK = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class LocalServer:
    """``with LocalServer(folder, protocol) as server:`` serves until the block ends.

    ``protocol`` is protocol content (a dict) written to ``folder``; the database is a SQLite file
    there unless ``database_url`` names another. ``workers``: uvicorn worker processes.
    ``source``: a checkout of the project to serve from instead of this one (a benchmark's
    "before"), run with this one's Python and packages.
    """

    def __init__(
        self,
        folder: Path,
        protocol: dict,
        database_url: str | None = None,
        workers: int = 1,
        source: Path | None = None,
    ):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.protocol_file = self.folder / "protocol.json"
        self.protocol_file.write_text(json.dumps(protocol, indent=2))
        self.database_url = database_url or f"sqlite:///{self.folder / 'study.sqlite'}"
        self.admin_token = secrets.token_urlsafe(18)
        self.port = free_port()
        self.base_url = f"http://{LOOPBACK}:{self.port}"
        self.study: str | None = None
        self.workers, self.source = workers, source
        self._process: subprocess.Popen | None = None

    def __enter__(self) -> LocalServer:
        env = {**os.environ, "CORRIDOR_ADMIN_TOKEN": self.admin_token}
        # Bots may play at machine speed, far past a person's one move a turn.
        env.setdefault("CORRIDOR_MOVE_RATE_LIMIT", str(10**9))
        env.setdefault("CORRIDOR_ENROL_RATE_LIMIT", str(10**9))  # all arrive from loopback
        # The server's secret in the folder: with PostgreSQL it went to corridor.key in the
        # caller's working folder (a benchmark run from the repository root left one there).
        env.setdefault("CORRIDOR_SECRET_KEY_FILE", str(self.folder.resolve() / "corridor.key"))
        if self.source is not None:
            env["PYTHONPATH"] = str(self.source)  # ahead of the editable install
        command = [sys.executable, "-c", "import corridor, sys; sys.exit(corridor.main())"]
        args = ["serve", "--host", LOOPBACK, "--port", str(self.port)]
        args += ["--db", self.database_url, "--protocol", str(self.protocol_file)]
        args += ["--workers", str(self.workers)]
        self.log = open(self.folder / "server.log", "w")
        self._process = subprocess.Popen(
            [*command, *args],
            env=env,
            cwd=self.source,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        try:
            self.study = self._wait_for_study()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _wait_for_study(self, seconds: float = 60.0) -> str:
        headers = {"Authorization": f"Bearer {self.admin_token}"}
        stop = time.monotonic() + seconds
        # One client for the polls: a module-level httpx.get builds an SSL context each time
        # (~50 ms of CPU), taken from the very start it waits for.
        with httpx.Client(headers=headers, timeout=2) as client:
            while time.monotonic() < stop:
                if self._process.poll() is not None:
                    raise SimulationError(
                        f"the server exited ({self._process.returncode}); see {self.log.name}"
                    )
                try:
                    r = client.get(f"{self.base_url}/api/admin/studies")
                    if r.status_code == 200 and r.json():
                        return r.json()[-1]["code"]
                except httpx.HTTPError:
                    pass
                time.sleep(0.1)
        raise SimulationError(f"the server did not come up within {seconds:.0f} s")

    @property
    def pid(self) -> int:
        """The server's process (its workers are its children)."""
        return self._process.pid

    @property
    def participant_link(self) -> str:
        return f"{self.base_url}/?study={self.study}"

    def new_study(self, protocol: dict) -> str:
        """The code of a further study on this server, of ``protocol`` (the admin API's)."""
        r = httpx.post(
            f"{self.base_url}/api/admin/studies",
            json={"protocol": protocol},
            headers={"Authorization": f"Bearer {self.admin_token}"},
            timeout=60,
        )
        r.raise_for_status()
        return r.json()["code"]

    def export(self, kind: str, study: str | None = None) -> str:
        """The ``kind`` export (rounds, turns, ...) of ``study`` (default: the served one)."""
        r = httpx.get(
            f"{self.base_url}/api/admin/studies/{study or self.study}/export/{kind}.csv",
            params={"include_simulated": "true"},  # every row the bots made
            headers={"Authorization": f"Bearer {self.admin_token}"},
            timeout=120,
        )
        r.raise_for_status()
        return r.text

    def __exit__(self, *exc) -> None:
        if self._process and self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self.log.close()
