"""`python -m swarm_ppo.train experiment=exp2 [key=value ...]`: PPO on the batched swarm environment.

The loop follows PPO: collect a rollout of `rollout_steps` x `num_envs` -> GAE -> `epochs` passes of
shuffled minibatches through the clipped loss of eq. 7. Training stops after `ppo.total_episodes`
finished episodes. The run directory holds the resolved config, `metrics.jsonl` (one line per
`logger.log_every_episodes` episodes; no wall-clock values, so two runs with one seed are
byte-identical on CPU), `tensorboard/` and `checkpoints/` (written atomically; `resume=RUN_DIR`
alone continues a run exactly from its saved config). One process at a time writes a run directory
(an OS file lock); SIGINT and SIGTERM stop after the current update with a checkpoint; the end of
training prints where the run is, how it did and how to evaluate it (docs/reliability.md).

Longer than the other modules because one run's rollout, update, logs and exact resume share their state;
they read in that order (`Rollout`, `Trainer.collect`, `Trainer.update`, `Trainer.log_blocks`, `train`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import shlex
import signal
import threading
import time
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from swarm_ppo.control.rules import stack_descent
from swarm_ppo.control.shield import mask_unsafe, safe_actions
from swarm_ppo.core import process
from swarm_ppo.core.atomic import LockedError, atomic_write, exclusive_lock, strict_json
from swarm_ppo.core.cli import CONFIG_DIR, Stopped, compose_config, given_keys, hydra_entry, hydra_value, unwritable
from swarm_ppo.core.config import Config, ConfigError, TrainingError, dotted_leaves, validate
from swarm_ppo.core.sections import Sections
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.learn import checkpoint, model, precision
from swarm_ppo.learn.ppo import ReturnNormalizer, gae, normalize_advantages, ppo_loss
from swarm_ppo.maps import dataset

log = logging.getLogger(__name__)
EPISODE_FIELDS = ("reward", "reached_all", "collisions", "length")
SUMMARY_EPISODES = 1000  # the final rates of the end-of-training summary are over this many last episodes
# Keys evaluation does not need to match: how the training set was made or stored (how the network computes,
# compute.*, is not a data, env or model key, so evaluation picks it afresh anyway).
EVALUATION_IGNORES = ("data.num_maps", "data.out", "data.overwrite", "data.path", "data.source", "data.crop",
                      "data.clear_corners")


@dataclass
class Rollout:
    """Preallocated rollout storage, (T, B, ...) with T = rollout_steps, B = num_envs.

    The observations are held rendered (`obs`, compute.rollout_storage=obs) or as the state they were
    rendered from (`positions`, `map_index`, compute.rollout_storage=state), which `observations` renders
    again per minibatch: 24*P + 8 bytes per step (80 for 3 particles) instead of C*n*m*l (8,000 on 20^3)."""

    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor  # normalised if ppo.normalize_rewards
    terminated: torch.Tensor
    truncated: torch.Tensor
    final_values: torch.Tensor  # V(final observation) where truncated, else 0
    obs: torch.Tensor | None  # (T, B, *obs_shape): (T, B, C, X, Y, Z) uint8 grids, or float ego views
    positions: torch.Tensor | None  # (T, B, P, 3) int64
    map_index: torch.Tensor | None  # (T, B) int64
    safe: torch.Tensor | None  # (T, B, A) bool: the actions allowed, where ppo.shield or ppo.stack_descend

    @classmethod
    def allocate(cls, steps: int, env: SwarmEnv, storage: str, keep_safe: bool = False) -> Rollout:
        b, dev = env.num_envs, env.device
        zeros = lambda *shape, dtype=torch.float32: torch.zeros(steps, *shape, dtype=dtype, device=dev)  # noqa: E731
        per_step = (zeros(b, dtype=torch.long), zeros(b), zeros(b), zeros(b), zeros(b, dtype=torch.bool),
                    zeros(b, dtype=torch.bool), zeros(b))
        safe = zeros(b, env.num_actions, dtype=torch.bool) if keep_safe else None
        if storage == "obs":
            return cls(*per_step, zeros(b, *env.obs_shape, dtype=env.obs_dtype), None, None, safe)
        return cls(*per_step, None, zeros(b, env.num_particles, 3, dtype=torch.long), zeros(b, dtype=torch.long), safe)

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


def _log_precision(asked: str, device_type: str) -> None:
    computed_in = precision.resolved(asked, device_type)
    log.info("precision: %s%s", computed_in, " (compute.precision=auto)" if asked == "auto" else "")
    if computed_in == "bf16" and not precision.native_bf16(device_type):
        log.warning("compute.precision=bf16 on a %s without bf16 instructions: emulated, several times slower than "
                    "fp32 (docs/performance.md); compute.precision=auto runs fp32 here", device_type)


class Trainer:
    def __init__(self, config: Config, run_dir: Path):
        self.config = config
        self.run_dir = run_dir
        self.device = torch.device(config.device)
        process.apply(config)
        _log_precision(config.compute.precision, self.device.type)
        torch.manual_seed(config.seed)
        p = config.ppo
        self.maps = dataset.training_maps(config)
        self.data_fingerprint = dataset.training_fingerprint(self.maps, config)
        self.sections = Sections(device=self.device)  # enabled by `bench train` (the time split)
        self.env = SwarmEnv(config.env, self.maps, p.num_envs, self.device, seed=config.seed, sections=self.sections)
        self.model = model.build(config.model, config.env, self.maps.size, self.env.num_actions, config.compute)
        self.model.to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=p.learning_rate, eps=1e-5)
        critic = {id(param) for param in self.model.critic.parameters()}
        self.actor_side = [param for param in self.model.parameters() if id(param) not in critic]
        self.normalizer = ReturnNormalizer(p.num_envs, p.gamma, self.device)
        self.rollout = Rollout.allocate(p.rollout_steps, self.env, config.compute.rollout_storage,
                                        keep_safe=p.shield or p.stack_descend)
        self.obs = self.env.reset()
        b = p.num_envs
        self.episode_acc = torch.zeros(b, 3, dtype=torch.float64, device=self.device)  # reward, collisions, length
        self.pending = torch.zeros(0, len(EPISODE_FIELDS), dtype=torch.float64)  # finished, not yet logged
        self.iteration = self.episodes = self.env_steps = self.metrics_lines = 0
        self.last_losses: dict[str, float] = {}

    def start_from(self, initial: torch.nn.Module) -> None:
        """ppo.init_policy: this run's network takes the weights of `initial` (`initial_policy`); the optimiser
        starts fresh."""
        self.model.load_state_dict(initial.state_dict())

    # ------------------------------------------------------------------ state for exact resume
    def state_dict(self) -> dict:
        return {
            "config": dataclasses.asdict(self.config),
            "data_fingerprint": self.data_fingerprint,
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "cuda_rng": torch.cuda.get_rng_state(self.device) if self.device.type == "cuda" else torch.zeros(0),
            "env": self.env.state_dict(),
            "obs": self.obs,
            "episode_acc": self.episode_acc,
            "pending": self.pending,
            "counters": {"iteration": self.iteration, "episodes": self.episodes, "env_steps": self.env_steps,
                         "metrics_lines": self.metrics_lines},
        }

    def load_state_dict(self, state: dict) -> None:
        # A checkpoint from before ppo.init_kl_coef left (checkpoint.REMOVED_KEYS) may hold an "initial_model"
        # entry, None at the key's off value (the only one it loads with): nothing reads it.
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.normalizer.load_state_dict(state["normalizer"])
        torch.set_rng_state(state["torch_rng"])
        if self.device.type == "cuda":  # action sampling and minibatch order draw from the device's generator
            torch.cuda.set_rng_state(state["cuda_rng"], self.device)
        self.env.load_state_dict(state["env"])
        self.obs = state["obs"].to(self.device)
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
                safe = safe_actions(env) if p.shield else None
                if p.stack_descend:  # a stack may take the field's descent only: probability 1, no actor gradient
                    stacked, descent = stack_descent(env, safe)
                    only_descent = torch.nn.functional.one_hot(descent, env.num_actions).bool()
                    safe = torch.where(stacked[:, None], only_descent, True if safe is None else safe)
                if ro.safe is not None:  # the mask the update applies again
                    ro.safe[t] = safe
                action, log_prob, value = self.model.act(self.obs, safe=safe)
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
        b_safe = None if ro.safe is None else ro.safe.flatten(0, 1)
        critic_only = self.iteration < p.critic_warmup_iterations  # ppo.critic_warmup_iterations
        batch = b_actions.numel()
        minibatch = batch // p.minibatches
        micro = self.config.compute.microbatch_size or minibatch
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
                        if b_safe is not None:  # the distribution the actions were sampled from
                            logits = mask_unsafe(logits, b_safe[part])
                        part_terms = ppo_loss(logits, values, b_actions[part], b_log_probs[part], part_adv,
                                              b_returns[part], p)
                    with section("backward"):
                        loss = p.value_coef * part_terms.value if critic_only else part_terms.total
                        (share * loss).backward()  # gradients of the parts add up in .grad
                    for f in dataclasses.fields(part_terms):
                        terms[f.name] = terms.get(f.name, 0.0) + share * getattr(part_terms, f.name).detach()
                with section("optimizer"):
                    if critic_only:  # Adam skips parameters without a gradient: actor and features keep theirs
                        for param in self.actor_side:
                            param.grad = None
                    grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), p.max_grad_norm)
                    # The one read-back per minibatch: a non-finite step must stop before it reaches the weights.
                    checked = torch.stack([terms["total"].float(), grad_norm.float()])
                    if not torch.isfinite(checked).all():
                        name, value = next((n, v) for n, v in zip(("loss", "grad_norm"), checked.tolist(), strict=True)
                                           if not math.isfinite(v))
                        raise TrainingError(f"non-finite {name} at iteration {self.iteration + 1}, epoch {epoch + 1}: "
                                            f"{value}; stopped before the optimiser step, {self.kept()}")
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
            metrics_file.write(strict_json(rec) + "\n")  # an undefined value (explained variance) is null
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

    def kept(self) -> str:
        """What a stop leaves to resume from."""
        latest = self.run_dir / "checkpoints" / checkpoint.LATEST
        return "the last checkpoint is kept" if latest.is_file() else "no checkpoint was written yet"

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
                                f"stopped, {self.kept()}")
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

    def run(self, started: float | None = None) -> dict:
        """Train until `ppo.total_episodes` (or a stop signal); returns the summary (`finish`).
        `started`: perf_counter() when this session began (default: now), for the wall time."""
        cfg, p = self.config, self.config.ppo
        started = time.perf_counter() if started is None else started
        self.first_iteration = self.iteration  # > 0: resumed
        metrics_path = self.run_dir / "metrics.jsonl"
        _truncate_lines(metrics_path, self.metrics_lines)  # a resumed run rewrites what came after its checkpoint
        if self.episodes >= p.total_episodes:  # a finished run resumed: nothing to train, rewrite or log again
            return self.finish(time.perf_counter() - started, trained=False)
        writer = self.open_writer() if cfg.logger.tensorboard else None
        bar = tqdm(total=p.total_episodes, initial=min(self.episodes, p.total_episodes), unit="ep",
                   disable=not cfg.logger.progress, dynamic_ncols=True)
        last: dict = {}
        with open(metrics_path, "a") as metrics_file, StopSignals() as stop:
            while self.episodes < p.total_episodes and stop.received is None:
                records, sps = self.iterate(writer, metrics_file)
                last = records[-1] if records else last
                bar.update(min(self.episodes, p.total_episodes) - bar.n)
                # "-" until the first block: 0.00 would read as a measurement
                rates = {name: f"{last[key]:.2f}" if key in last else "–"
                         for name, key in (("reached", "reached_all_rate"), ("coll_free", "collision_free_rate"))}
                bar.set_postfix(sps=f"{sps:,.0f}", **rates)
            self.save_checkpoint()
        bar.close()
        if writer is not None:
            if stop.received is None:
                self.write_hparams(writer)
            writer.close()
        if stop.received is not None:
            latest = self.run_dir / "checkpoints" / checkpoint.LATEST
            raise Stopped(f"stopped by {stop.received.name} after iteration {self.iteration} ({self.episodes} "
                          f"episodes); checkpoint {latest}; continue with: python -m swarm_ppo.train "
                          f"resume={shlex.quote(str(self.run_dir))}", 128 + stop.received.value)
        return self.finish(time.perf_counter() - started, trained=True)

    def open_writer(self):
        from torch.utils.tensorboard import SummaryWriter

        # A resumed run drops only what a killed process logged after its checkpoint: every point of this
        # run is logged at a step of at most its episode count, and the first one after it at a larger step.
        resumed = self.iteration > 0
        folder = self.run_dir / "tensorboard"
        if resumed:
            _wait_past_newest_event_file(folder)
        writer = SummaryWriter(str(folder), purge_step=self.episodes + 1 if resumed else None)
        if not resumed:
            writer.add_text("config", "```\n" + OmegaConf.to_yaml(OmegaConf.structured(self.config)) + "\n```")
        return writer

    def write_hparams(self, writer) -> None:
        """HParams plugin: every scalar config value against the final block, so runs compare in one table.
        One entry per run: a resumed run replaces the entry of its earlier session."""
        hparams = {k: v for k, v in dotted_leaves(dataclasses.asdict(self.config)).items()
                   if isinstance(v, int | float | str)}
        rows = _metrics_rows(self.run_dir)
        final = {f"final/{k}": rows[-1][k] for k in ("reached_all_rate", "collision_free_rate", "reward_mean")
                 if rows and rows[-1].get(k) is not None}
        for old in (self.run_dir / "tensorboard" / "hparams").glob("events.out.tfevents.*"):
            old.unlink()
        writer.add_hparams(hparams, final, run_name="hparams")

    def finish(self, seconds: float, trained: bool) -> dict:
        """The summary: run directory, episodes, final rates over the last SUMMARY_EPISODES episodes (whole
        metrics blocks), wall time and the command to evaluate the run; `report` holds it as the lines the
        command line prints (code that calls train() gets the dict and nothing on stdout)."""
        n = self.config.logger.log_every_episodes
        rows = _metrics_rows(self.run_dir)
        tail = rows[-max(1, round(SUMMARY_EPISODES / n)):]
        final = {"episodes": len(tail) * n, **{key: sum(r[key] for r in tail) / len(tail) if tail else None
                                              for key in ("reached_all_rate", "collision_free_rate")}}
        summary = {"run_dir": str(self.run_dir), "iterations": self.iteration, "episodes": self.episodes,
                   "env_steps": self.env_steps, "last": rows[-1] if rows else {}, "final": final,
                   "seconds": seconds, "evaluate": evaluate_command(self.config, self.run_dir)}
        session = f"{self.iteration - self.first_iteration} of them in this session, " if self.first_iteration else ""
        head = (f"training finished: {self.episodes} episodes, {self.iteration} iterations ({session}"
                f"{_duration(seconds)})" if trained else f"nothing to train: the run already has {self.episodes} "
                f"episodes (ppo.total_episodes={self.config.ppo.total_episodes}); raise ppo.total_episodes to train on")
        rates = (f"reached-all {final['reached_all_rate']:.3f}, collision-free {final['collision_free_rate']:.3f} "
                 f"over the last {final['episodes']} episodes" if tail else f"no block of {n} episodes logged yet")
        summary["report"] = f"{head}\n  {rates}\n  run directory: {self.run_dir}\n  evaluate it: {summary['evaluate']}"
        return summary


class StopSignals:
    """While active, SIGINT (Ctrl-C) and SIGTERM (a SLURM preemption) ask the training loop to stop after
    the current update: `received` holds the first one. A second signal ends the process at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self) -> StopSignals:
        self.received: signal.Signals | None = None
        self.previous = {}
        if threading.current_thread() is threading.main_thread():  # only the main thread may set handlers
            self.previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def _handle(self, signum: int, frame) -> None:
        self.received = signal.Signals(signum)
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_DFL)

    def __exit__(self, *exc) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)


