"""`corridor reproduce all`: every experiment into one folder; all.md: an index, then each page.

With several TE readings (`--te-marginal reachable all flat`) the first goes into the folder and
each other into a subfolder named after it; every index then counts the agreement of each
reading side by side.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from agents.experiments import EXPERIMENTS
from agents.experiments.common import MARGINAL_WORDS, Result, forget_trained
from agents.selfplay import TrainConfig


def run_all(seeds: int, configs: Sequence[TrainConfig], out: Path) -> list[dict]:
    """Run and write each experiment for each config (one TE reading each) and the indexes.

    Pairs shared between experiments are trained once per reading, so per-experiment wall
    times depend on the order (the first to need a pair pays).
    """
    folders = [out, *(out / c.te_marginal for c in configs[1:])]
    runs = [_run(seeds, config, folder) for config, folder in zip(configs, folders, strict=True)]
    for (summary, pages), folder in zip(runs, folders, strict=True):
        if len(runs) > 1:
            summary["readings"] = {
                s["config"]["te_marginal"]: {
                    "index": os.path.relpath(f / "all.md", folder),
                    "wall_seconds": s["wall_seconds"],
                    "experiments": {name: _agreement(e) for name, e in s["experiments"].items()},
                }
                for (s, _), f in zip(runs, folders, strict=True)
            }
        (folder / "all.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
        (folder / "all.md").write_text("\n".join([index_markdown(summary), *map(_demoted, pages)]))
    return [summary for summary, _ in runs]


def _run(seeds: int, config: TrainConfig, out: Path) -> tuple[dict, list[str]]:
    start = time.perf_counter()
    entries, pages = {}, []
    for name, experiment in EXPERIMENTS.items():
        result: Result = experiment(seeds=seeds, config=config)
        result.write(out)
        pages.append(result.to_markdown())
        main = [c for t in result.tables if t.variant is None for c in t.comparisons()]
        entries[name] = {
            "title": result.title,
            "wall_seconds": round(result.wall_seconds, 2),
            **_counts(main),
            "claims": len(result.claims),
            "claims_hold": sum(c.holds is True for c in result.claims),
            "variants": {t.variant: _counts(t.comparisons()) for t in result.tables if t.variant},
        }
    forget_trained()
    summary = {
        "seeds": seeds,
        "config": asdict(config),
        "cpus": os.cpu_count(),
        "wall_seconds": round(time.perf_counter() - start, 2),
        "experiments": entries,
    }
    return summary, pages


def _counts(cells: list[dict]) -> dict:
    return {"cells": len(cells), "cells_within": sum(c["within"] for c in cells)}


def _cells(entry: dict) -> str:
    """Cells within reach of a table as printed, then of its other readings in brackets."""
    if not entry["cells"]:
        return "–"
    variants = [f"{name}: {v['cells_within']} / {v['cells']}" for name, v in
                entry["variants"].items()]  # fmt: skip
    text = f"{entry['cells_within']} / {entry['cells']}"
    return text + (f" ({'; '.join(variants)})" if variants else "")


def _claims(entry: dict) -> str:
    return f"{entry['claims_hold']} / {entry['claims']}" if entry["claims"] else "–"


def _agreement(entry: dict) -> str:
    """One experiment's agreement in one cell of the side-by-side table."""
    if entry["cells"]:
        return _cells(entry)
    return f"{_claims(entry)} claims" if entry["claims"] else "–"


def _demoted(page: str) -> str:
    """An experiment's page as a section of all.md (its title one level down)."""
    return page.replace("# ", "## ", 1) if page.startswith("# ") else page


def index_markdown(summary: dict) -> str:
    reading = summary["config"]["te_marginal"]
    lines = [
        "# Reproduction of the paper's simulations: index",
        "",
        f"{summary['seeds']} seeds x {summary['config']['episodes']} episodes; TE's P−: "
        f"{MARGINAL_WORDS[reading]}. `corridor reproduce all` took "
        f"{summary['wall_seconds']:.1f} s on {summary['cpus']} CPUs.",
        "",
        "| Experiment | Cells within reach of the paper | Claims of the text that hold "
        "| Wall time (s) |",
        "|---|---|---|---|",
    ]
    for name, e in summary["experiments"].items():
        lines.append(f"| [{e['title']}]({name}.md) | {_cells(e)} | {_claims(e)} "
                     f"| {e['wall_seconds']} |")  # fmt: skip
    readings = summary.get("readings")
    if readings:
        links = " | ".join(f"[`{r}`]({v['index']})" for r, v in readings.items())
        lines += [
            "",
            "## Each reading of TE's P− side by side",
            "",
            f"The agreement above for each reading of P− (`--te-marginal`, see "
            f"docs/reproduction.md); this page is the `{reading}` reading.",
            "",
            f"| Experiment | {links} |",
            "|---|" + "---|" * len(readings),
        ]
        for name, e in summary["experiments"].items():
            cells = " | ".join(v["experiments"][name] for v in readings.values())
            lines.append(f"| {e['title']} | {cells} |")
        walls = " | ".join(f"{v['wall_seconds']:.1f}" for v in readings.values())
        lines.append(f"| Wall time of `reproduce all` (s) | {walls} |")
    return "\n".join(lines) + "\n"
