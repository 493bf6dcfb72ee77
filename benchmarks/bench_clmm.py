"""Fit time of the ordinal mixed model of the survey items (``--model clmm``): ours against
ordinal::clmm's default fit, same answers, same machine.

Writes benchmarks/results/clmm.json and clmm.md. Run from the repository root:
``nice -n 19 .venv/bin/python benchmarks/bench_clmm.py``. Cases: the paper-sized fixture (26
participants, 5 items) and 300 simulated participants (every item). Each side times the fits
alone (answers in memory), median of repeats; without Rscript (with ordinal) the R side is
skipped and the results say so. A smoke run (harness.smoke) leaves R out.
"""

from __future__ import annotations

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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from harness import sized, smoke, wait_until_quiet, write_json, write_markdown

from analysis.clmm import fit_clmm
from analysis.data import load_surveys, validate_surveys
from analysis.synthetic import synthetic_rounds, synthetic_surveys

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "analysis" / "fixtures"
REPEATS = sized(5, 1)
#: The simulated case's participants.
SIMULATED = sized(300, 12)
R_CODE = """
suppressPackageStartupMessages(library(ordinal))
d <- read.csv(commandArgs(TRUE)[1])
d <- d[!is.na(d$response), ]
times <- c()
for (r in 1:{repeats}) {
  start <- proc.time()[["elapsed"]]
  for (item in unique(d$item)) {
    x <- d[d$item == item, ]
    x$response <- factor(x$response, ordered = TRUE)
    suppressWarnings(clmm(response ~ opponent + (1 | participant_id), data = x))
  }
  times <- c(times, proc.time()[["elapsed"]] - start)
}
cat(median(times), "\\n")
"""


def cases() -> dict:
    large = synthetic_surveys(synthetic_rounds(SIMULATED, 4, seed=11), seed=11)
    return {"26 participants": load_surveys(FIXTURES / "paper_surveys.csv.gz"),
            f"{SIMULATED} participants": validate_surveys(large, source="simulated")}  # fmt: skip


def ours(answers) -> float:
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _, item in answers.groupby("item", sort=False):
            fit_clmm(item)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def theirs(answers) -> float | None:
    if smoke() or not shutil.which("Rscript"):  # a smoke run leaves R out
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "answers.csv"
        answers.to_csv(path, index=False)
        script = Path(tmp) / "bench.R"
        script.write_text(R_CODE.replace("{repeats}", str(REPEATS)))
        out = subprocess.run(["Rscript", str(script), str(path)], capture_output=True, text=True)
        if out.returncode:
            print(out.stderr, file=sys.stderr)
            return None
        return float(out.stdout.split()[-1])


if __name__ == "__main__":
    machine = wait_until_quiet(at_most=60)
    rows = []
    for name, answers in cases().items():
        rows.append({"case": name, "items": int(answers["item"].nunique()),
                     "answers": int(answers["response"].notna().sum()),
                     "ours_seconds": round(ours(answers), 3),
                     "r_seconds": theirs(answers)})  # fmt: skip
    data = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        "before": machine,
        "repeats": REPEATS,
        "cases": rows,
    }
    write_json("clmm", data)
    lines = [
        "# Ordinal mixed model (CLMM) fit time\n",
        f"Measured {data['measured_at']} on {data['machine']}; others kept "
        f"{100 * machine['others_busy']:.0f} % of the cores busy (load average "
        f"{machine['load_average']:.2f}). Every item of the case, median of {REPEATS} runs; R is "
        "ordinal::clmm with its defaults (which stop short of the optimum we report, see "
        "docs/analysis.md).\n",
        "| case | items | answers | ours (s) | ordinal::clmm (s) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        shown = "smoke run" if smoke() else "no Rscript"
        shown = shown if r["r_seconds"] is None else f"{r['r_seconds']:.3f}"
        lines.append(f"| {r['case']} | {r['items']} | {r['answers']} | {r['ours_seconds']:.3f} "
                     f"| {shown} |")  # fmt: skip
    write_markdown("clmm", "\n".join(lines) + "\n")
    print("\n".join(lines))
