"""The table of experiments/drift_probe.sh's runs (experiments/results/drift/probe[_interior]/*.json), from the JSON
alone:
    python experiments/drift_probe_table.py [interior]"""

from __future__ import annotations

import json
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "drift"
CONTROLLERS = {"nav_scale": "`nav_scale.pt`, its rules",
               "nav_scale_no_hold": "`nav_scale.pt`, its rules without the hold (`eval.hold_hand_off=false`)",
               "target1": "`target1.pt`, its rules",
               "oracle": "oracle, planned once (blind)", "oracle_mpc": "oracle replanning every step",
               "compaction": "compaction, planned once", "descend": "`descend`, closed loop"}


def main() -> None:
    probe = RESULTS / ("probe_interior" if sys.argv[1:] == ["interior"] else "probe")
    levels = sorted({float(p.stem.rsplit("_b", 1)[1]) for p in probe.glob("*.json")})
    print("| controller | measure | " + " | ".join(f"Brownian {p:g}" for p in levels) + " |")
    print("|---|---|" + "---|" * len(levels))
    for name, label in CONTROLLERS.items():
        runs = {p: probe / f"{name}_b{p:g}.json" for p in levels}
        if not all(f.exists() for f in runs.values()):
            continue
        summaries = {p: json.loads(f.read_text())["rows"][0]["summary"] for p, f in runs.items()}
        for key, measure in (("delivered_fraction", "delivered fraction"), ("reached_all_rate", "all delivered"),
                             ("collision_free_rate", "collision-free")):
            cells = [f"{s[key]['mean']:.2f}" if key in s else "—" for s in summaries.values()]
            print(f"| {label} | {measure} | " + " | ".join(cells) + " |")
        rows = [json.loads(f.read_text())["rows"][0] for f in runs.values()]
        if "ms_per_decision_median" in rows[0]:
            print(f"| {label} | ms per decision (median) | "
                  + " | ".join(f"{r['ms_per_decision_median']:.1f}" for r in rows) + " |")


if __name__ == "__main__":
    main()
