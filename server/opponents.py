"""The opponents a study serves, loaded once per artefact and shared by all participants."""

from __future__ import annotations

import threading
from pathlib import Path

from agents.opponent import Opponent, QTableOpponent, RandomOpponent

PRACTICE = "random"  # the practice opponent's "hash" and type


class OpponentPool:
    """Artefacts by sha256; a file whose hash differs from the one recorded is refused."""

    def __init__(self):
        self._loaded: dict[str, Opponent] = {PRACTICE: RandomOpponent()}
        self._lock = threading.Lock()

    def get(self, sha256: str, path: str | Path | None) -> Opponent:
        opponent = self._loaded.get(sha256)
        if opponent is not None:
            return opponent
        with self._lock:
            if sha256 not in self._loaded:
                if path is None:
                    raise LookupError(f"no artefact file known for opponent {sha256}")
                loaded = QTableOpponent(Path(path))
                if loaded.sha256 != sha256:
                    raise LookupError(
                        f"artefact {path} has sha256 {loaded.sha256}, the study recorded {sha256}"
                    )
                self._loaded[sha256] = loaded
            return self._loaded[sha256]
