"""How a swarm moves through the buildings (issue 21): per controller, over the first episode of each held-out
rooms20 map (or rooms40long's, --setting; 10 particles unless --particles), when the undelivered swarm first stands
on one voxel (stacked), and where the failed episodes end.

    python experiments/gather_probe.py [--particles N] [--setting S] NAME [override ...]  # e.g. eval.checkpoint=...
    python experiments/gather_probe.py --summary NAME [experiments/results/nav_scale/SETTING/oracle.json]
Writes experiments/results/nav_scale/gather_probe/NAME.json: the maps' record (as evaluate writes it; the summary
refuses an oracle file of other maps), per map, reached-all, the step the swarm first stacked
(null: never), its distinct voxels at the end, and the mean D of its undelivered particles after every step until
the episode ends (the last entry: at the end), from which the summary reads whether a lost swarm stalls or wanders."""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from swarm_ppo.core.atomic import atomic_write, strict_json  # noqa: E402
from swarm_ppo.core.config import validate  # noqa: E402
from swarm_ppo.env.swarm import SwarmEnv  # noqa: E402
from swarm_ppo.evaluation.evaluate import held_out_maps, maps_record, with_start_sets  # noqa: E402
from swarm_ppo.evaluation.factory import make_controller  # noqa: E402
from tests.learning import compose_config  # noqa: E402

# the held-out maps of experiments/nav_scale_eval.sh's settings of the same names (the oracle's files pair with them)
SETTINGS = {"rooms20": ("data.size=[20,20,20]", "env.max_steps=null", "eval.num_maps=200"),
            "rooms40long": ("data.size=[40,40,40]", "env.max_steps=400", "eval.num_maps=100")}


def probe(name: str, overrides: list[str], particles: int = 10, setting: str = "rooms20") -> dict:
    config = validate(compose_config("experiment=nav5", "data.generator=rooms", *SETTINGS[setting], "torch_threads=1",
                                     "logger.progress=false", f"eval.particles=[{particles}]", *overrides))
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
    cost_by_step = []  # per step (B,): mean D of the undelivered after it, NaN once the episode has ended
    for step in range(1, env.max_steps + 1):
        episode_maps = env.map_index.clone()  # an auto-reset may move a finished env to another map
        obs, _, terminated, truncated, info = env.step(controller(env, obs))
        # the state after this step, before any reset: info's final views hold the finished rows
        positions, delivered = env.positions.clone(), env.delivered.clone()
        if len(info.done_index):
            positions[info.done_index] = info.final_positions
            delivered[info.done_index] = info.final_delivered
        active = ~delivered
        # distinct voxels of the undelivered: sort each env's flat indices (-1 for the delivered), count the changes
        flat = torch.where(active, (positions * env.strides).sum(-1), -1).sort(1).values  # (B, P)
        distinct = (flat[:, 1:] != flat[:, :-1]).logical_and(flat[:, 1:] >= 0).sum(1) + (flat[:, 0] >= 0)
        newly = ~done & (stacked_at < 0) & (distinct <= 1)
        stacked_at[newly] = step
        ending = ~done & (terminated | truncated)
        spread_end[ending] = distinct[ending]
        cost = env.cost_at(positions, episode_maps) * active
        cost_by_step.append(torch.where(done, float("nan"), cost.sum(1) / active.sum(1).clamp(min=1)))
        reached |= ~done & terminated
        done |= ending
        if done.all():
            break
    by_episode = torch.stack(cost_by_step, 1)  # (B, steps)
    trajectories = [[round(float(c), 3) for c in row[~row.isnan()]] for row in by_episode]
    return {"name": name, "setting": setting, "overrides": overrides, "particles": particles,
            "maps": maps_record(config, maps),
            "reached_all": reached.float().tolist(), "stacked_at": [None if s < 0 else int(s) for s in stacked_at],
            "distinct_at_end": spread_end.tolist(), "mean_cost_to_go_by_step": trajectories}


def summary(result: dict, oracle: dict | None = None) -> str:
    """Where the episodes were lost; with oracle (an evaluate JSON of the oracle on the same maps and start sets,
    results/nav_scale/rooms20/oracle.json) also on how many of the failed maps the oracle delivers cleanly."""
    reached = np.array(result["reached_all"]) > 0
    stacked = np.array([s is not None for s in result["stacked_at"]])
    failed = ~reached

    def mean(values, where):
        return float(np.mean(np.asarray(values, dtype=float)[where])) if where.any() else float("nan")

    paths = result["mean_cost_to_go_by_step"]
    # when the swarm last came closer: the step its mean D last fell below every earlier value
    last_gain = [max([0] + [i + 1 for i in range(1, len(path)) if path[i] < min(path[:i])]) for path in paths]
    # a stack moves as one particle, so every step after it formed on which D did not fall was lost
    lost = [np.nan if s is None else int((np.diff(path[s - 1:]) >= 0).sum())
            for path, s in zip(paths, result["stacked_at"], strict=True)]
    first, last, length = ([p[0] for p in paths], [p[-1] for p in paths], [len(p) for p in paths])
    lines = [f"{result['name']}: delivered {reached.mean():.3f}; stacked at some step {stacked.mean():.3f} (delivered "
             f"ones {mean(stacked, reached):.3f}, failed {mean(stacked, failed):.3f})",
             f"  mean D after the first step: delivered {mean(first, reached):.1f}, failed {mean(first, failed):.1f}; "
             f"failed episodes end on {mean(result['distinct_at_end'], failed):.1f} voxels with mean D "
             f"{mean(last, failed):.1f}, last came closer at step {mean(last_gain, failed):.1f} of "
             f"{mean(length, failed):.0f}",
             f"  steps lost after stacking (D did not fall): delivered {mean(lost, reached & stacked):.1f}, failed "
             f"{mean(lost, failed & stacked):.1f}"]
    if oracle is not None:
        if result.get("maps") != oracle["maps"]:  # episode i is paired with the oracle's map i
            raise SystemExit(f"{result['name']} and the oracle's file were run on different maps or start sets "
                             f"({result.get('maps')} vs {oracle['maps']}); rerun the probe")
        row = next(r for r in oracle["rows"] if r["num_particles"] == result["particles"])["episodes"]
        clean = (np.array(row["reached_all"]) > 0) & (np.array(row["collisions"]) == 0)
        def count(where):
            return f"{int((where & clean).sum())} of the {int(where.sum())}"

        lines.append(f"  the oracle delivers cleanly on {count(failed)} failed maps: {count(failed & ~stacked)} never "
                     f"stacked, {count(failed & stacked)} stacked")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--summary", action="store_true", help="report a committed probe NAME, no rerun")
    parser.add_argument("--particles", type=int, default=10)
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="rooms20")
    parser.add_argument("name")
    parser.add_argument("rest", nargs="*", help="overrides (with --summary: an oracle JSON of the same maps)")
    args = parser.parse_args()
    out_dir = Path(__file__).resolve().parent / "results" / "nav_scale" / "gather_probe"
    if args.summary:
        oracle = json.loads(Path(args.rest[0]).read_text()) if args.rest else None
        print(summary(json.loads((out_dir / f"{args.name}.json").read_text()), oracle))
        return
    result = probe(args.name, args.rest, args.particles, args.setting)
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_write(out_dir / f"{args.name}.json") as f:
        f.write(strict_json(result).encode())
    print(summary(result))


if __name__ == "__main__":
    main()
