"""Render time of the analysis report (`analysis.report.render_report`), the call the study server
makes for a live study's report page: the paper's 26 participants and a 300-participant study
(90,000 rounds), 300 rounds and 15 survey answers each.

Writes benchmarks/results/report.json and report.md. Run from the repository root:
``.venv/bin/python benchmarks/bench_report.py``. Each case: median of repeats of the whole call
(frames in, HTML and Markdown out), and one run split into its phases (validation and the GLMM
with its refits, the survey tests; the three figures; the text).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from datetime import UTC, datetime

from harness import (  # benchmarks/, the script's folder
    results_dir,
    sized,
    write_json,
    write_markdown,
)

from analysis.data import validate_rounds, validate_surveys
from analysis.pipeline import analyse
from analysis.report import ReportMeta, build_report, render_report, report_figures
from analysis.synthetic import synthetic_rounds, synthetic_surveys

RESULTS = results_dir()
CASES = sized({"26 x 300": 26, "300 x 300": 300}, {"6 x 20": 6})
ROUNDS = sized(100, 20)
REPEATS = sized(3, 1)
META = ReportMeta(title="bench", stylesheet_url="/report.css")


def phases(rounds, surveys) -> dict[str, float]:
    start = time.perf_counter()
    analysis = analyse(validate_rounds(rounds), validate_surveys(surveys))
    fitted = time.perf_counter()
    report_figures(analysis)
    drawn = time.perf_counter()
    build_report(analysis, META)  # draws the figures again, then writes the text
    built = time.perf_counter()
    return {
        "analysis_s": fitted - start,
        "figures_s": drawn - fitted,
        "text_s": (built - drawn) - (drawn - fitted),
    }


def main() -> None:
    rows = []
    render_report(synthetic_rounds(6, 12, seed=1), None, META)  # imports, first allocations
    for label, participants in CASES.items():
        rounds = synthetic_rounds(participants, ROUNDS, seed=participants)
        surveys = synthetic_surveys(rounds, seed=participants)
        times = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            report = render_report(rounds, surveys, META)
            times.append(time.perf_counter() - start)
        row = {
            "case": label,
            "rounds": len(rounds),
            "median_s": statistics.median(times),
            "times_s": times,
            "html_bytes": len(report.html.encode()),
            **phases(rounds, surveys),
        }
        rows.append(row)
        print(
            label,
            json.dumps(
                {k: round(v, 3) for k, v in row.items() if k.endswith("_s") and k != "times_s"}
            ),
        )
    data = {
        "measured": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        # Other work on the machine slows the run; the load says how quiet it was.
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "cases": rows,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_json("report", data)
    lines = [
        "# Report render time",
        "",
        f"Measured {data['measured']} on {data['machine']}; `render_report(rounds, surveys, meta)`"
        f" from export frames to HTML and Markdown text, median of {REPEATS}; one run split into "
        "phases.",
        "",
        "| participants x rounds | rounds | render (s) | analysis (s) | figures (s) | text (s) "
        "| HTML (kB) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['rounds']:,} | {r['median_s']:.2f} | {r['analysis_s']:.2f} | "
            f"{r['figures_s']:.2f} | {r['text_s']:.2f} | {r['html_bytes'] / 1000:.0f} |"
        )
    lines += [
        "",
        "Analysis: validation, the GLMM, its four likelihood-ratio refits, contrasts, marginal "
        "means and the survey tests. Figures: fig:cc_us, fig:survey and success over rounds as "
        "PNG (120 dpi).",
        "",
        f"Load average (1 min) at the end of the run: {data['load_average_1min_at_end']} "
        "(2 cores).",
    ]
    write_markdown("report", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
