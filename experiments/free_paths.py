"""How long the single-particle free path (0,0,0) -> t is on a nav_scale setting's held-out maps, against its
step budget: the data set's A* path (`follow_path` replays it), which is the shortest collision-free route of one
particle, so no swarm can be delivered collision-free in fewer moves (experiments/nav_scale.md).

    python experiments/free_paths.py rooms40 tunnels40 > experiments/results/nav_scale/free_paths.json

Each setting is `experiment=nav5` with nav_scale_eval.sh's overrides for it, given below, since a Python script
cannot read the shell function."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from swarm_ppo.core.config import validate  # noqa: E402
from swarm_ppo.evaluation import evaluate  # noqa: E402
from tests.learning import compose_config  # noqa: E402

LARGER = ["env.max_steps=null", "eval.particles=[3,10]"]
SETTINGS = {  # the same overrides as experiments/nav_scale_eval.sh's `overrides`
    "rooms40": ["data.generator=rooms", "data.size=[40,40,40]", *LARGER, "eval.num_maps=100"],
    "tunnels40": ["data.generator=tunnels", "data.size=[40,40,40]", *LARGER, "eval.num_maps=100"],
}


def free_paths(setting: str) -> dict:
    config = validate(compose_config("experiment=nav5", "logger.progress=false", *SETTINGS[setting]))
    maps = evaluate.held_out_maps(config, config.eval.particles)
    moves = maps.path_lengths.astype(int) - 1  # path_lengths counts voxels, start and t included
    n, m, l = config.data.size
    budget = n + m + l + 20  # env.max_steps=null: the paper's budget
    return {"setting": setting, "overrides": SETTINGS[setting], "maps": len(moves), "budget": budget,
            "moves_median": float(np.median(moves)), "moves_p10": round(float(np.percentile(moves, 10)), 1),
            "moves_p90": round(float(np.percentile(moves, 90)), 1), "fits_budget": int((moves <= budget).sum())}


if __name__ == "__main__":
    names = sys.argv[1:] or list(SETTINGS)
    unknown = [name for name in names if name not in SETTINGS]
    if unknown:
        sys.exit(f"unknown setting {unknown[0]!r} (known: {', '.join(SETTINGS)})")
    print(json.dumps([free_paths(name) for name in names], indent=1))
