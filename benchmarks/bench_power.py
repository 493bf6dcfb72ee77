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
A smoke run (harness.smoke): 2 studies per design of 10 rounds a block, searched up to 12
participants, 20 resamples per interval, in one process.

``--timing [--repeat N]``: only the docs' "under a minute" claim, measured as a user meets it: the
command ``corridor analyze power`` with its defaults, run N times (default 2) in a child process;
per run the wall time, the CPU seconds of the command and its workers, the load average before
and after, and the share of the cores others' work took during the run (from /proc/stat, less
the command's own CPU). Writes power_timing.json and power_timing.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from harness import (  # benchmarks/, the script's folder
    ROOT,
    _cpu_times,
    others_busy,
    results_dir,
    sized,
    wait_until_quiet,
    write_json,
    write_markdown,
)
from tqdm import tqdm

from analysis import power
from analysis.power import paper_caveat, power_analysis

RESULTS = results_dir()
SIZES = sized((12, 18, 30, 36, 48), (6,))
JOBS = sized(os.cpu_count() or 1, 1)
#: A smoke run's searches: a few small studies per design, in this process.
SEARCH = sized({}, {"sims": 2, "rounds_per_block": 10, "detect_at": 6, "max_participants": 12})
# and 20 resamples behind each interval, not 400 (the 400 refits of each curve were 30 s of it)
power.BOOTSTRAP = sized(power.BOOTSTRAP, 20)


def _effect(e):
    return (e.test, e.value, e.low, e.high)


def _size(s):
    return {"test": s.test, "participants": s.participants, "low": s.low, "high": s.high}


def _run(sizes, label):
    cpu = os.times()
    with tqdm(desc=label, unit="fit") as bar:
        result = power_analysis(
            sizes, jobs=JOBS, caveat=paper_caveat(), on_fits=bar.update, **SEARCH
        )
    after = os.times()  # the workers have been joined: their CPU time is the children's
    used = sum(after[i] - cpu[i] for i in range(4))
    return result, used


#: The command, which writes its own CPU seconds and its workers' (joined by then) at exit.
_COMMAND = """
import atexit, json, resource, sys
from corridor import main
def usage(who):
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime
atexit.register(lambda: print("CPU " + json.dumps(
    [usage(resource.RUSAGE_SELF), usage(resource.RUSAGE_CHILDREN)]), file=sys.stderr))
sys.exit(main())
"""


def _time_command() -> dict:
    """One run of ``corridor analyze power`` (its defaults) in a child process."""
    load_before = os.getloadavg()
    busy_before = others_busy()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    jiffies = _cpu_times()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        run = subprocess.run(
            [sys.executable, "-c", _COMMAND, "analyze", "power", "--out", out],
            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
            text=True, check=False,
        )  # fmt: skip
        wall = time.perf_counter() - start
        answers = json.loads((Path(out) / "power.json").read_text()) if run.returncode == 0 else {}
    busy, total = (b - a for a, b in zip(jiffies, _cpu_times(), strict=True))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - children.ru_utime) + (after.ru_stime - children.ru_stime)
    if run.returncode != 0:
        raise SystemExit(f"corridor analyze power failed:\n{run.stderr[-3000:]}")
    own, workers = json.loads(run.stderr.rsplit("CPU ", 1)[1])
    cores = os.cpu_count() or 1
    all_busy = busy / max(1, total) * cores * wall  # core-seconds of work during the run
    return {
        "wall_seconds": round(wall, 2),
        "cpu_seconds": round(cpu, 2),
        "cpu_seconds_command": round(own, 2),  # the command's own (serial) part
        "cpu_seconds_workers": round(workers, 2),
        # on idle cores: the serial part, and the workers' shared out evenly (an estimate)
        "idle_estimate_seconds": round(own + workers / cores, 1),
        "load_average_before": [round(v, 2) for v in load_before],
        "load_average_after": [round(v, 2) for v in os.getloadavg()],
        "others_busy_before": round(busy_before, 3),
        "others_busy_during": round(max(0.0, all_busy - cpu) / (cores * wall), 3),
        "fits": answers.get("fits"),
        "sizes_needed": answers.get("sizes_needed"),
    }


def timing(repeat: int) -> None:
    machine = wait_until_quiet(at_most=60)
    runs = []
    for i in range(repeat):
        runs.append(_time_command())
        print(f"run {i + 1}: {runs[-1]}", flush=True)
    data = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "command": "corridor analyze power (its defaults: 200 studies per design, 2 workers)",
        "before": machine,
        "runs": runs,
    }
    (RESULTS / "power_timing.json").write_text(json.dumps(data, indent=2) + "\n")
    lines = [
        "# Time of the default power search",
        "",
        f"Measured {data['measured_at']} on {data['machine']}: `corridor analyze power` with its "
        f"defaults, {repeat} runs in a child process (import, {runs[0]['fits']} fits over "
        f"{os.cpu_count()} workers, the searches, power.json/md/png written). The machine is "
        "shared: others' share of the cores is from /proc/stat, less the command's own CPU.",
        "",
        "The last column is an estimate, not a measurement: the command's own CPU seconds "
        "(import, searches, writing) plus its workers' shared out evenly over the cores.",
        "",
        "| run | wall s | CPU s (command + workers) | load before (1, 5, 15 min) | others' share "
        "of the cores before / during | idle-core estimate s |",
        "|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(runs, 1):
        lines.append(
            f"| {i} | {r['wall_seconds']:.1f} | {r['cpu_seconds']:.1f} "
            f"({r['cpu_seconds_command']:.1f} + {r['cpu_seconds_workers']:.1f}) | "
            + ", ".join(f"{v:.2f}" for v in r["load_average_before"])
            + f" | {100 * r['others_busy_before']:.0f} % / {100 * r['others_busy_during']:.0f} % "
            f"| {r['idle_estimate_seconds']:.1f} |"
        )
    (RESULTS / "power_timing.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timing", action="store_true", help="time the default command only")
    parser.add_argument("--repeat", type=int, default=2, help="runs of --timing (default 2)")
    options = parser.parse_args()
    if options.timing:
        timing(options.repeat)
        raise SystemExit(0)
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
