"""docs/sample-study/: a study played through a real server by simulated participants of known
types (8 Non-TE, 6 Pos-TE, 6 Neg-TE, 6 random: the bots of ``corridor simulate``, 100 rounds a
block), exported and reported with its types section (``corridor analyze report --turns``).

Run: ``python tools/sample_study.py`` (about ten minutes on two shared cores; long steps show
progress). The exports stay in the folder (gzipped), so the report can be made again from them.
"""

from __future__ import annotations

import gzip
import sys
from pathlib import Path

import corridor
from bots.driver import Simulation, policy_named, simulate
from bots.local import LocalServer
from bots.sim_study import sim_protocol

OUT = Path(__file__).resolve().parent.parent / "docs" / "sample-study"
PEOPLE = {"non_te": 8, "pos_te": 6, "neg_te": 6, "random": 6}
TITLE = "Sample study: 26 simulated participants of known types"


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    work = OUT.parent.parent / "build" / "sample-study"
    with LocalServer(work, sim_protocol(100, practice=2)) as server:
        for seed, (policy, n) in enumerate(PEOPLE.items()):
            print(f"{n} participants who play as {policy} ...", flush=True)
            sim = Simulation(
                server.base_url, server.study, n, policy_named(policy), concurrency=n,
                seed=seed, time_scale=0.0, admin_token=server.admin_token,
            )  # fmt: skip
            _, tally = simulate(sim)
            if tally.finished < n:
                raise SystemExit(f"{policy}: {tally.finished} of {n} finished")
        for kind in ("rounds", "turns", "surveys"):  # compressed: the turns are 11 MB of text
            with gzip.GzipFile(OUT / f"{kind}.csv.gz", "wb", mtime=0) as file:
                file.write(server.export(kind).encode())
    (OUT / "truth.csv").write_text(
        "policy,participants\n" + "".join(f"{p},{n}\n" for p, n in PEOPLE.items())
    )
    rel = OUT.relative_to(Path.cwd()) if OUT.is_relative_to(Path.cwd()) else OUT
    return corridor.main([
        "analyze", "report", "--rounds", str(rel / "rounds.csv.gz"),
        "--surveys", str(rel / "surveys.csv.gz"), "--turns", str(rel / "turns.csv.gz"),
        "--out", str(rel / "report"), "--title", TITLE,
    ])  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
