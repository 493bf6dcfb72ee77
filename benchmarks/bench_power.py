"""Wall time of a full power analysis: 200 simulated studies at each of 12, 18, 24, 30
participants (100 rounds per block), each refitted with the GLMM.

Writes benchmarks/results/power.json, power.md and power.png. Run from the repository root:
``.venv/bin/python benchmarks/bench_power.py``. Effects: the defaults of
``analysis.synthetic.StudyEffects`` (near the paper's human study).
"""

from __future__ import annotations

import json
import os
import platform
from datetime import UTC, datetime

from harness import results_dir, sized  # benchmarks/, the script's folder
from tqdm import tqdm

from analysis.power import first_size_reaching, power_analysis

RESULTS = results_dir()
SIZES, SIMS = sized(((12, 18, 24, 30), 200), ((6,), 2))

if __name__ == "__main__":
    with tqdm(total=len(SIZES) * SIMS, desc="power", unit="fit") as bar:
        result = power_analysis(SIZES, SIMS, on_fit=bar.update)
    data = {
        "measured_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()} x{os.cpu_count()}, Python {platform.python_version()}",
        **result.to_json(),
        "first_size_with_80_percent": first_size_reaching(result),
        "load_average": os.getloadavg()[0],
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "power.json").write_text(json.dumps(data, indent=2) + "\n")
    reached = "\n".join(f"- {k}: {v or 'not within the sizes'}" for k, v in data[
        "first_size_with_80_percent"].items())  # fmt: skip
    page = (
        f"# Power analysis: wall time and table\n\nMeasured {data['measured_at']} on "
        f"{data['machine']}; load average (1 min) at the end {data['load_average']:.2f}.\n\n"
        + result.to_markdown()
        + f"\nSmallest simulated size with 80 % power:\n\n{reached}\n\n![power](power.png)\n"
    )
    (RESULTS / "power.md").write_text(page)
    result.plot(RESULTS / "power.png")
    print(page)
