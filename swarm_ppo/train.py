"""`python -m swarm_ppo.train experiment=exp2 [key=value ...]`: PPO on the batched swarm environment.

The loop follows PPO: collect a rollout of `rollout_steps` x `num_envs` -> GAE -> `epochs` passes of
shuffled minibatches through the clipped loss of eq. 7. Training stops after `ppo.total_episodes`
finished episodes. The run directory holds the resolved config, `metrics.jsonl` (one line per
`logger.log_every_episodes` episodes; no wall-clock values, so two runs with one seed are
byte-identical on CPU), `tensorboard/` and `checkpoints/` (written atomically; `resume=PATH`
continues a run exactly).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from swarm_ppo import checkpoint, dataset
from swarm_ppo.cli import hydra_entry
from swarm_ppo.config import Config, TrainingError, validate
from swarm_ppo.env import SwarmEnv
from swarm_ppo.model import ActorCritic
from swarm_ppo.ppo import ReturnNormalizer, gae, normalize_advantages, ppo_loss
from swarm_ppo.sections import Sections

log = logging.getLogger(__name__)
EPISODE_FIELDS = ("reward", "reached_all", "collisions", "length")


def default_threads() -> int:
    """All cores for a single run; under a Hydra launcher, the cores given to each job: submitit's
    `cpus_per_task`, or an equal share per job for joblib, so parallel jobs do not oversubscribe."""
    cores = os.cpu_count() or 1
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = HydraConfig.get().launcher
    except ValueError:  # not running under Hydra
        return cores
    if launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    n_jobs = launcher.get("n_jobs") or 1
    n_jobs = cores if n_jobs < 0 else n_jobs  # joblib's -1 means one job per core
    return max(1, cores // n_jobs)


def load_maps(config: Config) -> dataset.MapSet:
    """The training maps: the data set file `data.path`, real volumes from `data.source`, or random maps
    generated from `data.seed`."""
    if config.data.source:
        from swarm_ppo import realmaps

        return realmaps.mapset_from_source(config.data.source, config.data, config.env, crop=config.data.crop,
                                           clear_corners=config.data.clear_corners)
    if config.data.path:
        maps = dataset.load(config.data.path)
        dataset.check_compatible(maps, config.data, config.env, config.data.path)
        return maps
    return dataset.generate(config.data, config.env)


@dataclass
class Rollout:
    """Preallocated rollout storage, (T, B, ...) with T = rollout_steps, B = num_envs.

    The observations are held rendered (`obs`, ppo.rollout_storage=obs) or as the state they were
    rendered from (`positions`, `map_index`, ppo.rollout_storage=state), which `observations` renders
    again per minibatch: 24*P + 8 bytes per step (80 for 3 particles) instead of C*n*m*l (8,000 on 20^3)."""

    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor  # normalised if ppo.normalize_rewards
    terminated: torch.Tensor
    truncated: torch.Tensor
    final_values: torch.Tensor  # V(final observation) where truncated, else 0
    obs: torch.Tensor | None  # (T, B, C, X, Y, Z) uint8
    positions: torch.Tensor | None  # (T, B, P, 3) int64
    map_index: torch.Tensor | None  # (T, B) int64

    @classmethod
    def allocate(cls, steps: int, env: SwarmEnv, storage: str) -> Rollout:
        b, dev = env.num_envs, env.device
        zeros = lambda *shape, dtype=torch.float32: torch.zeros(steps, *shape, dtype=dtype, device=dev)  # noqa: E731
        per_step = (zeros(b, dtype=torch.long), zeros(b), zeros(b), zeros(b), zeros(b, dtype=torch.bool),
                    zeros(b, dtype=torch.bool), zeros(b))
        if storage == "obs":
            return cls(*per_step, zeros(b, *env.obs_shape, dtype=torch.uint8), None, None)
        return cls(*per_step, None, zeros(b, env.num_particles, 3, dtype=torch.long), zeros(b, dtype=torch.long))

    def store_observation(self, t: int, obs: torch.Tensor, env: SwarmEnv) -> None:
        """Record step t's observation `obs`, which the env rendered from its current state."""
        if self.obs is not None:
            self.obs[t] = obs
        else:
            self.positions[t], self.map_index[t] = env.positions, env.map_index

    def observations(self, index: torch.Tensor, env: SwarmEnv) -> torch.Tensor:
        """(M, C, X, Y, Z) observations of the samples `index` (M,) of the flattened (T*B) rollout."""
        if self.obs is not None:
            return self.obs.flatten(0, 1)[index]
        return env.observe(self.positions.flatten(0, 1)[index], self.map_index.flatten(0, 1)[index])


