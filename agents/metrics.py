"""Performance measures of a pair (paper §4.1 and Appendix C): SRCP, SRCL, SRP, SRM, TE, CPS."""

from __future__ import annotations

import numpy as np

from agents.rules import MEET, PASS, RANDOM_MEET_RATE
from agents.selfplay import Logs

#: Metric names in the order tables and summaries list them.
METRICS = (
    "srcp_p1", "srcp_p2", "srcl", "srp_p1", "srm_p1", "srp_p2", "srm_p2", "te_p1", "te_p2", "cps",
)  # fmt: skip


def success(logs: Logs) -> np.ndarray:
    """(E, 2) bool: did each seat reach its objective."""
    return (logs.objective == MEET) == logs.met[:, None].astype(bool)


def _rate(hits: np.ndarray, where: np.ndarray) -> float:
    return float(hits[where].mean()) if where.any() else float("nan")


def collective_performance(srp: tuple[float, float], srm: tuple[float, float]) -> float:
    """CPS (eq. CPS): success weighted by how hard each objective is by chance (BSRP, BSRM)."""
    bsrm = RANDOM_MEET_RATE
    bsrp = 1 - bsrm
    return sum(0.5 * ((1 - bsrp) * p + (1 - bsrm) * m) for p, m in zip(srp, srm, strict=True))


def pair_metrics(logs: Logs, learners: tuple[bool, bool] = (True, True)) -> dict[str, float]:
    """All metrics of one run's logs; TE only for seats that learn a Q-table (else NaN)."""
    won = success(logs)
    collaboration = logs.objective[:, 0] == logs.objective[:, 1]
    out = {
        "srcp_p1": _rate(won[:, 0], ~collaboration),
        "srcp_p2": _rate(won[:, 1], ~collaboration),
        "srcl": _rate(won[:, 0], collaboration),
    }
    for i, seat in enumerate(("p1", "p2")):
        out[f"srp_{seat}"] = _rate(won[:, i], logs.objective[:, i] == PASS)
        out[f"srm_{seat}"] = _rate(won[:, i], logs.objective[:, i] == MEET)
        out[f"te_{seat}"] = float(logs.te[:, i].mean()) if learners[i] else float("nan")
        out[f"h_plus_{seat}"] = float(logs.h_plus[:, i].mean()) if learners[i] else float("nan")
        out[f"h_minus_{seat}"] = float(logs.h_minus[:, i].mean()) if learners[i] else float("nan")
    out["cps"] = collective_performance(
        (out["srp_p1"], out["srp_p2"]), (out["srm_p1"], out["srm_p2"])
    )
    return out


def mean_std(rows: list[dict[str, float]]) -> tuple[dict[str, float], dict[str, float]]:
    """Mean and sample std (ddof = 1; 0 for a single seed) across seeds, key by key."""
    mean, std = {}, {}
    for key in rows[0]:
        v = np.array([r[key] for r in rows], dtype=float)
        if np.isnan(v).all():
            mean[key] = std[key] = float("nan")
            continue
        mean[key] = float(v.mean())
        std[key] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    return mean, std
