"""Write the parity datasets that glmm_reference.R and the tests read (tests/analysis/fixtures/).

Run from the repository root: ``python -m analysis.reference.make_datasets``. Seeded, so rerunning
it reproduces the committed files byte for byte.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from analysis.synthetic import NULL_EFFECTS, StudyEffects, synthetic_rounds, synthetic_surveys

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "analysis" / "fixtures"

# name: (participants, rounds per block, true effects, seed, with surveys)
DATASETS = {
    "small": (12, 30, replace(StudyEffects(), participant_sd=0.6), 11, True),
    "paper": (26, 100, StudyEffects(), 1, True),
    "large": (200, 100, StudyEffects(), 2, False),
    "null_effect": (26, 100, NULL_EFFECTS, 3, False),
    "high_variance": (26, 100, replace(StudyEffects(), participant_sd=1.5), 4, False),
    # No participant variance at all: the ML sd is 0, lme4's "boundary (singular) fit".
    "singular": (12, 30, replace(StudyEffects(), participant_sd=0.0), 12, False),
}


def write_datasets(directory: Path = FIXTURES) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for name, (participants, rounds, effects, seed, surveys) in DATASETS.items():
        frame = synthetic_rounds(participants, rounds, effects, seed)
        # mtime=0 keeps the gzip bytes identical across runs.
        options = {"method": "gzip", "mtime": 0}
        frame.to_csv(directory / f"{name}.csv.gz", index=False, compression=options)
        if surveys:
            synthetic_surveys(frame, seed).to_csv(
                directory / f"{name}_surveys.csv.gz", index=False, compression=options
            )


if __name__ == "__main__":
    write_datasets()
