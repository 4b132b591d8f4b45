"""The held-out evaluation table of a paper experiment's report (exp2.md, exp3.md), from the JSON files that
experiments/paper_eval.sh writes (nothing typed by hand):

    python experiments/paper_eval_table.py experiments/results/exp3_p10_20_160k_eval

One row per controller and particle count: reached-all and collision-free with their 95% intervals, collisions per
episode and the mean steps of delivered episodes. Policy files first (policy_*.json, in name order), then the
baselines."""

import json
import sys
from pathlib import Path

BASELINES = ("corner", "follow_path", "oracle", "random")


def rate(summary: dict, key: str) -> str:
    lo, hi = summary[key]["ci95"]
    return f"{summary[key]['mean']:.3f} [{lo:.3f}, {hi:.3f}]"


def rows(folder: Path) -> list[str]:
    out = ["| controller | P | reached-all [95% CI] | collision-free [95% CI] | collisions / episode | steps |",
           "|---|---|---|---|---|---|"]
    files = sorted(folder.glob("policy_*.json")) + [folder / f"{b}.json" for b in BASELINES]
    for file in files:
        if not file.is_file():
            continue
        result = json.loads(file.read_text())
        label = file.stem if file.stem.startswith("policy") else f"`{file.stem}`"
        for row in result["rows"]:
            s = row["summary"]
            steps = s["steps_to_deliver"]["mean"]
            out.append(f"| {label} | {row['num_particles']} | {rate(s, 'reached_all_rate')} | "
                       f"{rate(s, 'collision_free_rate')} | {s['collisions_per_episode']['mean']:.2f} | "
                       f"{'—' if steps is None else f'{steps:.1f}'} |")
    return out


if __name__ == "__main__":
    if len(sys.argv) != 2 or not Path(sys.argv[1]).is_dir():
        raise SystemExit("usage: python experiments/paper_eval_table.py RESULTS_DIR (a folder of paper_eval.sh JSON)")
    print("\n".join(rows(Path(sys.argv[1]))))
