"""What the server benchmarks share: how busy others keep the machine, how much CPU a process
tree used, and the code of an earlier commit to measure beside the working tree's.

The machine is shared with other engineers' work. Besides the load average, each level records
the share of the cores that others' work took just before it (from ``/proc/stat``), and waits
while that is high. Niced work counts: with the kernel's autogroups (on here), ``nice`` orders
processes only within one session, and another session's niced test run took a core from the
server as readily as any other.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import tarfile
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: ``CORRIDOR_BENCH_SMOKE=DIR``: a smoke run (tests/test_benchmarks.py): the script runs at a tiny
#: size, to show that it runs, and writes its results to DIR instead of benchmarks/results/.
SMOKE_ENV = "CORRIDOR_BENCH_SMOKE"


def smoke() -> bool:
    return bool(os.environ.get(SMOKE_ENV))


def sized(full, tiny):
    """``full``, or ``tiny`` in a smoke run."""
    return tiny if smoke() else full


#: ``CORRIDOR_BENCH_POSTGRES=FOLDER``: in a smoke run, the PostgreSQL cluster (tests/postgres.py)
#: running in FOLDER, which the scripts share instead of each starting one (seconds each).
POSTGRES_ENV = "CORRIDOR_BENCH_POSTGRES"


def postgres(durable: bool = True):
    """A throwaway PostgreSQL cluster, started (tests/postgres.py; ``durable``: PostgreSQL's own
    defaults, each commit waiting for its log); in a smoke run given one, that one. Without
    PostgreSQL the script exits saying so."""
    from tests.postgres import PostgresCluster, binaries

    if smoke() and os.environ.get(POSTGRES_ENV):
        return PostgresCluster.running(Path(os.environ[POSTGRES_ENV]))
    if binaries() is None:
        raise SystemExit("PostgreSQL is not installed (make postgres)")
    return PostgresCluster(binaries(), durable=durable).start()


def results_dir() -> Path:
    """Where a benchmark writes its results: benchmarks/results/, or a smoke run's folder."""
    folder = Path(os.environ[SMOKE_ENV]) if smoke() else ROOT / "benchmarks" / "results"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_json(name: str, data) -> Path:
    """``data`` as ``<name>.json`` in :func:`results_dir` (indented; numpy numbers as floats)."""
    path = results_dir() / f"{name}.json"
    path.write_text(json.dumps(data, indent=2, default=float) + "\n")
    return path


def write_markdown(name: str, text: str) -> Path:
    """``text`` as ``<name>.md`` in :func:`results_dir`."""
    path = results_dir() / f"{name}.md"
    path.write_text(text)
    return path


#: Wait before a level while others' work keeps more than this share of the cores busy.
BUSY_LIMIT = float(os.environ.get("CORRIDOR_BENCH_BUSY_LIMIT", "0.25"))
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_times() -> tuple[int, int]:
    """(busy, total) jiffies over all cores since boot."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields[:8]
    return user + nice + system + irq + softirq + steal, sum(fields[:8])


def others_busy(seconds: float | None = None) -> float:
    """The share of all cores that work kept busy over ``seconds`` (niced work included; 5 s, or
    0.2 s in a smoke run, whose figures are not kept)."""
    busy0, total0 = _cpu_times()
    time.sleep(sized(5.0, 0.2) if seconds is None else seconds)
    busy1, total1 = _cpu_times()
    return (busy1 - busy0) / max(1, total1 - total0)


def wait_until_quiet(limit: float = BUSY_LIMIT, at_most: float = 300.0) -> dict:
    """Wait (up to ``at_most`` s) until others' normal-priority work takes under ``limit`` of
    the cores; what the machine was like then, to be recorded with the level. A smoke run
    waits for nothing: it records the machine over a tenth of a second."""
    start = time.monotonic()
    if smoke():
        return {
            "load_average": os.getloadavg()[0],
            "others_busy": others_busy(0.1),
            "waited_seconds": 0.0,
        }
    while True:
        busy = others_busy()
        if busy < limit or time.monotonic() - start > at_most:
            return {
                "load_average": os.getloadavg()[0],
                "others_busy": busy,
                "waited_seconds": time.monotonic() - start,
            }
        print(f"   others keep {busy:.0%} of the cores busy; waiting", flush=True)
        time.sleep(10)


def tree_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` and its live descendants, plus what its
    waited-for children used."""
    return sum(tree_cpu_by_process(pid).values())


def tree_cpu_by_process(pid: int) -> dict[int, float]:
    """:func:`tree_cpu_seconds`, for each process of the tree apart."""
    children: dict[int, list[int]] = {}
    stats: dict[int, list[str]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                text = (entry / "stat").read_text()
            except OSError:
                continue  # gone meanwhile
            fields = text.rsplit(")", 1)[1].split()
            stats[int(entry.name)] = fields
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, todo = {}, [pid]
    while todo:
        current = todo.pop()
        fields = stats.get(current)
        if fields is None:
            continue
        # utime, stime, cutime, cstime are fields 14-17 of stat (11-14 after the name).
        found[current] = sum(int(v) for v in fields[11:15]) / CLOCK_TICKS
        todo += children.get(current, [])
    return found


class CpuSampler:
    """The CPU a process tree (a server and its workers) uses while the ``with`` block runs:
    ``cores``, its mean over the block, and ``busiest``, the largest share of one core that
    any one of its processes took in any one second. A worker is one event loop on one core,
    so a busiest second near 1.0 is a worker that had more to do than a core could give."""

    def __init__(self, pid: int, seconds: float = 1.0):
        self.pid, self.seconds = pid, seconds
        self.cores = self.busiest = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> CpuSampler:
        self._start = (time.monotonic(), tree_cpu_by_process(self.pid))
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        at, used = time.monotonic(), tree_cpu_by_process(self.pid)
        self.cores = (sum(used.values()) - sum(self._start[1].values())) / (at - self._start[0])

    def _run(self) -> None:
        last_at, last = self._start
        while not self._stop.wait(self.seconds):
            at, used = time.monotonic(), tree_cpu_by_process(self.pid)
            shares = [(v - last.get(p, v)) / (at - last_at) for p, v in used.items()]
            self.busiest = max([self.busiest, *shares])
            last_at, last = at, used


def checkout(ref: str) -> Path:
    """The files of commit ``ref`` in a new temporary folder (``git archive``), to serve from
    (``bots.local.LocalServer(source=...)``) beside the working tree, in the same run."""
    folder = Path(tempfile.mkdtemp(prefix=f"corridor-{ref[:12]}-"))
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", ref],
        capture_output=True,
        check=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    return folder


def served_versions(before: str | None, after: Path | None = None) -> list[tuple[str, Path | None]]:
    """The versions a benchmark serves, in order: commit ``before`` (checked out), if given,
    then this working tree (``after``: its folder, where a script needs one)."""
    found: list[tuple[str, Path | None]] = [("after", after)]
    if before:
        found.insert(0, (f"before ({before})", checkout(before)))
    return found
