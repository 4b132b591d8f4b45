"""`python -m swarm_ppo.bench vs-sb3`: trained env-steps/s of our PPO trainer versus Stable-Baselines3 PPO,
measured side by side in one process.

Both sides train on the same composed config (`experiment=<exp>`, 256 maps, fp32, CPU, `--threads` torch
threads) and the same maps, with the same network and the same rollout / epoch / minibatch settings:

- ours: `Trainer.collect()` + `Trainer.update()` on the batched `SwarmEnv`. `--overrides` go into both
  sides' config; our computation levers (`compute.*`, e.g. `compute=fast`: bf16, microbatches, state
  storage) have no SB3 counterpart, so they change our side only;
- SB3: what a user would otherwise write, `stable_baselines3.PPO` on `num_envs` copies of the `SwarmNav-v0`
  single env in a `DummyVecEnv` (`make_vec_env`), with our Conv3d feature layers (`ActorCritic.features`)
  as its features extractor and one ReLU hidden layer of `head_dim` units in each head.

One iteration is one rollout of `num_envs * rollout_steps` env-steps plus its PPO update. The two sides
alternate, one iteration each (ours first), so that load from other processes on a shared machine falls on
both alike. SB3 runs one `learn()` call per iteration; a callback times that iteration from the start of its
rollout to the end of its `train()`, so the time between `learn()` calls is not counted against SB3. The
first iteration of each side is a warm-up; the rate is `num_envs * rollout_steps` / the median of the
`--iterations` timed ones.
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import torch

from swarm_ppo.core.cli import compose_config
from swarm_ppo.core.config import ModelConfig
from swarm_ppo.evaluation.timing import machine
from swarm_ppo.learn.model import ActorCritic
from swarm_ppo.learn.train import Trainer

NOTES = [
    "Our env is one batched SwarmEnv stepped once per rollout step; SB3 steps num_envs single SwarmNav-v0 envs "
    "(each a SwarmEnv with B=1, behind Monitor) in a Python loop in DummyVecEnv: that is the point of the "
    "comparison.",
    "The same PPO settings: rollout, epochs, minibatch size, learning rate, gamma, GAE lambda, clip range, "
    "entropy and value coefficients, grad-norm clip, Adam eps 1e-5; per-minibatch advantage normalisation as "
    "ppo.normalize_advantages says (on by default) and no value clipping on both sides; truncated episodes "
    "bootstrapped from V(final observation) on both sides.",
    "Rewards: ours scales them by a running std of the discounted return (ppo.normalize_rewards); SB3 gets "
    "the same through VecNormalize(norm_obs=False, norm_reward=True, clip_reward=inf).",
    "Value loss: ours is 0.5 * MSE, SB3's is MSE, both weighted by the same vf_coef; this changes gradients, "
    "not the work per update.",
    "SB3 computes GAE at the end of its rollout (counted in sb3_rollout_s), ours at the start of update; SB3's "
    "train share also holds its per-iteration logger dump.",
    "SB3 stores the uint8 observations as uint8 and casts them to float before the extractor "
    "(normalize_images=False), as our model does.",
    "The SB3 envs all walk the map list from map 0 in the same order (each a SwarmEnv of its own) with "
    "different start sets (reset seeds seed+i); ours spreads its envs over maps 0..num_envs-1. This changes "
    "which maps are seen, not the cost of a step.",
]


def add_arguments(parser) -> None:
    parser.add_argument("--experiments", nargs="+", default=["exp1"])
    parser.add_argument("--iterations", type=int, default=3, help="timed PPO iterations per side")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(),
                        help="torch threads, the same for both sides")
    parser.add_argument("--overrides", nargs="*", default=[],
                        help="extra Hydra overrides for both sides, e.g. ppo.num_envs=256")


def bench(args) -> dict:
    torch.set_num_threads(args.threads)
    return {"benchmark": "vs-sb3", "machine": machine(),
            "order": "interleaved: one iteration ours, then one iteration SB3, repeated; the first of each is a "
                     "warm-up",
            "notes": NOTES,
            "results": [_compare(experiment, args) for experiment in args.experiments]}


def _compose(experiment: str, args):
    # torch_threads: the Trainer sets the thread count from the config, so it must be ours too
    return compose_config([f"experiment={experiment}", "device=cpu", "data.num_maps=256", "logger.progress=false",
                           f"torch_threads={args.threads}", *getattr(args, "overrides", [])])


def _compare(experiment: str, args) -> dict:
    import stable_baselines3  # a dev dependency: imported here so that the module imports without it

    config = _compose(experiment, args)
    p = config.ppo
    steps = p.num_envs * p.rollout_steps
    ours_collect, ours_update = [], []
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(config, Path(tmp))
        sb3, timer = _sb3_ppo(config, trainer.maps)
        for i in range(args.iterations + 1):
            t0 = time.perf_counter()
            trainer.collect()
            t1 = time.perf_counter()
            trainer.update()
            t2 = time.perf_counter()
            if i:  # the first iteration is a warm-up
                ours_collect.append(t1 - t0)
                ours_update.append(t2 - t1)
            # one rollout + train per call; reset_num_timesteps=False continues the episodes of the last call
            sb3.learn(total_timesteps=steps, callback=timer, reset_num_timesteps=False)
    med = statistics.median
    sb3_rollout = [end - start for start, end in zip(timer.rollout_starts, timer.rollout_ends, strict=True)][1:]
    sb3_train = [end - start for start, end in zip(timer.rollout_ends, timer.train_ends, strict=True)][1:]
    ours_s = med([c + u for c, u in zip(ours_collect, ours_update, strict=True)])
    sb3_s = med([r + t for r, t in zip(sb3_rollout, sb3_train, strict=True)])
    ours_params = sum(w.numel() for w in trainer.model.parameters())
    sb3_params = sum(w.numel() for w in sb3.policy.parameters())
    value_heads = ("ours ends its value head in a Tanh (no parameters), SB3's is linear"
                   if config.model.value_head == "tanh" else "both value heads are linear")
    return {
        "experiment": experiment, "overrides": list(getattr(args, "overrides", [])),
        "num_envs": p.num_envs, "rollout_steps": p.rollout_steps, "epochs": p.epochs,
        "minibatches": p.minibatches, "minibatch_size": steps // p.minibatches, "iterations_timed": args.iterations,
        "torch_threads": torch.get_num_threads(),
        "ours_env_steps_per_s": round(steps / ours_s), "sb3_env_steps_per_s": round(steps / sb3_s),
        "ratio": round(sb3_s / ours_s, 3),  # ours / sb3 in env-steps/s
        "ours_rollout_s_per_iteration": round(med(ours_collect), 4),
        "ours_update_s_per_iteration": round(med(ours_update), 4),
        "sb3_rollout_s_per_iteration": round(med(sb3_rollout), 4),
        "sb3_train_s_per_iteration": round(med(sb3_train), 4),
        # every train() call makes n_epochs passes (no target_kl), so this counts SB3's finished updates
        "sb3_cycles_run": sb3._n_updates // sb3.n_epochs, "sb3_rollouts_run": len(timer.rollout_starts),
        "sb3_version": stable_baselines3.__version__,
        "ours_parameters": ours_params, "sb3_parameters": sb3_params,
        "network_note": f"same layers on both sides: our Conv3d features ({config.model.feature_dim} features), "
                        f"then per head Linear({config.model.head_dim}) + ReLU + Linear; {value_heads}"
                        + ("" if ours_params == sb3_params else f"; parameter counts differ by "
                           f"{ours_params - sb3_params}"),
    }


def _sb3_ppo(config, maps):
    """SB3 PPO with our network and PPO settings on num_envs SwarmNav-v0 single envs, and its timing callback."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from swarm_ppo.gym import SwarmNavEnv

    class SwarmFeatures(BaseFeaturesExtractor):
        """A fresh `ActorCritic(...).features`: our Conv3d layers, for the observation space's maps."""

        def __init__(self, observation_space, model: ModelConfig, num_actions: int):
            super().__init__(observation_space, model.feature_dim)
            channels, *size = observation_space.shape
            # our computation levers (compute.*) stay on our side: SB3 gets the plain contiguous fp32 layers
            self.net = ActorCritic(model, channels, tuple(size), num_actions).features

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return self.net(obs.float())

    class CycleTimer(BaseCallback):
        """perf_counter at each rollout's start and end and at the end of the train() that follows it."""

        def __init__(self):
            super().__init__()
            self.rollout_starts: list[float] = []
            self.rollout_ends: list[float] = []
            self.train_ends: list[float] = []

        def _on_rollout_start(self) -> None:
            self.rollout_starts.append(time.perf_counter())

        def _on_rollout_end(self) -> None:
            self.rollout_ends.append(time.perf_counter())

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:  # learn() returns right after one rollout's train()
            self.train_ends.append(time.perf_counter())

    p = config.ppo
    steps = p.num_envs * p.rollout_steps
    env_kwargs = {"maps": maps, "size": list(config.data.size), **dataclasses.asdict(config.env)}
    venv = make_vec_env(lambda: SwarmNavEnv(**env_kwargs), n_envs=p.num_envs, seed=config.seed,
                        vec_env_cls=DummyVecEnv)
    if p.normalize_rewards:  # our ReturnNormalizer's counterpart; ours does not clip rewards
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, clip_reward=float("inf"), gamma=p.gamma)
    policy_kwargs = {"features_extractor_class": SwarmFeatures,
                     "features_extractor_kwargs": {"model": config.model, "num_actions": venv.action_space.n},
                     "net_arch": {"pi": [config.model.head_dim], "vf": [config.model.head_dim]},
                     "activation_fn": torch.nn.ReLU, "normalize_images": False}
    model = PPO(ActorCriticPolicy, venv, n_steps=p.rollout_steps, batch_size=steps // p.minibatches,
                n_epochs=p.epochs, learning_rate=p.learning_rate, gamma=p.gamma, gae_lambda=p.gae_lambda,
                clip_range=p.clip_eps, clip_range_vf=None,
                vf_coef=p.value_coef, ent_coef=p.entropy_coef, max_grad_norm=p.max_grad_norm,
                normalize_advantage=p.normalize_advantages, policy_kwargs=policy_kwargs, device="cpu",
                seed=config.seed, verbose=0)
    # SB3's default logger with verbose=0 writes nothing but makes a /tmp/SB3-<date> folder on every learn(); a
    # logger without outputs records the same values and leaves nothing behind.
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model, CycleTimer()
