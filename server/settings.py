"""The one place that reads the environment (variables prefixed ``CORRIDOR_``)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CORRIDOR_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = 8000
    #: SQLite file in the working folder by default; any SQLAlchemy URL works (e.g. PostgreSQL).
    database_url: str = "sqlite:///corridor.sqlite"
    #: Protocol of the study created at start when the database holds none; None: the default.
    protocol_file: Path | None = None
    #: Experimenter token; generated (and printed) at start when not set.
    admin_token: str | None = None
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
    enrol_rate_limit: int = 30
    enrol_rate_window_seconds: float = 60.0
    #: Set by ``corridor serve`` for its workers: the first to serve of this start reopens the
    #: turns a stop cut off (``services.restarts``). None (the app in tests): it does not.
    start_id: str | None = None
    #: Tests only: after committing this many moves, the server kills its own process group
    #: before answering, so that a lost answer is tested every time (tests/e2e/test_faults.py).
    test_crash_after_moves: int | None = None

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
