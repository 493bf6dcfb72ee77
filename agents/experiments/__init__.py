"""Reproduced experiments of the paper, one module each: a config in, a result that renders itself.

Each module exposes ``run(...) -> Result`` where ``Result`` has ``to_json()`` and
``to_markdown()``; ``EXPERIMENTS`` maps the `corridor reproduce NAME` names to them.
"""

from agents.experiments import table1

EXPERIMENTS = {"table1": table1}
