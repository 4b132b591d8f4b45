"""How a swarm moves through the 20³ buildings (issue 21): per controller, over the first episode of each held-out
rooms20 map, when the undelivered swarm first stands on one voxel (stacked), and where the failed episodes end.

    python experiments/gather_probe.py NAME [override ...]   # e.g. eval.checkpoint=... eval.shield=true
Writes experiments/results/nav_scale/gather_probe/NAME.json: per map, reached-all, the step the swarm first stacked
(null: never), its distinct voxels at the end, and D of its particles at the end (mean)."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from swarm_ppo.atomic import atomic_write, strict_json  # noqa: E402
from swarm_ppo.config import validate  # noqa: E402
from swarm_ppo.controllers import make_controller  # noqa: E402
from swarm_ppo.env import SwarmEnv  # noqa: E402
from swarm_ppo.evaluate import held_out_maps, with_start_sets  # noqa: E402
from tests.learning import compose_config  # noqa: E402

ROOMS20 = ("experiment=nav5", "data.generator=rooms", "data.size=[20,20,20]", "env.max_steps=null",
           "eval.num_maps=200", "torch_threads=1", "logger.progress=false")


def probe(name: str, overrides: list[str], particles: int = 10) -> dict:
    config = validate(compose_config(*ROOMS20, f"eval.particles=[{particles}]", *overrides))
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    maps = held_out_maps(config, [particles])
    env_cfg = dataclasses.replace(config.env, num_particles=particles, starts="dataset")
    env = SwarmEnv(env_cfg, with_start_sets(maps, config.env, particles, config.eval.data_seed), maps.num_maps,
                   seed=config.seed)
    controller = make_controller(config)
    obs = env.reset()
    b = env.num_envs
    stacked_at = torch.full((b,), -1)
    done = torch.zeros(b, dtype=torch.bool)
    reached = torch.zeros(b, dtype=torch.bool)
    spread_end = torch.zeros(b)
    cost_end = torch.zeros(b)
    for step in range(1, env.max_steps + 1):
        obs, _, terminated, truncated, info = env.step(controller(env, obs))
        # the state after this step, before any reset: info's final views hold the finished rows
        positions, delivered = env.positions.clone(), env.delivered.clone()
        if len(info.done_index):
            positions[info.done_index] = info.final_positions
            delivered[info.done_index] = info.final_delivered
        active = ~delivered
        # distinct voxels of the undelivered: the env.ego_swarm spread (distinct / count) times the count
        distinct = (env._swarm_extent(positions, active)[:, 0, 6] * active.sum(1)).round()
        newly = ~done & (stacked_at < 0) & (distinct <= 1)
        stacked_at[newly] = step
        ending = ~done & (terminated | truncated)
        spread_end[ending] = distinct[ending]
        cost = env._lookup(env.cost_flat, positions, env.map_index) * active
        cost_end[ending] = (cost.sum(1) / active.sum(1).clamp(min=1))[ending]
        reached |= ~done & terminated
        done |= ending
        if done.all():
            break
    return {"name": name, "overrides": overrides, "particles": particles,
            "reached_all": reached.float().tolist(), "stacked_at": [None if s < 0 else int(s) for s in stacked_at],
            "distinct_at_end": spread_end.tolist(), "mean_cost_to_go_at_end": cost_end.tolist()}


def summary(result: dict) -> str:
    reached = np.array(result["reached_all"]) > 0
    stacked = np.array([s is not None for s in result["stacked_at"]])
    failed = ~reached

    def mean(values, where):
        return float(np.mean(np.asarray(values, dtype=float)[where])) if where.any() else float("nan")

    return (f"{result['name']}: delivered {reached.mean():.3f}; stacked at some step {stacked.mean():.3f} "
            f"(delivered ones {mean(stacked, reached):.3f}, failed {mean(stacked, failed):.3f}); failed episodes end "
            f"on {mean(result['distinct_at_end'], failed):.1f} voxels, mean D "
            f"{mean(result['mean_cost_to_go_at_end'], failed):.1f}")


if __name__ == "__main__":
    name, overrides = sys.argv[1], sys.argv[2:]
    result = probe(name, overrides)
    out = Path(__file__).resolve().parent / "results" / "nav_scale" / "gather_probe" / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out) as f:
        f.write(strict_json(result).encode())
    print(summary(result))
