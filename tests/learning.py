"""The learning regression tests' measurements, shared by the tests and `experiments/learning_margins.py`,
which runs them over seeds and perturbed float rounding to set the tests' bounds (docs/reliability.md)."""

import dataclasses
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from swarm_ppo.control.baselines import make_baseline
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.core.cli import CONFIG_DIR
from swarm_ppo.core.config import validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation import evaluate
from swarm_ppo.evaluation.replay import OpenLoopReplay, Recorder
from swarm_ppo.learn import checkpoint
from swarm_ppo.learn.train import train
from swarm_ppo.maps.dataset import training_maps

QUIET = ("logger.progress=false", "logger.tensorboard=false")
NAV1 = ("experiment=nav1", *QUIET)  # the experiment's own 30,000 episodes
NAV1_EVAL_MAPS = 300  # held-out maps per controller: the rates' standard error is <= 0.03
EXP1 = ("experiment=exp1", "ppo.total_episodes=2000", *QUIET)
EXP2 = ("experiment=exp2", "compute=fast", "ppo.total_episodes=2000", *QUIET)
TARGET1_MODEL = Path(__file__).resolve().parents[1] / "experiments" / "models" / "target1.pt"  # 120,000 episodes
TARGET1 = ("experiment=target1", f"eval.checkpoint={TARGET1_MODEL}", "eval.num_maps=60", *QUIET)
# the oracle clone (no PPO; experiments/targets.md), evaluated as shipped: greedy loops broken by eval.avoid_revisits
TARGET5_BLOCK_MODEL = Path(__file__).resolve().parents[1] / "experiments" / "models" / "target5_block.pt"
TARGET5_BLOCK = ("experiment=target5_block", f"eval.checkpoint={TARGET5_BLOCK_MODEL}", "eval.num_maps=60",
                 "eval.avoid_revisits=true", *QUIET)
# nav_mixed under ppo.shield on the free-path field (env.potential_collision_cost=100), seed 1 (60,000 episodes;
# experiments/nav_scale.md), evaluated as trained: the same field, under the one-step shield, 10 particles on
# nav_mixed's held-out mixed 20^3 maps (blobs, buildings, vessels)
NAV_MIXED_MODEL = Path(__file__).resolve().parents[1] / "experiments" / "models" / "nav_mixed.pt"
NAV_MIXED = ("experiment=nav_mixed", f"eval.checkpoint={NAV_MIXED_MODEL}", "eval.num_maps=60", "eval.particles=[10]",
             "eval.shield=true", "env.potential_collision_cost=100", *QUIET)
# the same under the two other decision-time rules: a stack descends the field, no return to a visited state
NAV_MIXED_HYBRID = (*NAV_MIXED, "eval.stack_descend=true", "eval.avoid_revisits=true")
# nav_mixed trained also with the hand-off (ppo.stack_descend), seed 1: experiment=nav_scale, whose eval keys are
# every rule; the same held-out maps and swarm size as NAV_MIXED
NAV_SCALE_MODEL = Path(__file__).resolve().parents[1] / "experiments" / "models" / "nav_scale.pt"
NAV_SCALE = ("experiment=nav_scale", f"eval.checkpoint={NAV_SCALE_MODEL}", "eval.num_maps=60", "eval.particles=[10]",
             *QUIET)
# nav_scale.pt under its rules (the hand-off held, eval.hold_hand_off) on 20^3 vessels at Brownian 0.1, 10 particles
# (issue 44's target for the shipped navigation model: a dose >= 0.95)
NAV_SCALE_DRIFT = ("experiment=nav_scale", f"eval.checkpoint={NAV_SCALE_MODEL}", "data.generator=tunnels",
                   "env.brownian=0.1", "eval.num_maps=60", "eval.particles=[10]", *QUIET)
# the clone of the drift-aware tracker (experiments/flow.md), with no decision-time rule (its experiment's), at
# Brownian 0.1 + flow 0.5 (the combined level), 10 particles, random interior targets
FLOW_TRACK_MODEL = Path(__file__).resolve().parents[1] / "experiments" / "models" / "flow_track.pt"
FLOW_TRACK = ("experiment=flow_vessels_track", f"eval.checkpoint={FLOW_TRACK_MODEL}", "eval.num_maps=60",
              "env.drift_randomise=false", "env.flow_strength=0.5", "env.brownian=0.1", "env.actuation_error=0",
              *QUIET)


def compose_config(*overrides):
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def read_metrics(run_dir):
    return [json.loads(line) for line in (Path(run_dir) / "metrics.jsonl").read_text().splitlines()]


def run_held_out(config, controller, count_maps):
    maps = evaluate.held_out_maps(config, [config.env.num_particles])
    env_cfg = dataclasses.replace(config.env, starts="dataset")
    env_maps = evaluate.with_start_sets(maps, config.env, config.env.num_particles, config.eval.data_seed)
    env = SwarmEnv(env_cfg, env_maps, count_maps, seed=config.seed)
    return evaluate.summarize_episodes(evaluate.run_episodes(env, controller, count_maps))


