"""Dense Q-tables over reachable histories, and the compact artefact format they ship in.

One agent's table is a flat float64 array: for each objective and turn t a block of
(own window, opponent window, action) of size W_t x W_t x 3 (SPEC §2: 259 x 259 x 3 at t = 4 for
n = 5). Beside it the kernel keeps, per (objective, t, own window, action), the sum over all
opponent windows, so the marginal of TE's P− costs O(1) per step.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from agents.history import HistoryIndex, history_index
from agents.rules import OBJECTIVES, TURNS

ARTEFACT_FORMAT = 1


@dataclass(frozen=True, eq=False)
class Layout:
    """Offsets of each (objective, turn) block in the flat Q and marginal-sum arrays."""

    history: HistoryIndex
    q_offset: np.ndarray  # (2 * TURNS,) start of block (objective, t) in the Q array
    m_offset: np.ndarray  # (2 * TURNS,) start of block (objective, t) in the marginal sums
    q_size: int
    m_size: int

    def block(self, q: np.ndarray, objective: int, turn: int) -> np.ndarray:
        """View of Q for one objective and turn, shaped (own, opponent, action)."""
        w = self.history.sizes[turn]
        start = self.q_offset[objective * TURNS + turn]
        return q[start : start + w * w * 3].reshape(w, w, 3)

    def marginal_sums(self, q: np.ndarray) -> np.ndarray:
        """Sum over opponent windows of Q, laid out as the kernel keeps it."""
        m = np.empty(self.m_size)
        for objective in range(len(OBJECTIVES)):
            for turn in range(TURNS):
                w = self.history.sizes[turn]
                start = self.m_offset[objective * TURNS + turn]
                m[start : start + w * 3] = self.block(q, objective, turn).sum(axis=1).ravel()
        return m


@cache
def layout(n: int) -> Layout:
    index = history_index(n)
    q_offset, m_offset, q, m = [], [], 0, 0
    for _objective in OBJECTIVES:
        for w in index.sizes:
            q_offset.append(q)
            m_offset.append(m)
            q += w * w * 3
            m += w * 3
    return Layout(index, np.array(q_offset, np.int64), np.array(m_offset, np.int64), q, m)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def save_artefact(path: Path, q: np.ndarray, meta: dict) -> str:
    """Write a Q-table as sparse float32 in a deterministic zip; returns the file's sha256.

    Non-zero entries are stored as gaps between their flat indices (small numbers that deflate
    well) and their float32 values.

    Same table and metadata give the same bytes (fixed zip timestamps), so a regenerated
    artefact can be checked against the manifest hash.
    """
    nonzero = np.flatnonzero(q).astype(np.uint32)
    members = {
        "meta.npy": np.frombuffer(
            json.dumps({"format": ARTEFACT_FORMAT, **meta}, sort_keys=True).encode(), np.uint8
        ),
        "index_gap.npy": np.diff(nonzero, prepend=np.uint32(0)),
        "value.npy": q[nonzero].astype(np.float32),
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for name, array in members.items():
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, _npy_bytes(array), compresslevel=9)
    data = buffer.getvalue()
    path.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def load_artefact(path: Path) -> tuple[np.ndarray, dict]:
    """The dense float64 Q-table (values as stored, float32-exact) and the artefact's metadata."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(z["meta"].tobytes())
        if meta.get("format") != ARTEFACT_FORMAT:
            raise ValueError(f"{path}: artefact format {meta.get('format')} is not supported")
        q = np.zeros(layout(meta["history"]).q_size)
        q[np.cumsum(z["index_gap"], dtype=np.int64)] = z["value"]
    return q, meta


def sha256_of(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def as_stored(q: np.ndarray) -> np.ndarray:
    """The table exactly as an artefact holds it (float32 values), for evaluating what ships."""
    return q.astype(np.float32).astype(np.float64)
