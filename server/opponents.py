"""The opponents a study serves, loaded once per artefact and shared by all participants."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

from agents.opponent import MANIFEST, Opponent, QTableOpponent, RandomOpponent, shipped_artefacts
from server.errors import ServiceError

PRACTICE = "random"  # the practice opponent's "hash" and type

log = logging.getLogger("corridor")


class OpponentUnavailable(ServiceError):
    """A participant's artefact cannot be loaded: nothing is recorded; retry once it is back."""

    status_code = 503


def _shipped_path(sha256: str) -> Path | None:
    if MANIFEST.exists():
        for info in shipped_artefacts(role="p2"):
            if info.sha256 == sha256:
                return info.path
    return None


class OpponentPool:
    """Artefacts by sha256; a file whose hash differs from the one recorded is refused.

    A study keeps the paths its artefacts had when it was made; if the checkout moved, a shipped
    artefact is found again through the manifest by its hash.
    """

    def __init__(self, preloads: bool = True):
        self._loaded: dict[str, Opponent] = {PRACTICE: RandomOpponent()}
        self._lock = threading.Lock()
        self.preloads = preloads

    def __contains__(self, sha256: str) -> bool:
        """Whether artefact ``sha256`` is loaded."""
        return sha256 in self._loaded

    def preload(self, artefacts: Iterable[tuple[str, str | None]]) -> None:
        """Load the artefacts (sha256, path) not loaded yet, in a thread of their own.

        Otherwise the first move against each waits for its load (some 25 ms: the policy
        tables are worked out then), and on SQLite every request behind it on the event loop
        waits too. An artefact that cannot be loaded is left for its first use to report. A
        pool made with ``preloads=False`` (the app in tests) leaves them all to their first use.
        """
        if not self.preloads:
            return
        wanted = [(sha256, path) for sha256, path in artefacts if sha256 not in self]

        def load() -> None:
            for sha256, path in wanted:
                try:
                    self.get(sha256, lambda path=path: path)
                except Exception as error:  # whatever it is, the first move against it reports it
                    log.warning("opponent %s not preloaded: %s", sha256, error)

        threading.Thread(target=load, name="opponent-preload", daemon=True).start()

    def get(self, sha256: str, locate: Callable[[], str | Path | None]) -> Opponent:
        """The opponent of artefact ``sha256``; ``locate()`` gives its file the first time."""
        opponent = self._loaded.get(sha256)
        if opponent is not None:
            return opponent
        with self._lock:
            if sha256 not in self._loaded:
                path = locate()
                if path is None or not Path(path).is_file():
                    path = _shipped_path(sha256)
                if path is None:
                    raise OpponentUnavailable(f"the artefact file of opponent {sha256} is missing")
                loaded = QTableOpponent(Path(path))
                if loaded.sha256 != sha256:
                    raise OpponentUnavailable(
                        f"artefact {path} has sha256 {loaded.sha256}, the study recorded {sha256}"
                    )
                self._loaded[sha256] = loaded
            return self._loaded[sha256]
