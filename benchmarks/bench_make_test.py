"""`make test` on a fresh clone, at an earlier commit and at this one, one after the other.

Each commit is cloned anew into a temporary folder (no .venv, no caches: what CI starts from)
and `make test` runs there as CI runs it; the wall time covers the install and the suite.
The suites differ (tests are added with the code), so the comparison that says whether the same
work got faster is per test: each run writes a JUnit file, and the tests that both suites hold
(by node id) are summed apart from the ones only one of them has. The machine is shared: each
run first waits for a quiet machine (harness.wait_until_quiet) and records the load.
Writes results/make_test.json and .md.

In a smoke run (tests/test_benchmarks.py) each clone runs one quick test with this process's
Python instead of `make test`, so that the cloning, timing, reading and writing are exercised
in seconds.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from harness import smoke, wait_until_quiet, write_json, write_markdown

ROOT = Path(__file__).resolve().parents[1]
SMOKE_TEST = "tests/test_benchmarks.py::test_every_benchmark_script_is_smoked"
#: pytest's last line: "1340 passed, 11 skipped in 860.12s (0:14:20)", framed by "=" unless -q.
SUMMARY = re.compile(r"^=* ?(\d+ (?:passed|failed|error).*?) in ([\d.]+)s", re.MULTILINE)


def test_times(junit: Path) -> dict[str, float]:
    """Node id -> seconds, for each test case of a JUnit file (skipped ones left out)."""
    found = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        if case.find("skipped") is None:
            found[f"{case.get('classname')}::{case.get('name')}"] = float(case.get("time") or 0)
    return found


def compare(before: dict[str, float], after: dict[str, float]) -> dict:
    """The tests both runs hold, summed in each, and those only one holds."""
    common = before.keys() & after.keys()
    only_before, only_after = before.keys() - after.keys(), after.keys() - before.keys()
    return {
        "common_tests": len(common),
        "common_seconds_before": round(sum(before[t] for t in common), 1),
        "common_seconds_after": round(sum(after[t] for t in common), 1),
        "only_before_tests": len(only_before),
        "only_before_seconds": round(sum(before[t] for t in only_before), 1),
        "only_after_tests": len(only_after),
        "only_after_seconds": round(sum(after[t] for t in only_after), 1),
    }


def rev_parse(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", "-C", str(repo), "rev-parse", *args], capture_output=True,
                          text=True, check=True)  # fmt: skip
    return done.stdout.strip()


def run_at(ref: str, command: list[str], work: Path) -> dict:
    """Clone ``ref`` into ``work``, run ``command`` there; its wall time, the pytest summary and
    the per-test times."""
    clone = work / ref[:12]
    subprocess.run(["git", "clone", "-q", "--shared", str(ROOT), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "-q", ref], check=True)
    junit = clone / "junit.xml"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTEST_ADDOPTS"] = f"{env.get('PYTEST_ADDOPTS', '')} --junitxml={junit}".strip()
    env.pop("CORRIDOR_BENCH_SMOKE", None)  # the clone's suite is a suite, not a smoke run
    machine = wait_until_quiet()
    start = time.perf_counter()
    done = subprocess.run(command, cwd=clone, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    (work / f"{ref[:12]}.log").write_text(done.stdout + done.stderr)
    summary = SUMMARY.findall(done.stdout)
    counts, pytest_seconds = summary[-1] if summary else ("", "nan")
    return {
        "commit": rev_parse(clone, "--short", "HEAD"),
        "returncode": done.returncode,
        "wall_seconds": round(wall, 1),
        "pytest_seconds": float(pytest_seconds),
        "outcome": counts,
        "machine_before": machine,
        "load_average_after": os.getloadavg()[0],
        "tests": test_times(junit) if junit.exists() else {},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="3cd2831", help="the earlier commit (default: "
                        "issue 27's start)")  # fmt: skip
    parser.add_argument("--after", default="HEAD", help="the later commit (default: HEAD)")
    parser.add_argument("--command", default="make test", help="what runs in each clone")
    args = parser.parse_args()
    command = shlex.split(args.command)
    if smoke():
        command = [sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", SMOKE_TEST]
    refs = [rev_parse(ROOT, ref) for ref in (args.before, args.after)]
    with tempfile.TemporaryDirectory(prefix="corridor-make-test-") as tmp:
        runs = {}
        for label, ref in zip(("before", "after"), refs, strict=True):
            print(f"{label}: {ref[:12]}: {' '.join(command)} on a fresh clone", flush=True)
            runs[label] = run_at(ref, command, Path(tmp))
            print(f"   {runs[label]['wall_seconds']} s, {runs[label]['outcome']}", flush=True)
    per_test = compare(runs["before"].pop("tests"), runs["after"].pop("tests"))
    results = {"command": " ".join(command), **runs, "per_test": per_test}
    write_json("make_test", results)
    write_markdown("make_test", markdown(results))


def markdown(results: dict) -> str:
    before, after, per = results["before"], results["after"], results["per_test"]

    def load(run: dict) -> str:
        machine = run["machine_before"]
        return f"{machine['load_average']:.2f}; {machine['others_busy']:.0%}"

    rows = [
        ("wall time, install + suite (s)", before["wall_seconds"], after["wall_seconds"]),
        ("pytest's own time (s)", before["pytest_seconds"], after["pytest_seconds"]),
        ("outcome", before["outcome"], after["outcome"]),
        (f"the {per['common_tests']} tests both hold, summed (s)",
         per["common_seconds_before"], per["common_seconds_after"]),
        ("tests only one holds: count, summed (s)",
         f"{per['only_before_tests']}, {per['only_before_seconds']}",
         f"{per['only_after_tests']}, {per['only_after_seconds']}"),
        ("load before (1-min average; others' share of the cores)", load(before), load(after)),
    ]  # fmt: skip
    return (
        "# `make test` on a fresh clone, before and after (bench_make_test.py)\n\n"
        f"`{results['command']}` in a new clone of each commit, one after the other on this "
        "machine's 2 cores; wall time includes the install into a new .venv. The per-test rows "
        "sum pytest's own time per test (JUnit), which with 2 workers adds up to about twice "
        "the suite's wall time.\n\n"
        f"| measure | before ({before['commit']}) | after ({after['commit']}) |\n|---|---|---|\n"
        + "".join(f"| {name} | {b} | {a} |\n" for name, b, a in rows)
    )


if __name__ == "__main__":
    main()