def _metrics_rows(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s" if minutes < 60 else f"{minutes // 60} h {minutes % 60:02d} min"


def _override(value) -> str:
    """`value` written as a Hydra override value."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list | tuple):
        return "[" + ",".join(_override(v) for v in value) + "]"
    return hydra_value(value) if isinstance(value, str) else repr(value)


def evaluate_command(config: Config, run_dir: Path) -> str:
    """A command that evaluates the run's checkpoint on held-out maps of its own setting: its experiment
    preset plus every data, env and model key the run set otherwise (those evaluation must match)."""
    preset = config.experiment_name if (Path(CONFIG_DIR) / "experiment" / f"{config.experiment_name}.yaml").is_file() \
        else None
    group = [f"experiment={preset}"] if preset else []
    ours, base = dotted_leaves(dataclasses.asdict(config)), dotted_leaves(dataclasses.asdict(compose_config(group)))
    keys = [f"{k}={_override(v)}" for k, v in ours.items() if k.startswith(("data.", "env.", "model."))
            and not k.startswith(EVALUATION_IGNORES) and v != base.get(k)]
    return shlex.join(["python", "-m", "swarm_ppo.evaluate", *group, *keys, f"eval.checkpoint={run_dir}"])


def _wait_past_newest_event_file(folder: Path) -> None:
    """TensorBoard reads a directory's event files in name order, and a name is its creation second, then host,
    pid and a per-process counter compared as text. A resume's file opened in the same second as the newest one
    can sort before it (counter "10" < "9"); read first, its purge step would then drop the points it keeps.
    So a new file waits for the next second (at most one second, only when a resume follows a run at once)."""
    seconds = [int(part) for path in folder.glob("events.out.tfevents.*")
               if (part := path.name.split(".")[3]).isdigit()]
    newest = max(seconds, default=0)
    if newest > time.time() + 1:  # written by a clock ahead of this one: waiting would not end
        log.warning("%s: an event file is dated %d s ahead of this clock; TensorBoard may order this resume's "
                    "points wrongly", folder, newest - time.time())
        return
    while int(time.time()) <= newest:
        time.sleep(0.05)


def _truncate_lines(path: Path, keep: int) -> None:
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    if len(lines) != keep:
        path.write_text("".join(lines[:keep]))


def open_resume(resume: str) -> tuple[Path, dict, Path]:
    """The checkpoint file `resume` names (a run directory or a file in its checkpoints/), its state and
    the run directory it belongs to."""
    path = checkpoint.resolve(resume)
    state = checkpoint.load(path)
    if path.parent.name != "checkpoints":
        raise checkpoint.CheckpointError(f"checkpoint {path}: resume continues the run it belongs to, but it is not "
                                         "in a run's checkpoints/ folder; give the run directory")
    if "obs" not in state:  # an exported policy, or a run saved before SwarmEnv held its own state (issue 11)
        raise checkpoint.CheckpointError(f"checkpoint {path}: holds no environment state to continue from (an "
                                         "exported policy, or written before the env state layout changed); it "
                                         "can be evaluated, not resumed")
    return path, state, path.parent.parent


def resumed_config(config: Config, state: dict, path: Path, overrides: list[str] | None) -> Config:
    """The run's saved config with what `overrides` (the command line) may change on a resume; None:
    every key of `config` counts as given (a whole config passed in code)."""
    given: Collection[str] | None = None if overrides is None else given_keys(overrides)
    merged = checkpoint.resume_config(state, dataclasses.asdict(config), path, given)
    return validate(OmegaConf.merge(OmegaConf.structured(Config), merged))


def initial_policy(config: Config) -> tuple[torch.nn.Module, dict]:
    """ppo.init_policy of a fresh run: its network (checked against `config` by `load_policy`) and the record
    of what it was (`init_policy.json`: the resolved file and its sha256). Only a fresh start reads the file, so
    a resume goes on after it was moved or deleted."""
    source = config.ppo.init_policy
    try:
        path = checkpoint.resolve(source)
    except checkpoint.CheckpointError:
        raise ConfigError(f"ppo.init_policy={source}: no such checkpoint or policy file") from None
    network = checkpoint.load_policy(path, dataclasses.asdict(config))
    log.info("network initialised from %s", path)
    return network, {"init_policy": str(path.resolve()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def check_same_maps(config: Config, state: dict, now: dict, run_dir: Path) -> None:
    """A resume continues on the maps the run trained on: refuse others, naming where they came from."""
    then = state.get("data_fingerprint")
    if then is None:  # a checkpoint from before fingerprints
        log.warning("checkpoint of %s has no data fingerprint: the maps cannot be checked", run_dir)
        return
    if then["sha256"] != now["sha256"]:
        where = {"file": f"data set {config.data.path}", "source": f"map source {config.data.source}",
                 "generated": f"the maps generated from data.seed={config.data.seed}"}[now["source"]["kind"]]
        raise dataset.DatasetError(f"{where}: not the maps run {run_dir} trained on ({now['num_maps']} maps, sha256 "
                                   f"{now['sha256'][:12]} now; {then['num_maps']} maps, {then['sha256'][:12]} then); "
                                   "they changed since the run started: resume with the original maps")


@contextlib.contextmanager
def run_lock(run_dir: str | Path) -> Iterator[None]:
    """Hold the run directory's lock; a second writer gets one TrainingError naming the directory."""
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(exclusive_lock(run_dir))
        except LockedError as exc:
            raise TrainingError(f"run directory {exc}") from None
        yield


def train(cfg: DictConfig | Config, run_dir: str | Path | None = None, overrides: list[str] | None = None) -> dict:
    """Train with a composed config. `run_dir` defaults to Hydra's output directory; a resumed run
    continues in the directory of its checkpoint, from its saved config with what `overrides` (the
    command line's, None: the whole `cfg`) may change."""
    started = time.perf_counter()
    config = validate(cfg)
    state = initial = None
    if config.resume:
        path, state, run_dir = open_resume(config.resume)
        config = resumed_config(config, state, path, overrides)
    elif config.ppo.init_policy:
        initial, initial_record = initial_policy(config)
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrainingError(f"output directory {run_dir} is not writable ({exc.strerror or exc})") from None
    reason = unwritable(run_dir)  # before any thread (TensorBoard's) finds out on its own
    if reason:
        raise TrainingError(f"output directory {run_dir} is {reason}")
    with run_lock(run_dir):
        if state is None:
            (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(config)))
        if initial is not None:  # which bytes the run started from: the file at that path may be rewritten later
            with atomic_write(run_dir / "init_policy.json") as f:
                f.write(strict_json(initial_record, indent=1).encode())
        for stale in (run_dir / "checkpoints").glob(".*.tmp"):  # left by a write that was killed mid-way
            stale.unlink()
        trainer = Trainer(config, run_dir)
        if state is not None:
            check_same_maps(config, state, trainer.data_fingerprint, run_dir)
            trainer.load_state_dict(state)
        elif initial is not None:
            trainer.start_from(initial)
        return trainer.run(started)


def prepare(config: Config, overrides: list[str], argv: list[str]) -> list[str]:
    """Checks before Hydra starts. A resume is checked against its run (config, lock) and continues in the
    run's directory, where Hydra records nothing (so no stray directory appears under outputs/); a run
    directory given as hydra.run.dir must not be in use by another training."""
    given = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if a.startswith("hydra.")}
    target = given.get("hydra.run.dir")
    extra = []
    if config.resume:
        path, state, run_dir = open_resume(config.resume)
        resumed_config(config, state, path, overrides)
        reason = unwritable(run_dir)
        if reason:
            raise TrainingError(f"run directory {run_dir} is {reason}; a resume writes on in it")
        if target is None:
            target = str(run_dir)
            extra.append(f"hydra.run.dir={hydra_value(target)}")
        if Path(target).absolute() == run_dir.absolute() and "hydra.output_subdir" not in given:
            extra.append("hydra.output_subdir=null")
    elif config.ppo.init_policy:  # a bad file is refused before Hydra makes the run directory
        initial_policy(config)
    if target is not None and Path(target).is_dir():
        with run_lock(target):
            pass
    return extra


def _cli_train(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    hydra_config = HydraConfig.get()
    summary = train(cfg, hydra_config.runtime.output_dir, overrides=list(hydra_config.overrides.task))
    print(summary["report"])
    return summary


main = hydra_entry(_cli_train, prepare)

if __name__ == "__main__":
    main()
