"""`corridor reproduce all`: every experiment into one folder; all.md: an index, then each page."""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path

from agents.experiments import EXPERIMENTS
from agents.experiments.common import Result, forget_trained
from agents.selfplay import TrainConfig


def run_all(seeds: int, config: TrainConfig, out: Path) -> dict:
    """Run and write each experiment; pairs shared between experiments are trained once.

    Per-experiment wall times therefore depend on the order (the first to need a pair pays).
    """
    start = time.perf_counter()
    entries, pages = {}, []
    for name, experiment in EXPERIMENTS.items():
        result: Result = experiment(seeds=seeds, config=config)
        result.write(out)
        pages.append(result.to_markdown())
        cells = [c for t in result.tables for c in t.comparisons()]
        entries[name] = {
            "title": result.title,
            "wall_seconds": round(result.wall_seconds, 2),
            "cells": len(cells),
            "cells_within": sum(c["within"] for c in cells),
            "claims": len(result.claims),
            "claims_hold": sum(c.holds is True for c in result.claims),
        }
    forget_trained()
    summary = {
        "seeds": seeds,
        "config": asdict(config),
        "cpus": os.cpu_count(),
        "wall_seconds": round(time.perf_counter() - start, 2),
        "experiments": entries,
    }
    (out / "all.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    (out / "all.md").write_text("\n".join([index_markdown(summary), *map(_demoted, pages)]))
    return summary


def _demoted(page: str) -> str:
    """An experiment's page as a section of all.md (its title one level down)."""
    return page.replace("# ", "## ", 1) if page.startswith("# ") else page


def index_markdown(summary: dict) -> str:
    lines = [
        "# Reproduction of the paper's simulations: index",
        "",
        f"{summary['seeds']} seeds x {summary['config']['episodes']} episodes; "
        f"`corridor reproduce all` took {summary['wall_seconds']:.1f} s on {summary['cpus']} CPUs.",
        "",
        "| Experiment | Cells within reach of the paper | Claims of the text that hold "
        "| Wall time (s) |",
        "|---|---|---|---|",
    ]
    for name, e in summary["experiments"].items():
        cells = f"{e['cells_within']} / {e['cells']}" if e["cells"] else "–"
        claims = f"{e['claims_hold']} / {e['claims']}" if e["claims"] else "–"
        lines.append(f"| [{e['title']}]({name}.md) | {cells} | {claims} | {e['wall_seconds']} |")
    return "\n".join(lines) + "\n"