class Trainer:
    def __init__(self, config: Config, run_dir: Path):
        self.config = config
        self.run_dir = run_dir
        self.device = torch.device(config.device)
        torch.set_num_threads(config.torch_threads or default_threads())
        log.info("torch threads: %d", torch.get_num_threads())
        torch.manual_seed(config.seed)
        p = config.ppo
        self.maps = load_maps(config)
        self.env = SwarmEnv(config.env, self.maps, p.num_envs, self.device, seed=config.seed)
        self.model = ActorCritic(config.model, self.env.obs_channels, self.maps.size, self.env.num_actions)
        self.model.to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=p.learning_rate, eps=1e-5)
        self.normalizer = ReturnNormalizer(p.num_envs, p.gamma, self.device)
        self.rollout = Rollout.allocate(p.rollout_steps, self.env, p.rollout_storage)
        self.sections = Sections(device=self.device)  # enabled by `bench train` (the time split)
        self.obs = self.env.reset()
        b = p.num_envs
        self.episode_acc = torch.zeros(b, 3, dtype=torch.float64, device=self.device)  # reward, collisions, length
        self.pending = torch.zeros(0, len(EPISODE_FIELDS), dtype=torch.float64)  # finished, not yet logged
        self.iteration = self.episodes = self.env_steps = self.metrics_lines = 0
        self.last_losses: dict[str, float] = {}

    # ------------------------------------------------------------------ state for exact resume
    def state_dict(self) -> dict:
        env = self.env
        return {
            "config": dataclasses.asdict(self.config),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state(self.device) if self.device.type == "cuda" else torch.zeros(0),
            "env_rng": env.generator.get_state(),
            "env": {"positions": env.positions, "delivered": env.delivered, "map_index": env.map_index,
                    "steps": env.steps, "next_map": env.next_map, "episode_id": env.episode_id,
                    "episodes_started": env.episodes_started, "obs": self.obs},
            "episode_acc": self.episode_acc,
            "pending": self.pending,
            "counters": {"iteration": self.iteration, "episodes": self.episodes, "env_steps": self.env_steps,
                         "metrics_lines": self.metrics_lines},
        }

    def load_state_dict(self, state: dict) -> None:
        env = self.env
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.normalizer.load_state_dict(state["normalizer"])
        torch.set_rng_state(state["torch_rng"])
        if self.device.type == "cuda":  # action sampling and minibatch order draw from the device's generator
            torch.cuda.set_rng_state(state["cuda_rng"], self.device)
        env.generator.set_state(state["env_rng"])
        e = state["env"]
        env.positions, env.delivered = e["positions"].to(self.device), e["delivered"].to(self.device)
        env.map_index, env.steps = e["map_index"].to(self.device), e["steps"].to(self.device)
        env.next_map, env.episodes_started = int(e["next_map"]), int(e["episodes_started"])
        env.episode_id = e["episode_id"].to(self.device)
        self.obs = e["obs"].to(self.device)
        self.episode_acc = state["episode_acc"].to(self.device)
        self.pending = state["pending"]
        c = state["counters"]
        self.iteration, self.episodes, self.env_steps = c["iteration"], c["episodes"], c["env_steps"]
        self.metrics_lines = c["metrics_lines"]

    # ------------------------------------------------------------------ rollout
    @torch.no_grad()
    def collect(self) -> torch.Tensor:
        """Fill the rollout; returns finished episodes (E, 4): reward, reached_all, collisions, length."""
        ro, env, p, section = self.rollout, self.env, self.config.ppo, self.sections
        finished = []
        for t in range(p.rollout_steps):
            ro.store_observation(t, self.obs, env)
            with section("forward"):
                action, log_prob, value = self.model.act(self.obs)
            with section("env_step"):
                self.obs, reward, terminated, truncated, info = env.step(action)
            ro.actions[t], ro.log_probs[t], ro.values[t] = action, log_prob, value
            ro.terminated[t], ro.truncated[t] = terminated, truncated
            ro.rewards[t] = self.normalizer(reward, terminated | truncated) if p.normalize_rewards else reward
            ro.final_values[t] = 0.0
            self.episode_acc += torch.stack([reward.double(), info.collisions.double(),
                                             torch.ones_like(reward, dtype=torch.float64)], 1)
            idx = info.done_index
            if len(idx):
                cut = truncated[idx]
                if cut.any():  # the time limit ended these: bootstrap from their last observation
                    with section("forward"):
                        ro.final_values[t, idx[cut]] = self.model.value(info.final_obs[cut])
                acc = self.episode_acc[idx]
                finished.append(torch.stack([acc[:, 0], terminated[idx].double(), acc[:, 1], acc[:, 2]], 1))
                self.episode_acc[idx] = 0.0
        self.env_steps += p.rollout_steps * p.num_envs
        return torch.cat(finished).cpu() if finished else torch.zeros(0, len(EPISODE_FIELDS), dtype=torch.float64)

    # ------------------------------------------------------------------ PPO update (eq. 5-7)
    def update(self) -> dict[str, float]:
        ro, p, section = self.rollout, self.config.ppo, self.sections
        with section("gae"), torch.no_grad():
            last_values = self.model.value(self.obs)
            advantages = gae(ro.rewards, ro.values, ro.terminated, ro.truncated, ro.final_values, last_values,
                             p.gamma, p.gae_lambda)
            returns = advantages + ro.values
        b_actions, b_log_probs = ro.actions.flatten(), ro.log_probs.flatten()
        b_values, b_adv, b_returns = ro.values.flatten(), advantages.flatten(), returns.flatten()
        batch = b_actions.numel()
        minibatch = batch // p.minibatches
        micro = p.microbatch_size or minibatch
        sums: dict[str, torch.Tensor] = {}  # on the device: read back once per update, not per minibatch
        for epoch in range(p.epochs):
            order = torch.randperm(batch, device=self.device)
            for start in range(0, batch, minibatch):
                mb = order[start:start + minibatch]
                adv = normalize_advantages(b_adv[mb]) if p.normalize_advantages else b_adv[mb]
                self.optimizer.zero_grad(set_to_none=True)
                terms = {}  # the minibatch's loss terms: microbatch means weighted by their share
                for part, part_adv in zip(mb.split(micro), adv.split(micro), strict=True):
                    share = len(part) / len(mb)
                    with section("observations"):
                        obs = ro.observations(part, self.env)
                    with section("forward_loss"):
                        logits, values = self.model(obs)
                        part_terms = ppo_loss(logits, values, b_actions[part], b_log_probs[part], b_values[part],
                                              part_adv, b_returns[part], p)
                    with section("backward"):
                        (share * part_terms.total).backward()  # gradients of the parts add up in .grad
                    for f in dataclasses.fields(part_terms):
                        terms[f.name] = terms.get(f.name, 0.0) + share * getattr(part_terms, f.name).detach()
                with section("optimizer"):
                    grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), p.max_grad_norm)
                    # The one read-back per minibatch: a non-finite step must stop before it reaches the weights.
                    checked = torch.stack([terms["total"].float(), grad_norm.float()])
                    if not torch.isfinite(checked).all():
                        name, value = next((n, v) for n, v in zip(("loss", "grad_norm"), checked.tolist(), strict=True)
                                           if not math.isfinite(v))
                        raise TrainingError(f"non-finite {name} at iteration {self.iteration + 1}, epoch {epoch + 1}: "
                                            f"{value}; stopped before the optimiser step, last checkpoint kept")
                    self.optimizer.step()
                for name, value in terms.items():
                    sums[name] = sums.get(name, 0.0) + value.double()
        with section("readback"):
            updates = p.epochs * p.minibatches
            stats = {f"loss_{k}" if k in ("policy", "value", "entropy", "total") else k: v.item() / updates
                     for k, v in sums.items()}
            var_returns = b_returns.var()
            stats["explained_variance"] = float("nan") if var_returns == 0 else \
                (1 - (b_returns - b_values).var() / var_returns).item()
            stats["learning_rate"] = self.optimizer.param_groups[0]["lr"]
        return stats

    # ------------------------------------------------------------------ logging and checkpoints
    def log_blocks(self, writer, metrics_file) -> list[dict]:
        """Write one metrics line per full block of `log_every_episodes` finished episodes."""
        n = self.config.logger.log_every_episodes
        records = []
        while len(self.pending) >= n:
            block, self.pending = self.pending[:n], self.pending[n:]
            self.metrics_lines += 1
            rec = {"block": self.metrics_lines, "episodes": self.metrics_lines * n, "iteration": self.iteration,
                   "env_steps": self.env_steps,
                   "reward_mean": block[:, 0].mean().item(),
                   "reached_all_rate": block[:, 1].mean().item(),
                   "collision_free_rate": (block[:, 2] == 0).double().mean().item(),
                   "collisions": block[:, 2].sum().item(),
                   "episode_length": block[:, 3].mean().item(),
                   **self.last_losses}
            metrics_file.write(json.dumps(rec) + "\n")
            records.append(rec)
            if writer is not None:
                step = rec["episodes"]
                writer.add_scalar("charts/reward_mean_100", rec["reward_mean"], step)
                writer.add_scalar("charts/reached_all_per_100", block[:, 1].sum().item(), step)
                writer.add_scalar("charts/collisions_per_100", rec["collisions"], step)
                writer.add_scalar("charts/collision_free_per_100", (block[:, 2] == 0).sum().item(), step)
                for k, v in self.last_losses.items():
                    writer.add_scalar(f"losses/{k}", v, step)
        metrics_file.flush()
        return records

    def save_checkpoint(self) -> None:
        folder = self.run_dir / "checkpoints"
        try:
            checkpoint.save(self.state_dict(), folder / f"iter{self.iteration:06d}.pt", folder / checkpoint.LATEST)
        except OSError as exc:  # full disk, unwritable directory: atomic writes left the old files whole
            raise TrainingError(f"could not write a checkpoint to {folder} at iteration {self.iteration} "
                                f"({exc.strerror or exc}); the previous checkpoint is kept") from None

    # ------------------------------------------------------------------ the loop
    def iterate(self, writer, metrics_file) -> tuple[list[dict], float]:
        """One PPO iteration: rollout, update, checks, metrics lines and the periodic checkpoint.
        Returns the metrics records written and the iteration's env-steps/s."""
        p, section = self.config.ppo, self.sections
        t0 = time.perf_counter()
        with section("rollout"):
            finished = self.collect()
        with section("update"):
            self.last_losses = self.update()
        self.iteration += 1
        with section("checks"):
            bad = [name for name, w in self.model.named_parameters() if not torch.isfinite(w).all()]
        if bad:  # caught before any checkpoint or rollout can use them
            raise TrainingError(f"non-finite parameters {', '.join(bad)} after iteration {self.iteration}; "
                                "stopped, the last checkpoint is kept")
        self.episodes += len(finished)
        self.pending = torch.cat([self.pending, finished])
        sps = p.rollout_steps * p.num_envs / (time.perf_counter() - t0)
        with section("logging"):
            records = self.log_blocks(writer, metrics_file)
            if writer is not None:  # one step axis, episodes, so a resume's purge_step applies to every tag
                writer.add_scalar("charts/env_steps_per_s", sps, self.episodes)
        if self.iteration % self.config.logger.checkpoint_every_iterations == 0:
            with section("checkpoint"):
                self.save_checkpoint()
        return records, sps

    def run(self) -> dict:
        cfg, p = self.config, self.config.ppo
        metrics_path = self.run_dir / "metrics.jsonl"
        _truncate_lines(metrics_path, self.metrics_lines)  # a resumed run rewrites what came after its checkpoint
        writer = None
        if cfg.logger.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=self.metrics_lines
                                   * cfg.logger.log_every_episodes or None)
            writer.add_text("config", "```\n" + OmegaConf.to_yaml(OmegaConf.structured(cfg)) + "\n```")
        bar = tqdm(total=p.total_episodes, initial=min(self.episodes, p.total_episodes), unit="ep",
                   disable=not cfg.logger.progress, dynamic_ncols=True)
        last: dict = {}
        with open(metrics_path, "a") as metrics_file:
            while self.episodes < p.total_episodes:
                records, sps = self.iterate(writer, metrics_file)
                last = records[-1] if records else last
                bar.update(min(self.episodes, p.total_episodes) - bar.n)
                bar.set_postfix(sps=f"{sps:,.0f}", reached=f"{last.get('reached_all_rate', 0):.2f}",
                                coll_free=f"{last.get('collision_free_rate', 0):.2f}")
        self.save_checkpoint()
        bar.close()
        if writer is not None:
            # HParams plugin: every scalar config value against the final block, so runs compare in one table
            hparams = {k: v for k, v in _flatten(dataclasses.asdict(cfg)).items() if isinstance(v, int | float | str)}
            final = {f"final/{k}": last[k] for k in ("reached_all_rate", "collision_free_rate", "reward_mean")
                     if k in last}
            writer.add_hparams(hparams, final, run_name="hparams")
            writer.close()
        return {"run_dir": str(self.run_dir), "iterations": self.iteration, "episodes": self.episodes,
                "env_steps": self.env_steps, "last": last}


