"""Fit time of the GLMM: ours against lme4's glmer, same data, same formula, same machine, one
run: the paper's model, random slopes, and crossed random intercepts (a study of pairs).

Writes benchmarks/results/glmm.json and glmm.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_glmm.py [--before REF]``. Without Rscript (with lme4) the R
side is skipped and the results say so (and in a smoke run, harness.smoke, which fits one small
case of each formula once). Each side times the model fit alone (data already in
memory), median of repeats. ``--before REF`` also times the paper's model with the code of
commit REF (checked out, in a child process), for a before/after of the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from harness import (  # noqa: E402
    checkout,
    results_dir,
    sized,
    smoke,
    wait_until_quiet,
    write_json,
    write_markdown,
)

from analysis.data import load_rounds  # noqa: E402
from analysis.formula import DEFAULT_FORMULA  # noqa: E402
from analysis.glmm import Model  # noqa: E402
from analysis.synthetic import paired_rounds  # noqa: E402

ROOT = HERE.parent
RESULTS = results_dir()
FIXTURES = ROOT / "tests" / "analysis" / "fixtures"
SLOPES = "success ~ opponent * condition + block_order + (1 + opponent | participant_id)"
CROSSED = "success ~ condition + block_order + (1 | participant_id) + (1 | partner_id)"
#: The pairs study the benchmark writes: participants, rounds per block (issue 30's size).
PAIRS_STUDY = sized((100, 100), (10, 10))
# label: (rounds file, formula); the pairs study (None) is written by the benchmark
CASES = {
    "26 x 300, paper's model": (FIXTURES / "paper.csv.gz", DEFAULT_FORMULA),
    "200 x 300, paper's model": (FIXTURES / "large.csv.gz", DEFAULT_FORMULA),
    "30 x 180, random opponent slopes": (FIXTURES / "slopes.csv.gz", SLOPES),
    "200 x 300, random opponent slopes": (FIXTURES / "large.csv.gz", SLOPES),
    "40 x 180 in pairs, crossed intercepts": (FIXTURES / "pairs.csv.gz", CROSSED),
    f"{PAIRS_STUDY[0]} x {3 * PAIRS_STUDY[1]} in pairs, crossed intercepts": (None, CROSSED),
}
if smoke():  # one case of each formula, the smallest
    CASES = {k: v for k, v in CASES.items() if k.startswith(("26 ", "30 ")) or v[0] is None}
PYTHON_REPEATS = sized(5, 1)
R_REPEATS = 3
_BEFORE = """
import statistics, sys, time
from analysis.data import load_rounds
from analysis.glmm import Model
rounds = load_rounds(sys.argv[1]); Model(rounds).fit()
times = []
for _ in range(int(sys.argv[2])):
    start = time.perf_counter(); Model(rounds).fit(); times.append(time.perf_counter() - start)
print(statistics.median(times))
"""


def time_python(path: Path, formula: str) -> list[float]:
    rounds = load_rounds(path)
    Model(rounds, formula).fit()  # warm caches (imports, first allocation), as R's load is excluded
    times = []
    for _ in range(PYTHON_REPEATS):
        start = time.perf_counter()
        results = Model(rounds, formula).fit()
        times.append(time.perf_counter() - start)
        assert results.converged
    return times


def time_before(source: Path, path: Path) -> float:
    """The paper's model with the code of another commit, in a child process."""
    run = subprocess.run(
        [sys.executable, "-c", _BEFORE, str(path), str(PYTHON_REPEATS)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": str(source)},
        cwd=source,
    )
    return float(run.stdout.split()[-1])


def r_version() -> str | None:
    """R and lme4 versions, or None where Rscript or lme4 is missing (the R side is skipped)."""
    if smoke() or shutil.which("Rscript") is None:  # a smoke run leaves R out
        return None
    check = subprocess.run(
        ["Rscript", "-e", 'cat(R.version.string, "lme4", format(packageVersion("lme4")))'],
        capture_output=True,
        text=True,
        check=False,
    )
    return check.stdout.strip() if check.returncode == 0 else None


def time_r(path: Path, formula: str) -> list[float]:
    script = ROOT / "benchmarks" / "bench_glmm.R"
    run = subprocess.run(
        ["Rscript", str(script), str(path), str(R_REPEATS), formula],
        capture_output=True,
        text=True,
        check=True,
    )
    return [float(line) for line in run.stdout.split()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", help="also time the paper's model at this commit")
    args = parser.parse_args()
    before = checkout(args.before) if args.before else None
    r = r_version()
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for label, (path, formula) in CASES.items():
            if path is None:
                path = Path(scratch) / "pairs100.csv.gz"
                paired_rounds(*PAIRS_STUDY, seed=30).to_csv(path, index=False)
            machine = wait_until_quiet()
            ours = time_python(path, formula)
            theirs = time_r(path, formula) if r else None
            row = {
                "case": label,
                "dataset": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else None,
                "formula": formula,
                "machine": machine,
                "python_median_s": statistics.median(ours),
                "python_times_s": ours,
                "lme4_median_s": statistics.median(theirs) if theirs else None,
                "lme4_times_s": theirs,
                "before_median_s": (
                    time_before(before, path) if before and formula == DEFAULT_FORMULA else None
                ),
            }
            row["speedup"] = row["lme4_median_s"] / row["python_median_s"] if theirs else None
            rows.append(row)
            shown = ("python_median_s", "lme4_median_s", "before_median_s", "speedup")
            print(label, json.dumps({k: row[k] for k in shown}), flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {
        "measured": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "r": r,
        "before": args.before,
        # Other work on the machine slows both sides; the load says how quiet the run was.
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "what": "one GLMM fit (Laplace), data in memory; median of repeats; both in this one run",
        "r_note": None
        if r
        else ("a smoke run: R skipped" if smoke() else "Rscript with lme4 not found: R skipped"),
        "cases": rows,
    }
    write_json("glmm", meta)
    lines = [
        "# GLMM fit time: ours vs lme4",
        "",
        f"Measured {meta['measured']} on {meta['machine']}, {r or 'no R'}; {meta['what']}.",
        "",
        "| case (participants x rounds each) | ours (s) | lme4 glmer (s) | speed-up |"
        + (f" ours at {args.before} (s) |" if args.before else ""),
        "|---|---|---|---|" + ("---|" if args.before else ""),
    ]
    for row in rows:
        r_s = f"{row['lme4_median_s']:.2f}" if row["lme4_median_s"] else "skipped"
        s = f"{row['speedup']:.0f}x" if row["speedup"] else "-"
        line = f"| {row['case']} | {row['python_median_s']:.3f} | {r_s} | {s} |"
        if args.before:
            b = row["before_median_s"]
            line += f" {b:.3f} |" if b is not None else " - |"
        lines.append(line)
    lines += ["", "Formulas:", ""]
    lines += [f"- {label}: `{formula}`" for label, (_, formula) in CASES.items()]
    lines += [
        "",
        f"Load average (1 min) at the end of the run: {meta['load_average_1min_at_end']}.",
    ]
    if meta["r_note"]:
        lines += ["", meta["r_note"]]
    write_markdown("glmm", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
