"""`python -m swarm_ppo.evaluate eval.controller=NAME [eval.checkpoint=RUN] [experiment=...]`.

Runs one controller over held-out maps (generated from `eval.data_seed`, or the file `eval.maps`),
each map once from a fixed start set per particle count, and prints a table of reached-all rate,
collision-free rate, collisions per episode and steps to deliver, each with a 95% confidence
interval, per particle count; `eval.json` holds these and the return. A checkpoint's training
maps are refused as evaluation maps (their fingerprints are in the checkpoint) unless
`eval.allow_training_maps=true`; `eval.json` records where the maps came from and the training
data's fingerprint. Run directories go to `outputs/<experiment>/eval/<controller>/<time>/`, apart from training runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from swarm_ppo.control.baselines import OracleController
from swarm_ppo.core import process
from swarm_ppo.core.atomic import atomic_write, strict_json
from swarm_ppo.core.cli import hydra_entry
from swarm_ppo.core.config import Config, ConfigError, EnvConfig, validate
from swarm_ppo.core.moves import move_set
from swarm_ppo.core.stats import mean_normal_ci, wilson_interval
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.factory import make_controller
from swarm_ppo.evaluation.timing import machine, time_pathfinding
from swarm_ppo.learn import checkpoint
from swarm_ppo.maps import dataset
from swarm_ppo.maps.starts import draw_start_sets
from swarm_ppo.maps.targets import start_reach


def held_out_maps(config: Config, particle_counts: list[int]) -> dataset.MapSet:
    """`eval.num_maps` maps from `eval.data_seed` with room for the largest swarm evaluated; or the first
    `eval.num_maps` maps of the file `eval.maps` (a data set or real maps) when one is named. `data.path`
    and `data.source` name training maps: given here, they are refused rather than silently ignored."""
    for key, value in (("data.source", config.data.source), ("data.path", config.data.path)):
        if value is not None:
            raise ConfigError(f"{key}={value} names training maps, which evaluation never reads; evaluate on "
                              f"them with eval.maps={value}, or drop {key} for maps generated from eval.data_seed")
    env = dataclasses.replace(config.env, num_particles=max(particle_counts))
    source = config.eval.maps
    if source is None:
        return dataset.generate(config.data, env, seed=config.eval.data_seed, num_maps=config.eval.num_maps,
                                progress=config.logger.progress)
    if Path(source).suffix == ".npz":
        maps = dataset.load(source)
        dataset.check_compatible(maps, config.data, env, f"eval.maps={source}")
    else:
        maps = dataset.mapset_from_source(source, config.data, env, crop=config.data.crop,
                                           clear_corners=config.data.clear_corners)
    return maps.subset(slice(0, config.eval.num_maps))


def _file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (what `sha256sum` prints), or of a directory's map files (each name and
    its bytes, sorted by name)."""
    from swarm_ppo.maps.volumes import SUFFIXES

    if not path.is_dir():
        return hashlib.sha256(path.read_bytes()).hexdigest()
    digest = hashlib.sha256()
    for file in sorted(p for p in path.iterdir() if p.suffix in SUFFIXES):
        digest.update(file.name.encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()


def maps_record(config: Config, maps: dataset.MapSet) -> dict:
    """Where the evaluation maps came from, exactly: the seed, or the file and its content hash."""
    shape = {"num_maps": maps.num_maps, "maps_sha256": dataset.fingerprint(maps)["maps_sha256"],
             "start_seed": config.eval.data_seed}
    if config.eval.maps is None:
        return {"source": "generated", "seed": config.eval.data_seed, **shape}
    path = Path(config.eval.maps).absolute()
    return {"source": "file", "path": str(path), "file_sha256": _file_sha256(path), **shape}


def training_fingerprint(config: Config) -> dict | None:
    """The data fingerprint saved in the evaluated checkpoint (None: no checkpoint, or one from before
    fingerprints)."""
    if config.eval.controller != "checkpoint" or not config.eval.checkpoint:
        return None
    return checkpoint.load(config.eval.checkpoint).get("data_fingerprint")


def check_held_out(config: Config, maps: dataset.MapSet, training: dict | None) -> dict:
    """Refuse evaluation maps that are the checkpoint's training maps, unless eval.allow_training_maps:
    maps generated from the seed its training maps were generated from, or maps that all occur in its
    training data (same obstacle grids). Returns the `held_out` record of eval.json."""
    if training is None:
        return {"checked": False, "maps_in_training": None, "allowed_training_maps": config.eval.allow_training_maps}
    trained_on = training["source"]
    seen = set(training["map_digests"])
    in_training = sum(d in seen for d in dataset.fingerprint(maps)["map_digests"])
    reason = None
    if config.eval.maps is None and trained_on["kind"] == "generated" and trained_on["seed"] == config.eval.data_seed:
        reason = f"eval.data_seed={config.eval.data_seed} is the seed the checkpoint's training maps came from"
    elif in_training == maps.num_maps:
        source = config.eval.maps or f"eval.data_seed={config.eval.data_seed}"
        reason = f"all {maps.num_maps} evaluation maps ({source}) are training maps of the checkpoint"
    if reason and not config.eval.allow_training_maps:
        raise ConfigError(f"{reason}; evaluate on held-out maps (another eval.data_seed, or eval.maps=FILE), or set "
                          "eval.allow_training_maps=true to evaluate on them anyway")
    return {"checked": True, "held_out": reason is None, "maps_in_training": in_training,
            "allowed_training_maps": config.eval.allow_training_maps, **({"reason": reason} if reason else {})}


def held_out_line(record: dict, num_maps: int) -> str | None:
    """One line on how held out the maps were; None when there is nothing to say (no checkpoint)."""
    if not record["checked"]:
        return None
    if not record["held_out"]:
        return f"WARNING: not held-out maps (eval.allow_training_maps=true): {record['reason']}"
    return f"held out: {record['maps_in_training']} of {num_maps} evaluation maps occur in the training data"


def with_start_sets(maps: dataset.MapSet, env: EnvConfig, num_particles: int, seed: int) -> dataset.MapSet:
    """The same maps with one start set of `num_particles` per map (eq. 13) in env.start_box, seeded per count,
    from the cells a target can be reached from (`targets.start_reach`)."""
    starts = draw_start_sets(maps.obstacles, env.start_box, num_particles, seed + num_particles,
                             start_reach(maps.obstacles, env))
    return dataclasses.replace(maps, starts=starts)


def run_episodes(env: SwarmEnv, controller, num_episodes: int, record_dose: bool = False) -> dict[str, np.ndarray]:
    """Step until the first `num_episodes` episodes (one per map, in order) have all finished. With drift on
    (env/perturbations.py) or `record_dose` each episode also records the dose, the fraction of its particles
    delivered at the end, and the perturbation moves made and refused."""
    dose = env.perturbations is not None or record_dose  # the dose and the drift counts are recorded
    fields = ("reached_all", "collisions", "steps", "return", "map_index")
    fields += ("delivered_fraction", "drift_moves", "drift_refused") if dose else ()
    records = {f: np.zeros(num_episodes) for f in fields}
    recorded = np.zeros(num_episodes, dtype=bool)
    returns = torch.zeros(env.num_envs, dtype=torch.float64, device=env.device)
    collisions = torch.zeros_like(returns)
    moved, refused = torch.zeros_like(returns), torch.zeros_like(returns)
    obs = env.reset()
    while not recorded.all():
        episode = env.episode_id.clone()
        maps, steps = env.map_index.clone(), env.steps + 1
        obs, reward, terminated, truncated, info = env.step(controller(env, obs))
        returns += reward.double()
        collisions += info.collisions.double()
        if dose:
            moved += info.drift_moves.double()
            refused += info.drift_refused.double()
        idx = info.done_index
        if len(idx):
            ids = episode[idx].cpu().numpy()
            keep = ids < num_episodes
            values = {"reached_all": terminated[idx], "collisions": collisions[idx], "steps": steps[idx],
                      "return": returns[idx], "map_index": maps[idx]}
            if dose:
                values.update(delivered_fraction=info.final_delivered.double().mean(1), drift_moves=moved[idx],
                              drift_refused=refused[idx])
            for f in fields:
                records[f][ids[keep]] = values[f].double().cpu().numpy()[keep]
            recorded[ids[keep]] = True
            for running in (returns, collisions, moved, refused):
                running[idx] = 0.0
    return records


def summarize_episodes(records: dict[str, np.ndarray]) -> dict:
    """Per-episode records (of `run_episodes`) as rates with Wilson intervals and means with normal intervals."""
    n = len(records["reached_all"])
    reached = records["reached_all"] > 0
    free = records["collisions"] == 0
    summary = {
        "episodes": n,
        "reached_all_rate": {"mean": float(reached.mean()), "ci95": wilson_interval(reached.sum(), n)},
        "collision_free_rate": {"mean": float(free.mean()), "ci95": wilson_interval(free.sum(), n)},
        "collisions_per_episode": mean_normal_ci(records["collisions"]),
        "steps_to_deliver": mean_normal_ci(records["steps"][reached]),
        "return": mean_normal_ci(records["return"]),
    }
    if "delivered_fraction" in records:  # drift on: the dose, and what the perturbations did
        clean = reached & free
        summary["delivered_fraction"] = mean_normal_ci(records["delivered_fraction"])
        summary["clean_delivery_rate"] = {"mean": float(clean.mean()), "ci95": wilson_interval(clean.sum(), n)}
        summary["drift_moves_per_episode"] = mean_normal_ci(records["drift_moves"])
        summary["drift_refused_per_episode"] = mean_normal_ci(records["drift_refused"])
    if "oracle_optimal" in records:  # the share of maps where the oracle's plan is proven optimal
        optimal = records["oracle_optimal"] > 0
        summary["oracle_optimal_rate"] = {"mean": float(optimal.mean()), "ci95": wilson_interval(optimal.sum(), n)}
    return summary


def format_table(rows: list[dict]) -> str:
    def interval(d):
        lo, hi = d["ci95"]
        return f"{d['mean']:.3f} [{lo:.3f}, {hi:.3f}]"

    header = f"{'setting':<28}{'P':>4}  {'reached-all':<24}{'collision-free':<24}{'collisions/ep':<24}{'steps':<24}"
    lines = [header, "-" * len(header)]
    for r in rows:
        s = r["summary"]
        lines.append(f"{r['setting']:<28}{r['num_particles']:>4}  {interval(s['reached_all_rate']):<24}"
                     f"{interval(s['collision_free_rate']):<24}{interval(s['collisions_per_episode']):<24}"
                     f"{interval(s['steps_to_deliver']):<24}")
    return "\n".join(lines)


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def setting_name(config: Config, maps: dataset.MapSet | None = None) -> str:
    """The table's label of the maps: the random generator's settings, or the file(s) of eval.maps and the crop."""
    d = config.data
    size = "x".join(map(str, d.size))
    if config.eval.maps is None and d.generator != "blobs":
        return f"{size} {d.generator}"
    if config.eval.maps is None:
        return f"{size} <= {d.max_obstacles} obst. of <= {d.max_obstacle_size}"
    if Path(config.eval.maps).suffix == ".npz":
        return f"{Path(config.eval.maps).name} ({size})"
    files = [Path(s).name for s in (maps.meta.get("sources", []) if maps is not None else [])]
    listed = ", ".join(files[:3]) + (f" +{len(files) - 3} more" if len(files) > 3 else "")
    crop = f" crop {','.join(map(str, d.crop))}" if d.crop is not None else ""
    return f"{listed or Path(config.eval.maps).name}{crop} -> {size}"


def evaluate(cfg: DictConfig | Config, run_dir: str | Path | None = None) -> dict:
    config = validate(cfg)
    process.apply(config)
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    device = torch.device(config.device)
    counts = list(config.eval.particles) or [config.env.num_particles]
    maps = held_out_maps(config, counts)
    if maps.num_maps < config.eval.num_maps:  # a single file is one map: say so rather than run fewer silently
        print(f"warning: eval.num_maps={config.eval.num_maps} but eval.maps={config.eval.maps} holds "
              f"{maps.num_maps} map(s); evaluating {maps.num_maps}", file=sys.stderr)
    training = training_fingerprint(config)
    held_out = check_held_out(config, maps, training)
    rows = []
    for count in counts:
        # Fresh seeds and controller per count: a row does not depend on which rows ran before it.
        torch.manual_seed(config.seed)
        controller = make_controller(config)
        env_cfg = dataclasses.replace(config.env, num_particles=count, starts="dataset")
        env_maps = with_start_sets(maps, config.env, count, config.eval.data_seed)
        env = SwarmEnv(env_cfg, env_maps, min(config.eval.num_envs, maps.num_maps), device, seed=config.seed)
        records, seconds = timed(run_episodes, env, controller, maps.num_maps, config.eval.record_dose)
        if isinstance(controller, OracleController):  # did each search finish within eval.oracle_budget?
            results = [controller.by_episode[i] for i in range(maps.num_maps)]
            records["oracle_optimal"] = np.array([r.optimal for r in results], dtype=float)
            # a finished search may also prove that no plan exists; then the corner push was played
            records["oracle_planned"] = np.array([r.delivered for r in results], dtype=float)
            records["oracle_expanded"] = np.array([r.expanded for r in results], dtype=float)
        row = {"setting": setting_name(config, maps), "num_particles": count, "summary": summarize_episodes(records),
               "seconds_per_map_batched": seconds / maps.num_maps,
               **({"ms_per_decision_median": 1e3 * float(np.median(controller.decision_seconds))}
                  if getattr(controller, "decision_seconds", None) else {}),
               "episodes": {k: v.tolist() for k, v in records.items()}}
        if config.eval.timing:  # the paper's protocol: one map after the other
            torch.manual_seed(config.seed)
            controller = make_controller(config)
            single = SwarmEnv(env_cfg, env_maps, 1, device, seed=config.seed)
            row["seconds_per_map_one_at_a_time"] = timed(run_episodes, single, controller, maps.num_maps)[1] \
                / maps.num_maps
        rows.append(row)
    result = {"controller": config.eval.controller, "checkpoint": config.eval.checkpoint, "greedy": config.eval.greedy,
              "data_seed": config.eval.data_seed if config.eval.maps is None else None,
              "maps": maps_record(config, maps), "held_out": held_out,
              "training_data": None if training is None else {k: v for k, v in training.items() if k != "map_digests"},
              "data": dataclasses.asdict(config.data), "env": dataclasses.asdict(config.env),
              "eval": dataclasses.asdict(config.eval), "machine": machine(),
              "rows": rows}
    if config.eval.timing:
        result["pathfinding"] = time_pathfinding(maps, move_set(config.env.moves), repeats=3)
    out = Path(config.eval.out)
    out = out if out.is_absolute() else Path(run_dir) / out
    with atomic_write(out) as fh:
        fh.write(strict_json(result, indent=1).encode())  # undefined statistics (no episode reached t) are null
    note = held_out_line(held_out, maps.num_maps)
    print(f"controller={config.eval.controller}" + (f" checkpoint={config.eval.checkpoint}" if config.eval.checkpoint
                                                   else ""))
    if note:
        print(note)
    print(format_table(rows))
    print(f"wrote {out}")
    if config.eval.report:
        report = Path(config.eval.report)
        text = table1_markdown(result) if config.eval.timing else format_table(rows)
        with atomic_write(report) as fh:
            fh.write(((f"**{note}**\n\n" if note and not held_out["held_out"] else "") + text).encode())
        print(f"wrote {report}")
    return result


# The paper's Table 1: seconds per prediction (agent) and per single-particle search (classical).
PAPER_TABLE1 = {10: {"agent": {2: 0.0299, 3: 0.339, 5: 0.0738, 10: 0.1586, 20: 0.2114},
                     "dijkstra": 0.2581, "astar": 0.1915},
                20: {"agent": {2: 0.0598, 3: 0.7380, 5: 0.1416, 10: 0.1675, 20: 0.2124},
                     "dijkstra": 0.9271, "astar": 0.3001}}


def table1_markdown(result: dict) -> str:
    """exp4 in the layout of the paper's Table 1, with success and collision figures per row."""
    size = result["data"]["size"][0]
    paper = PAPER_TABLE1.get(size, {"agent": {}, "dijkstra": math.nan, "astar": math.nan})
    lines = [f"### {'x'.join(map(str, result['data']['size']))}: {result['controller']} "
             f"({result['checkpoint'] or 'no checkpoint'})", "",
             "| Method | Particles | paper (s) | ours, one map at a time (s) | ours, batched over all maps (s) "
             "| reached-all | collision-free | collisions / episode |",
             "|---|---|---|---|---|---|---|---|"]
    for row in result["rows"]:
        s, p = row["summary"], row["num_particles"]
        one = row.get("seconds_per_map_one_at_a_time", math.nan)
        lines.append(f"| Agent | {p} | {paper['agent'].get(p, math.nan):.4f} | {one:.5f} | "
                     f"{row['seconds_per_map_batched']:.6f} | "
                     f"{s['reached_all_rate']['mean']:.2f} | {s['collision_free_rate']['mean']:.2f} | "
                     f"{s['collisions_per_episode']['mean']:.2f} |")
    pf = result.get("pathfinding", {})
    for name, key in (("Dijkstra (ours)", "dijkstra"), ("A* (ours)", "astar")):
        lines.append(f"| {name} | 1 | {paper[key]:.4f} | {pf.get(key + '_ms_per_map', math.nan) / 1e3:.6f} | — "
                     "| 1.00 | path avoids obstacles | 0 |")
    lines.append(f"| scipy csgraph Dijkstra | 1 | — | {pf.get('scipy_dijkstra_ms_per_map', math.nan) / 1e3:.6f} "
                 f"(+ {pf.get('scipy_graph_build_ms_per_map', math.nan) / 1e3:.4f} graph build) | — | 1.00 | — | 0 |")
    m = result["machine"]
    lines += ["", f"Machine: {m['processor']}, {m['cpus']} cores, torch {m['torch']}, {m['torch_threads']} threads, "
              f"{m['date']}. Single-particle searches use the environment's move set ({result['env']['moves']})."]
    return "\n".join(lines) + "\n"


def prepare(config: Config, overrides: list[str], argv: list[str]) -> list[str]:
    """Evaluation runs get their own tree, apart from training runs (outputs/<experiment>/seed<seed>/)."""
    if any(a.startswith("hydra.run.dir=") for a in argv):
        return []
    return ["hydra.run.dir=outputs/${experiment_name}/eval/${eval.controller}/${now:%Y%m%d-%H%M%S-%f}"]


main = hydra_entry(evaluate, prepare)

if __name__ == "__main__":
    main()
