"""The server's export checked row by row against what the simulated participants did."""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from bots.driver import ParticipantRecord


@dataclass
class ExportCheck:
    rounds_checked: int = 0
    turns_checked: int = 0
    lost_turns: int = 0  # done by a participant, missing from the export
    duplicated_turns: int = 0  # exported more than once
    unrecorded_turns: int = 0  # exported as played, never done by the bots
    #: Timed out by the server before the participant saw the turn open (a slow response).
    unseen_timeouts: int = 0
    mismatches: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (
            self.lost_turns or self.duplicated_turns or self.unrecorded_turns or self.mismatches
        )

    def to_json(self) -> dict:
        return {**self.__dict__, "mismatches": self.mismatches[:20], "ok": self.ok}


def read_csv(text: str) -> pd.DataFrame:
    return pd.read_csv(io.StringIO(text), keep_default_na=False)


def check_export(
    records: Sequence[ParticipantRecord], rounds: pd.DataFrame, turns: pd.DataFrame
) -> ExportCheck:
    """Every turn a participant played is exported once, as played; every analysed round it
    finished is exported with its objective and the success the participant was shown."""
    check = ExportCheck()
    keys = ["participant_id", "block_order", "round_index", "turn_index"]
    counts = turns.groupby(keys).size()
    check.duplicated_turns = int((counts > 1).sum())
    turn_rows = turns.drop_duplicates(keys).set_index(keys)
    round_rows = rounds.set_index(["participant_id", "block_order", "round_index"])
    done = set()
    for record in records:
        pid = record.participant_id
        for r in record.rounds.values():
            for index, t in r.turns.items():
                key = (pid, r.block, r.index, index)
                done.add(key)
                if key not in turn_rows.index:
                    check.lost_turns += 1
                    continue
                row = turn_rows.loc[key]
                check.turns_checked += 1
                expected = (t.action or "straight", int(t.action is None))
                if (row["participant_action"], int(row["timed_out"])) != expected:
                    check.mismatches.append(
                        f"{key}: played {expected}, exported "
                        f"{(row['participant_action'], int(row['timed_out']))}"
                    )
            if r.block == 0 or len(r.turns) < 5:
                continue
            if (pid, r.block, r.index) not in round_rows.index:
                check.mismatches.append(f"round {(pid, r.block, r.index)} missing from the export")
                continue
            row = round_rows.loc[(pid, r.block, r.index)]
            check.rounds_checked += 1
            if row["own_objective"] != r.objective:
                check.mismatches.append(f"round {(pid, r.block, r.index)}: objective differs")
            if r.success is not None and int(row["success"]) != int(r.success):
                check.mismatches.append(f"round {(pid, r.block, r.index)}: success differs")
    unseen = np.array([k not in done for k in turn_rows.index], dtype=bool)
    timed_out = turn_rows["timed_out"].astype(int).to_numpy() == 1
    check.unrecorded_turns = int((unseen & ~timed_out).sum())
    check.unseen_timeouts = int((unseen & timed_out).sum())
    return check