def nav1_outcome(run_dir, *overrides) -> dict:
    """Trains nav1 for 12,000 episodes, then runs the greedy policy, its own action sequences replayed blind on
    other maps, and `corner` on the same held-out maps: reached-all of the policy, collision-free of all three."""
    overrides = (*NAV1, f"eval.num_maps={NAV1_EVAL_MAPS}", *overrides)
    train(compose_config(*overrides), run_dir)
    config = validate(compose_config(*overrides, f"eval.checkpoint={run_dir}"))
    policy = PolicyController(checkpoint.load_policy(run_dir, dataclasses.asdict(config)), True)
    n = NAV1_EVAL_MAPS
    recorder = Recorder(policy, n, config.env.max_steps, torch.device("cpu"))
    learned = run_held_out(config, recorder, n)
    blind = run_held_out(config, OpenLoopReplay(recorder.actions), n)
    corner = run_held_out(config, make_baseline("corner"), n)
    outcome = {"reached": learned["reached_all_rate"]["mean"]}
    for name, result in (("learned", learned), ("blind", blind), ("corner", corner)):
        outcome[f"free_{name}"] = result["collision_free_rate"]["mean"]
    return outcome


def random_policy_reached_rate(config, episodes=400):
    """Uniform random actions on the same maps: the bar a learned policy must clear."""
    env = SwarmEnv(config.env, training_maps(config), num_envs=100, seed=123)
    env.reset()
    g = torch.Generator().manual_seed(0)
    reached = finished = 0
    while finished < episodes:
        _, _, term, trunc, _ = env.step(torch.randint(0, env.num_actions, (100,), generator=g))
        reached += int(term.sum())
        finished += int((term | trunc).sum())
    return reached / finished


def exp1_outcome(run_dir, *overrides) -> dict:
    """Trains exp1 for 2,000 episodes: reached-all over its last three logged windows, and random's rate."""
    return _reached_outcome(run_dir, *EXP1, *overrides)


def exp2_outcome(run_dir, *overrides) -> dict:
    """The same for exp2 under compute=fast (particle windows)."""
    return _reached_outcome(run_dir, *EXP2, *overrides)


def target1_model_outcome(run_dir, *overrides) -> dict:
    """The shipped target1.pt on 60 held-out maps and their targets (no training): sampled reached-all and
    collision-free, greedy reached-all."""
    return shipped_model_outcome(run_dir, TARGET1, *overrides)


def target5_block_model_outcome(run_dir, *overrides) -> dict:
    """The shipped target5_block.pt under eval.avoid_revisits on 60 held-out maps and their targets (no training)."""
    return shipped_model_outcome(run_dir, TARGET5_BLOCK, *overrides)


def nav_mixed_model_outcome(run_dir, *overrides) -> dict:
    """The shipped nav_mixed.pt under eval.shield on 60 held-out mixed maps, 10 particles (no training)."""
    return shipped_model_outcome(run_dir, NAV_MIXED, *overrides)


def nav_mixed_hybrid_model_outcome(run_dir, *overrides) -> dict:
    """nav_mixed.pt as nav_mixed_model_outcome, also under eval.stack_descend and eval.avoid_revisits."""
    return shipped_model_outcome(run_dir, NAV_MIXED_HYBRID, *overrides)


def nav_scale_model_outcome(run_dir, *overrides) -> dict:
    """The shipped nav_scale.pt under its experiment's rules on NAV_MIXED's maps (no training)."""
    return shipped_model_outcome(run_dir, NAV_SCALE, *overrides)


def nav_scale_drift_model_outcome(run_dir, *overrides) -> dict:
    """The shipped nav_scale.pt under its rules on 60 held-out vessel maps at Brownian 0.1, 10 particles: the dose,
    sampled and greedy (no training)."""
    sampled, greedy = sampled_and_greedy(run_dir, NAV_SCALE_DRIFT, *overrides)
    return {"dose": sampled["delivered_fraction"]["mean"], "dose_greedy": greedy["delivered_fraction"]["mean"]}


def flow_track_model_outcome(run_dir, *overrides) -> dict:
    """The shipped flow_track.pt on 60 held-out vessel maps at Brownian 0.1 + flow 0.5: the dose (delivered
    fraction), sampled and greedy (no training)."""
    sampled, greedy = sampled_and_greedy(run_dir, FLOW_TRACK, *overrides)
    return {"dose": sampled["delivered_fraction"]["mean"], "dose_greedy": greedy["delivered_fraction"]["mean"]}


def shipped_model_outcome(run_dir, setting, *overrides) -> dict:
    """A shipped model evaluated on `setting`'s held-out maps: sampled reached-all and collision-free, greedy
    reached-all."""
    sampled, greedy = sampled_and_greedy(run_dir, setting, *overrides)
    return {"reached": sampled["reached_all_rate"]["mean"], "free_learned": sampled["collision_free_rate"]["mean"],
            "reached_greedy": greedy["reached_all_rate"]["mean"]}


def sampled_and_greedy(run_dir, setting, *overrides) -> tuple[dict, dict]:
    """The first row's summary of `setting` evaluated with sampled actions, then greedy."""
    summaries = []
    for mode in ("sampled", "greedy"):
        config = compose_config(*setting, *overrides, f"eval.greedy={mode == 'greedy'}",
                                f"eval.out={Path(run_dir).absolute()}/{mode}.json")
        summaries.append(evaluate.evaluate(config, run_dir)["rows"][0]["summary"])
    return summaries[0], summaries[1]


def _reached_outcome(run_dir, *overrides) -> dict:
    cfg = compose_config(*overrides)
    train(cfg, run_dir)
    learned = sum(m["reached_all_rate"] for m in read_metrics(run_dir)[-3:]) / 3
    return {"reached": learned, "random": random_policy_reached_rate(validate(cfg))}
