"""The power analysis the package answers by default, timed, and the power table and curve of the
paper's effects (tab:human-agent-glmm).

Two runs, each 200 simulated studies per size and effect, 100 rounds per block, one worker per
core: first the default search alone (``corridor analyze power``: power at 24, the smallest size
with 80 % power and the effect 24 participants detect with it, for the omnibus opponent test and
the largest contrast), timed once the machine is quiet; then the same search with a table of
12 to 48 participants for the curve. The seed is the same, so the second run's effect searches
must give the first's answers (common random numbers: a design's studies do not depend on which
other designs were simulated); its size searches fit their curve through the table's sizes too.

Writes benchmarks/results/power.json, power.md and power.png. Run from the repository root:
``nice -n 19 .venv/bin/python benchmarks/bench_power.py`` (a few minutes).
"""

from __future__ import annotations

import os
import platform
from datetime import UTC, datetime

from harness import (  # benchmarks/, the script's folder
    results_dir,
    wait_until_quiet,
    write_json,
    write_markdown,
)
from tqdm import tqdm

from analysis.power import paper_caveat, power_analysis

RESULTS = results_dir()
SIZES = (12, 18, 30, 36, 48)
JOBS = os.cpu_count() or 1


def _effect(e):
    return (e.test, e.value, e.low, e.high)


def _size(s):
    return {"test": s.test, "participants": s.participants, "low": s.low, "high": s.high}


def _run(sizes, label):
    cpu = os.times()
    with tqdm(desc=label, unit="fit") as bar:
        result = power_analysis(sizes, jobs=JOBS, caveat=paper_caveat(), on_fits=bar.update)
    after = os.times()  # the workers have been joined: their CPU time is the children's
    used = sum(after[i] - cpu[i] for i in range(4))
    return result, used


if __name__ == "__main__":
    machine = wait_until_quiet(at_most=60)
    default, default_cpu = _run((), "default search")
    load_after_default = os.getloadavg()[0]
    full, _ = _run(SIZES, "with the table")
    # The effect searches at 24 see the same points in both runs, so the same answers; the size
    # searches' curves also pass through the table's sizes, so they may move a little.
    same = [_effect(e) for e in default.effects_detected] == [
        _effect(e) for e in full.effects_detected
    ]
    data = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "before": machine,
        "default_search": {
            "wall_seconds": round(default.wall_seconds, 2),
            "cpu_seconds": round(default_cpu, 2),
            "fits": default.fits,
            "jobs": JOBS,
            "load_average_after": load_after_default,
            "sizes_needed": [_size(s) for s in default.sizes_needed],
            "same_effects_detected": same,
        },
        **full.to_json(),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_json("power", data)
    timed = data["default_search"]
    before = "; ".join(
        f"{s['test']} {s['participants']} ({s['low']}–{s['high']})" for s in timed["sizes_needed"]
    )
    page = (
        "# Power analysis of the paper's effects\n\n"
        f"Measured {data['measured_at']} on {data['machine']}, {JOBS} worker processes. Others' "
        f"work kept {100 * machine['others_busy']:.0f} % of the cores busy before the runs (load "
        f"average {machine['load_average']:.2f}; {timed['load_average_after']:.2f} after the "
        "first).\n\n"
        f"The default search (`corridor analyze power`: {timed['fits']} fits) took "
        f"{timed['wall_seconds']:.1f} s, {timed['cpu_seconds']:.1f} CPU seconds. The table below "
        "is the second run, the same search with more sizes: "
        + ("the same effects detected" if same else "OTHER effects detected (a bug)")
        + "; its "
        "smallest n, from a curve through more sizes, against the default search's: "
        + before
        + ".\n\n"
        + full.to_markdown()
        + "\n![power](power.png)\n"
    )
    write_markdown("power", page)
    full.plot(RESULTS / "power.png")
    print(page)
    assert same, "common random numbers: the effect searches differ between the runs"
