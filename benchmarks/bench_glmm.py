"""Fit time of the GLMM: ours against lme4's glmer, same data, same machine, one run.

Writes benchmarks/results/glmm.json and glmm.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_glmm.py``. Without Rscript (with lme4) the R side is skipped and
the results say so. Each side times the model fit alone (data already in memory), median of repeats.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import time
from datetime import UTC, datetime
from pathlib import Path

from harness import results_dir, sized, smoke  # benchmarks/, the script's folder

from analysis.data import load_rounds
from analysis.glmm import Model

ROOT = Path(__file__).resolve().parents[1]
RESULTS = results_dir()
FIXTURES = ROOT / "tests" / "analysis" / "fixtures"
# The two sizes: the paper's 26 participants and a large study, 300 rounds each.
CASES = {"26 x 300": FIXTURES / "paper.csv.gz", "200 x 300": FIXTURES / "large.csv.gz"}
CASES = sized(CASES, {"26 x 300": CASES["26 x 300"]})
PYTHON_REPEATS = sized(10, 1)
R_REPEATS = sized(3, 1)


def time_python(path: Path) -> list[float]:
    rounds = load_rounds(path)
    Model(rounds).fit()  # warm caches (imports, first allocation) as R's package load is excluded
    times = []
    for _ in range(PYTHON_REPEATS):
        start = time.perf_counter()
        results = Model(rounds).fit()
        times.append(time.perf_counter() - start)
        assert results.converged
    return times


def r_version() -> str | None:
    """R and lme4 versions, or None where Rscript or lme4 is missing (the R side is skipped)."""
    if shutil.which("Rscript") is None:
        return None
    check = subprocess.run(
        ["Rscript", "-e", 'cat(R.version.string, "lme4", format(packageVersion("lme4")))'],
        capture_output=True,
        text=True,
        check=False,
    )
    return check.stdout.strip() if check.returncode == 0 else None


def time_r(path: Path) -> list[float]:
    script = ROOT / "benchmarks" / "bench_glmm.R"
    run = subprocess.run(
        ["Rscript", str(script), str(path), str(R_REPEATS)],
        capture_output=True,
        text=True,
        check=True,
    )
    return [float(line) for line in run.stdout.split()]


def main() -> None:
    r = None if smoke() else r_version()  # a smoke run leaves lme4's seconds out
    rows = []
    for label, path in CASES.items():
        ours = time_python(path)
        theirs = time_r(path) if r else None
        row = {
            "case": label,
            "dataset": str(path.relative_to(ROOT)),
            "python_median_s": statistics.median(ours),
            "python_times_s": ours,
            "lme4_median_s": statistics.median(theirs) if theirs else None,
            "lme4_times_s": theirs,
        }
        row["speedup"] = row["lme4_median_s"] / row["python_median_s"] if theirs else None
        rows.append(row)
        print(
            label, json.dumps({k: row[k] for k in ("python_median_s", "lme4_median_s", "speedup")})
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {
        "measured": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "r": r,
        # Other work on the machine slows both sides; the load says how quiet the run was.
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "what": "one GLMM fit (Laplace), data in memory; median of repeats; both in this one run",
        "r_note": None if r else "Rscript with lme4 not found (or a smoke run): R skipped",
        "cases": rows,
    }
    (RESULTS / "glmm.json").write_text(json.dumps(meta, indent=2) + "\n")
    lines = [
        "# GLMM fit time: ours vs lme4",
        "",
        f"Measured {meta['measured']} on {meta['machine']}, {r or 'no R'}; {meta['what']}.",
        "",
        "| case (participants x rounds) | ours (s) | lme4 glmer (s) | speed-up |",
        "|---|---|---|---|",
    ]
    for row in rows:
        r = f"{row['lme4_median_s']:.2f}" if row["lme4_median_s"] else "skipped"
        s = f"{row['speedup']:.0f}x" if row["speedup"] else "-"
        lines.append(f"| {row['case']} | {row['python_median_s']:.3f} | {r} | {s} |")
    lines += [
        "",
        f"Load average (1 min) at the end of the run: {meta['load_average_1min_at_end']}.",
    ]
    if meta["r_note"]:
        lines += ["", meta["r_note"]]
    (RESULTS / "glmm.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
