"""Reproduced experiments of the paper, one module each: a config in, a result that renders itself.

``EXPERIMENTS`` maps the `corridor reproduce NAME` names to ``run(seeds, config) -> Result``
(see ``common.Result``: JSON, Markdown, PNG); `corridor reproduce all` runs them in this order.
"""

from agents.experiments import (
    additional,
    baselines,
    entropy_ablation,
    entropy_heatmap,
    learning_curves,
    mixed,
    sweeps,
    table1,
)

EXPERIMENTS = {
    "table1": table1.run,
    "baselines": baselines.run,
    "additional": additional.run,
    "mixed": mixed.run,
    "entropy-ablation": entropy_ablation.run,
    "sweep-phi": sweeps.run_phi,
    "sweep-history": sweeps.run_history,
    "entropy-heatmap": entropy_heatmap.run,
    "learning-curves": learning_curves.run,
}
