"""Does holding P− uniform explain the paper's TE column and its heat-map statements?

The paper reports H(P−) = log2 3 for every agent (Appendix E), where SPEC §2's P− (the policy
averaged over reachable opponent histories) sharpens with training. This trains Table I's six
pairs both ways — SPEC's TE reward, and TE = log2 3 − H(P+) (types ``pos_te_flat`` /
``neg_te_flat``) — 6 seeds x 30000 episodes each (~20 s), and prints Markdown:

    cd docs/reproduction && ../../.venv/bin/python why_entropy_differs.py > why_entropy_differs.md
"""

from __future__ import annotations

import numpy as np

from agents.experiments.common import NAMES, SELFPLAY_PAIRS, seats_of, selfplay, selfplay_rows
from agents.experiments.paper import paper_values
from agents.selfplay import TrainConfig

FLAT = {"non_te": "non_te", "pos_te": "pos_te_flat", "neg_te": "neg_te_flat"}
SEEDS = 6


def rows_of(mapping: dict[str, str]):
    pairs = [seats_of(mapping[a], mapping[b]) for a, b in SELFPLAY_PAIRS]
    return selfplay_rows(pairs, selfplay(pairs, SEEDS, TrainConfig(), "pairs"))


def main() -> None:
    spec_rows, flat_rows = rows_of({t: t for t in FLAT}), rows_of(FLAT)
    cc, additional = paper_values("tab:cc")["rows"], paper_values("tab:additional")["rows"]
    print("# Holding P− uniform: the paper's apparent TE, trained\n")
    print(f"{SEEDS} seeds x 30000 episodes per pair; trained policies, 5000 rounds, ε = 0.\n")
    print("| Pair | SRCP P1: SPEC TE | flat TE | paper | SRCL: SPEC TE | flat TE | paper |")
    print("|---|---|---|---|---|---|---|")
    for (a, b), spec, flat in zip(SELFPLAY_PAIRS, spec_rows, flat_rows, strict=True):
        ref = cc[f"{a}-{b}"]
        cells = [f"{r.mean[k]:.1f}" for k in ("srcp_p1",) for r in (spec, flat)]
        cells.append(f"{ref['srcp_p1']:.1f}")
        cells += [f"{r.mean['srcl']:.1f}" for r in (spec, flat)] + [f"{ref['srcl']:.1f}"]
        print(f"| {NAMES[a]} vs. {NAMES[b]} | " + " | ".join(cells) + " |")
    print("\n| Agent (pair, seat) | H(P+) SPEC | H(P+) flat | H(P−) SPEC | H(P−) flat "
          "| TE SPEC | log2 3 − H(P+) flat | paper TE |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    by_type: dict[str, dict[str, list[float]]] = {}
    for (a, b), spec, flat in zip(SELFPLAY_PAIRS, spec_rows, flat_rows, strict=True):
        for seat, agent in (("p1", a), ("p2", b)):
            m, f = spec.mean, flat.mean
            paper_te = additional[f"{a}-{b}"][f"te_{seat}"]
            print(
                f"| {NAMES[agent]} ({NAMES[a]} vs. {NAMES[b]}, {seat.upper()}) "
                f"| {m[f'h_plus_{seat}']:.3f} | {f[f'h_plus_{seat}']:.3f} "
                f"| {m[f'h_minus_{seat}']:.3f} | {f[f'h_minus_{seat}']:.3f} "
                f"| {m[f'te_{seat}']:.2f} | {f[f'te_flat_{seat}']:.2f} | {paper_te:.2f} |"
            )
            entry = by_type.setdefault(agent, {"spec": [], "flat": []})
            entry["spec"].append(m[f"h_plus_{seat}"])
            entry["flat"].append(f[f"h_plus_{seat}"])
    print("\nMean H(P+) by agent type (bits):\n")
    print("| Agent | SPEC TE reward | flat TE reward |\n|---|---|---|")
    for agent, entry in by_type.items():
        print(f"| {NAMES[agent]} | {np.mean(entry['spec']):.3f} | {np.mean(entry['flat']):.3f} |")


if __name__ == "__main__":
    main()
