"""`python -m swarm_ppo.replay experiment=nav1 eval.checkpoint=RUN`: does the policy read the map?

Two measurements on held-out maps (the same maps and start sets as `evaluate`), printed and written as JSON:

- open-loop replay: the policy drives each map once, its action sequence is recorded, and the sequence
  recorded on map i is then played blind on map i+1 (past its end the corner push follows, as for the
  other plan-replaying controllers). A policy that ignores the state does as well blind as closed-loop;
  one that reads the map does clearly worse blind.
- action sensitivity: the policy's action distribution at the recorded states, with the obstacles of the
  map it was on against the obstacles of the next map (particle positions unchanged): the mean total
  variation distance between the two distributions, 0 for a policy that ignores the obstacles.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from omegaconf import DictConfig

from swarm_ppo.control.baselines import PlanReplay
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.core import process
from swarm_ppo.core.atomic import atomic_write, strict_json
from swarm_ppo.core.cli import hydra_entry
from swarm_ppo.core.config import Config, ConfigError, validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.evaluate import (
    check_held_out,
    held_out_maps,
    maps_record,
    run_episodes,
    summarize_episodes,
    training_fingerprint,
    with_start_sets,
)
from swarm_ppo.learn import checkpoint


class Recorder:
    """Wraps a controller and keeps every map's action sequence: actions (N, T), -1 where not played."""

    def __init__(self, controller, num_maps: int, max_steps: int, device: torch.device):
        self.controller = controller
        self.actions = torch.full((num_maps, max_steps), -1, dtype=torch.long, device=device)
        self.states: list[tuple[torch.Tensor, torch.Tensor]] = []  # (positions, map_index) of each step

    def __call__(self, env: SwarmEnv, obs: torch.Tensor) -> torch.Tensor:
        action = self.controller(env, obs)
        first = env.episode_id < env.num_maps  # only each map's first episode is recorded
        self.actions[env.map_index[first], env.steps[first]] = action[first]
        self.states.append((env.positions[first].clone(), env.map_index[first].clone()))
        return action


class OpenLoopReplay(PlanReplay):
    """Plays the action sequence recorded on map (m + shift) mod N on map m, without looking at the state."""

    def __init__(self, actions: torch.Tensor, shift: int = 1):
        super().__init__()
        self.actions, self.shift = actions, shift

    def plan(self, env, idx):
        source = self.actions[(env.map_index[idx] + self.shift) % len(self.actions)]  # (D, T)
        return source.clamp(min=0), (source >= 0).sum(1)


def action_sensitivity(model: torch.nn.Module, env: SwarmEnv, states: list) -> float:
    """Mean total variation distance between the policy at the recorded states and at the same positions
    with the next map's obstacles."""
    positions = torch.cat([p for p, _ in states])
    maps = torch.cat([m for _, m in states])
    with torch.no_grad():
        own = torch.softmax(model(env.observe(positions, maps))[0], -1)
        other = torch.softmax(model(env.observe(positions, (maps + 1) % env.num_maps))[0], -1)
    return 0.5 * (own - other).abs().sum(-1).mean().item()


def replay(cfg: DictConfig | Config, run_dir: str | Path | None = None) -> dict:
    config = validate(cfg)
    if config.eval.controller != "checkpoint" or not config.eval.checkpoint:
        raise ConfigError("replay measures a trained policy: give eval.checkpoint=RUN_DIR_OR_FILE")
    if config.env.target != "corner":
        raise ConfigError(f"replay needs env.target=corner (got {config.env.target}): it shows recorded states on "
                          "another map, and a target of one map need not be free on another")
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    process.apply(config)
    device = torch.device(config.device)
    model = checkpoint.load_policy(config.eval.checkpoint, dataclasses.asdict(config), device)
    count = config.env.num_particles
    maps = held_out_maps(config, [count])
    held_out = check_held_out(config, maps, training_fingerprint(config))  # refuses the training maps
    env_cfg = dataclasses.replace(config.env, num_particles=count, starts="dataset")
    env_maps = with_start_sets(maps, config.env, count, config.eval.data_seed)
    result = {"checkpoint": config.eval.checkpoint, "maps": maps_record(config, maps), "held_out": held_out}
    for mode in ("greedy", "sampled"):
        torch.manual_seed(config.seed)
        env = SwarmEnv(env_cfg, env_maps, min(config.eval.num_envs, maps.num_maps), device, seed=config.seed)
        policy = PolicyController(model, greedy=mode == "greedy", shield=config.eval.shield,
                                  avoid_revisits=config.eval.avoid_revisits, stack_descend=config.eval.stack_descend,
                                  hold_hand_off=config.eval.hold_hand_off)
        recorder = Recorder(policy, maps.num_maps, env.max_steps, device)
        closed = summarize_episodes(run_episodes(env, recorder, maps.num_maps))
        env = SwarmEnv(env_cfg, env_maps, min(config.eval.num_envs, maps.num_maps), device, seed=config.seed)
        blind = summarize_episodes(run_episodes(env, OpenLoopReplay(recorder.actions), maps.num_maps))
        result[mode] = {"closed_loop": closed, "open_loop_replay": blind,
                        "action_tv_other_obstacles": action_sensitivity(model, env, recorder.states)}
    out = Path(config.eval.out)
    out = out if out.is_absolute() else Path(run_dir) / out
    with atomic_write(out) as fh:
        fh.write(strict_json(result, indent=1).encode())
    for mode in ("greedy", "sampled"):
        closed, blind = (result[mode][k] for k in ("closed_loop", "open_loop_replay"))
        print(f"{mode:8s} collision-free closed-loop {closed['collision_free_rate']['mean']:.3f} "
              f"open-loop replay {blind['collision_free_rate']['mean']:.3f}; reached-all "
              f"{closed['reached_all_rate']['mean']:.3f} / {blind['reached_all_rate']['mean']:.3f}; "
              f"action TV under other obstacles {result[mode]['action_tv_other_obstacles']:.3f}")
    print(f"wrote {out}")
    return result


main = hydra_entry(replay)

if __name__ == "__main__":
    main()
