"""The paper's published numbers, transcribed from paper.tex into paper_values.json."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path


@cache
def paper_values(label: str) -> dict:
    """The paper's numbers for a LaTeX label (e.g. ``"tab:cc"``)."""
    data = json.loads((Path(__file__).parent / "paper_values.json").read_text())
    return data[label]
