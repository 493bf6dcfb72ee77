"""Reproduced experiments of the paper, one module each: a config in, a result that renders itself.

``EXPERIMENTS`` maps the `corridor reproduce NAME` names to ``run(seeds, config) -> Result``
(see ``common.Result``: JSON, Markdown, PNG); `corridor reproduce all` runs them in this order.
Its modules (SciPy's optimisers among them) are imported on first use of ``EXPERIMENTS``:
``NAMES`` is all the command line needs, and every `corridor` command builds that parser
(`corridor serve` paid a second of CPU for them at each start).
"""

from __future__ import annotations

import importlib

#: Each experiment's module and function, in the order `corridor reproduce all` runs them.
_RUNS = {
    "table1": ("table1", "run"),
    "baselines": ("baselines", "run"),
    "additional": ("additional", "run"),
    "mixed": ("mixed", "run"),
    "entropy-ablation": ("entropy_ablation", "run"),
    "sweep-phi": ("sweeps", "run_phi"),
    "sweep-history": ("sweeps", "run_history"),
    "entropy-heatmap": ("entropy_heatmap", "run"),
    "learning-curves": ("learning_curves", "run"),
}
NAMES = tuple(_RUNS)


def __getattr__(name: str):
    if name != "EXPERIMENTS":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    experiments = {
        key: getattr(importlib.import_module(f"{__name__}.{module}"), function)
        for key, (module, function) in _RUNS.items()
    }
    globals()["EXPERIMENTS"] = experiments
    return experiments
