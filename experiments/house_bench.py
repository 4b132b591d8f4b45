"""Issue 43's before/after speed check (experiments/house_bench.sh writes the files):
    python experiments/house_bench.py                 # medians and after/before ratios of the committed JSON
    python experiments/house_bench.py --ego OUT.json  # time an ego-view env (nav5's) in the checkout run from
The ego timing imports SwarmEnv from wherever the checkout keeps it (swarm_ppo.env before the cut,
swarm_ppo.env.swarm after), so the same script times both."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "house"


def time_ego(out: str, num_envs: int = 64, steps: int = 50, repeats: int = 5) -> None:
    sys.path.insert(0, str(Path.cwd()))
    import torch

    try:
        from swarm_ppo.core.cli import compose_config as compose
        from swarm_ppo.env.swarm import SwarmEnv
        from swarm_ppo.maps import dataset
    except ImportError:  # the flat layout before the package cut
        from swarm_ppo.cli import compose_config as compose

        from swarm_ppo import dataset
        from swarm_ppo.env import SwarmEnv
    torch.set_num_threads(1)
    rates = {}
    for experiment in ("nav5", "target1"):
        config = compose([f"experiment={experiment}"])
        maps = dataset.generate(config.data, config.env, seed=0, num_maps=128)
        env = SwarmEnv(config.env, maps, num_envs=num_envs)
        env.reset()
        actions = torch.randint(0, env.num_actions, (steps, num_envs), generator=torch.Generator().manual_seed(0))
        times = []
        for _ in range(repeats + 1):
            start = time.perf_counter()
            for a in actions:
                env.step(a)
            times.append(time.perf_counter() - start)
        rates[experiment] = round(steps * num_envs / statistics.median(times[1:]))
    Path(out).write_text(json.dumps({"benchmark": "ego env", "num_envs": num_envs, "env_steps_per_s": rates}) + "\n")


def rows() -> list[tuple[str, float, float]]:
    """(measure, median before, median after) over the rounds."""
    def runs(side: str, kind: str) -> list[dict]:
        return [json.loads(p.read_text()) for p in sorted(RESULTS.glob(f"{side}_{kind}_round*.json"))]

    measures: dict[str, dict[str, list[float]]] = {}
    for side in ("before", "after"):
        for run in runs(side, "env"):
            for r in run["results"]:
                if "env_steps_per_s" in r:
                    measures.setdefault(f"bench env {r['map']} B={r['num_envs']}", {}).setdefault(side, []).append(
                        r["env_steps_per_s"])
        for run in runs(side, "ego"):
            for name, rate in run["env_steps_per_s"].items():
                measures.setdefault(f"ego env {name} B={run['num_envs']}", {}).setdefault(side, []).append(rate)
        for run in runs(side, "train") + runs(side, "train2"):
            for r in run["results"]:
                key = f"bench train {r['experiment']} {r.get('variant', '')}".strip()
                measures.setdefault(key, {}).setdefault(side, []).append(r["train_env_steps_per_s"])
    return [(name, statistics.median(m["before"]), statistics.median(m["after"]))
            for name, m in measures.items() if "before" in m and "after" in m]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--ego", help="time the ego env of the checkout in the working directory into this file")
    args = parser.parse_args()
    if args.ego:
        time_ego(args.ego)
        return
    print("| measure (env-steps/s, median of the rounds) | before | after | after / before |")
    print("|---|---|---|---|")
    for name, before, after in rows():
        print(f"| {name} | {before:,.0f} | {after:,.0f} | {after / before:.3f} |")


if __name__ == "__main__":
    main()
