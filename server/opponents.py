"""The opponents a study serves, loaded once per artefact and shared by all participants."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from agents.opponent import MANIFEST, Opponent, QTableOpponent, RandomOpponent, shipped_artefacts
from server.errors import ServiceError

PRACTICE = "random"  # the practice opponent's "hash" and type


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

    def __init__(self):
        self._loaded: dict[str, Opponent] = {PRACTICE: RandomOpponent()}
        self._lock = threading.Lock()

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
