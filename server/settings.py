"""The one place that reads the environment (variables prefixed ``CORRIDOR_``)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
#: The shortest experimenter token accepted from the environment or the command line.
MIN_ADMIN_TOKEN = 16


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CORRIDOR_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    #: SQLite file in the working folder by default; any SQLAlchemy URL works (e.g. PostgreSQL).
    database_url: str = "sqlite:///corridor.sqlite"
    #: Protocol of the study created at start when the database holds none; None: the default.
    protocol_file: Path | None = None
    #: Experimenter token; generated (and printed) at start when not set. One of one's own must
    #: be at least MIN_ADMIN_TOKEN characters: it is the key to every participant's data.
    admin_token: str | None = None
    #: The server's secret (hex), from which study keys are derived (``server.keys``); unset:
    #: read from ``secret_key_file``.
    secret_key: str | None = None
    #: The file holding the secret, made (0600) at the first start. Default: beside a SQLite
    #: database (``study.sqlite.key``), else ``corridor.key`` in the working folder. Back it up
    #: apart from the database, and give every worker and restored copy the same one.
    secret_key_file: Path | None = None
    #: Folder whose artefact files a protocol sent through the API may name (beside the
    #: shipped opponents' hashes and "shipped"); protocol files given to ``serve`` may name any.
    artefacts_dir: Path = Path("artefacts")
    #: Addresses of reverse proxies whose X-Forwarded-For header names the client (comma
    #: separated, as uvicorn's ``--forwarded-allow-ips``). Empty: the header is ignored, and
    #: each connection's own address is the client's.
    trusted_proxies: str = ""
    static_dir: Path = STATIC_DIR
    #: uvicorn worker processes; more than one needs a database server (PostgreSQL).
    workers: int = 1
    #: Largest request body accepted (a protocol upload is the largest, a few KiB).
    max_body_bytes: int = 256 * 1024
    #: Moves one participant may send per window (10 a second on average); a person sends at
    #: most one a turn. Simulated participants at machine speed need it raised.
    move_rate_limit: int = 600
    move_rate_window_seconds: float = 60.0
    #: Enrolments per client address and study per window: stops a script from filling a
    #: study (or skewing its balance). A lab whose computers share one address behind NAT,
    #: or simulated participants, need it raised. Behind a reverse proxy, run uvicorn with
    #: the proxy's address trusted, so that the client's own address is the one counted.
    #: A link's arrival check (before the consent page) counts as one too: 30 people a minute.
    enrol_rate_limit: int = 60
    enrol_rate_window_seconds: float = 60.0
    #: Wrong experimenter tokens one client address may send per minute before it is answered
    #: 429 for the rest of that minute (per worker process).
    admin_token_failures: int = 20
    #: How far below the server its exports and reports run (``nice``), so that they never hold
    #: up a move. The test suite sets 0 (CORRIDOR_JOB_NICENESS): its other tests keep every
    #: core busy, and a niced export would wait for them, not for a participant.
    job_niceness: int = Field(10, ge=0, le=19)
    #: Set by ``corridor serve`` for its workers: the first to serve of this start reopens the
    #: turns a stop cut off (``services.restarts``). None (the app in tests): it does not.
    start_id: str | None = None
    #: Tests only: after committing this many moves, the server kills its own process group
    #: before answering, so that a lost answer is tested every time (tests/e2e/test_faults.py;
    #: a middleware, ``server.faults.CrashAfterMoves``, installed only when this is set).
    test_crash_after_moves: int | None = None

    @field_validator("admin_token")
    @classmethod
    def _long_enough(cls, value: str | None) -> str | None:
        if value is not None and len(value) < MIN_ADMIN_TOKEN:
            raise ValueError(
                f"the experimenter token must be at least {MIN_ADMIN_TOKEN} characters "
                f"(it is {len(value)}); make one with: python3 -c 'import secrets; "
                "print(secrets.token_urlsafe(24))'"
            )
        return value

    def key_file(self) -> Path:
        from server.keys import default_key_file

        return self.secret_key_file or default_key_file(self.database_url)

    def as_environment(self) -> dict[str, str]:
        """These settings as the ``CORRIDOR_*`` variables that give them back (for workers)."""
        return {
            f"CORRIDOR_{name.upper()}": str(value)
            for name, value in self.model_dump().items()
            if value is not None
        }


@cache
def get_settings() -> Settings:
    return Settings()