def _flatten(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _truncate_lines(path: Path, keep: int) -> None:
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    if len(lines) != keep:
        path.write_text("".join(lines[:keep]))


def train(cfg: DictConfig | Config, run_dir: str | Path | None = None) -> dict:
    """Train with a composed config. `run_dir` defaults to Hydra's output directory; a resumed run
    continues in the directory of its checkpoint."""
    config = validate(cfg)
    state = None
    if config.resume:
        ckpt_path = checkpoint.resolve(config.resume)
        state = checkpoint.load(ckpt_path)
        checkpoint.check_resumable(state, dataclasses.asdict(config), ckpt_path)
        if ckpt_path.parent.name != "checkpoints":
            raise checkpoint.CheckpointError(f"checkpoint {ckpt_path}: resume continues the run it belongs to, but "
                                             "it is not in a run's checkpoints/ folder; give the run directory")
        run_dir = ckpt_path.parent.parent
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        if state is None:
            (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(config)))
    except OSError as exc:
        raise TrainingError(f"output directory {run_dir} is not writable ({exc.strerror or exc})") from None
    for stale in (run_dir / "checkpoints").glob(".*.tmp"):  # left by a write that was killed mid-way
        stale.unlink()
    trainer = Trainer(config, run_dir)
    if state is not None:
        trainer.load_state_dict(state)
    return trainer.run()


main = hydra_entry(train)

if __name__ == "__main__":
    main()

