"""`python -m swarm_ppo.imitate experiment=nav5 [imitate.dagger_rounds=3 ...]`: learn from the exact oracle (ours).

PPO finds collision-free swarm motions slowly, and the oracle (`oracle.solve`) knows them: on the training maps it
plans the fewest collisions, then the fewest steps, for each start set. So
  1. behaviour cloning: the oracle's plans are played in the env, and the network is fitted to its actions at
     the states they visit (cross-entropy on the actor's logits);
  2. DAgger (Ross, Gordon and Bagnell 2011): the fitted policy then drives (sampled actions), the oracle labels
     each state the policy visits with its own best next action from there (planned over the steps left), the
     labels join the data set, and the network is fitted again. The policy learns to recover from its own
     mistakes, which plain cloning never shows it.
Each labelled state is kept with the observation the policy saw there, as rendered at the time, because with a
per-episode target (env.target=random) that observation depends on a target the env forgets when the episode
ends. That is the data set's memory: a grid observation is uint8, C * X * Y * Z bytes per label; ego views are
float32 and kept packed (`pack_views`: each channel that is constant over a view once per particle), 4 * P *
(C_v (2r + 1)^3 + C_c) bytes per label, C_v = 3 channels that vary over the view and C_c = 2 constant ones:
15 KB at 10 particles and radius 2, 0.3 GB per 20,000 labels.
The oracle plans toward each episode's own target, with the experiment's eval.oracle_objective.
With `imitate.labels=optimal_set` a label accepts every action that begins an optimal plan from its state, not
only the one the oracle's plan took (`optimal_sets`): where several moves are equally good, one arbitrary label
per state asks the network to guess which, and the guess spreads its mass onto its neighbours.
With `imitate.shield` the DAgger rollouts run under the one-step shield, as a policy evaluated with eval.shield
drives: the states it visits there are the ones worth labelling.
Only the actor is fitted; the critic keeps its initial weights.
Under drift (any env.flow_strength, env.brownian, env.actuation_error; docs/drift.md) a plan made at the start is
stale one step later, so the cloning round drives the replanning oracle instead (`oracle_mpc`, eval.oracle_mpc_budget
labels per decision) and labels each state with the first action of its plan from there: imitation of the MPC.
With `imitate.teacher=drift_track` the teacher is the drift-aware tracker instead (`DriftTrackController`,
unshielded), the strongest controller under drift (experiments/flow.md): the cloning round drives it and labels
every state with its action, and each DAgger round labels the policy's states with what a second tracker, which
follows the policy's episodes as they go (it keeps its own tracked particle), would do there. Under
env.drift_randomise its field is solved at the configured intensities, the top of the range the episodes draw from.

The run directory gets `policy.pt` after every fit (the `export_policy` format: evaluate, plot and replay read
it; written atomically) and `metrics.jsonl`, one line per fit: labels, loss, accuracy on the labels, and the
outcome of the round's own rollouts on training maps.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig
from tqdm import tqdm

from swarm_ppo.control.baselines import DriftTrackController, OracleController, ReplanningOracleController
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.core import process
from swarm_ppo.core.cli import hydra_entry
from swarm_ppo.core.config import EGO_CONSTANT_CHANNELS, Config, EnvConfig, obs_channels, validate
from swarm_ppo.env.perturbations import drifts
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.learn import checkpoint, model
from swarm_ppo.maps import dataset
from swarm_ppo.planning.oracle import optimal_first_actions, prepare, search

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Labels:
    """Labelled states: positions (N, P, 3), map_index (N,), steps taken before the state (N,), the episode's
    target (N, 3), the observation there (N, ...), the label, an action (N,), and the actions the fit accepts
    (N, A) bool: the label alone, or with imitate.labels=optimal_set every optimal one (`optimal_sets`)."""

    positions: torch.Tensor
    map_index: torch.Tensor
    steps: torch.Tensor
    target: torch.Tensor
    obs: torch.Tensor
    action: torch.Tensor
    allowed: torch.Tensor

    def __len__(self) -> int:
        return len(self.action)

    def columns(self) -> tuple[torch.Tensor, ...]:  # not dataclasses.astuple: that deep-copies every tensor
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))

    def join(self, other: Labels) -> Labels:
        return Labels(*(torch.cat([a, b]) for a, b in zip(self.columns(), other.columns(), strict=True)))


def pack_views(obs: torch.Tensor, env: EnvConfig) -> torch.Tensor:
    """What a label keeps of an observation: a grid as it is; ego views (N, P, C, k, k, k) as (N, P, C_v k^3 + C_c),
    the channels that vary over the view whole and each constant one once (`EGO_CONSTANT_CHANNELS`)."""
    if env.obs != "ego":
        return obs
    constant = EGO_CONSTANT_CHANNELS
    varying = [c for c in range(obs.shape[2]) if c not in constant]
    return torch.cat([obs[:, :, varying].flatten(2), obs[:, :, constant, 0, 0, 0]], 2)


def unpack_views(packed: torch.Tensor, env: EnvConfig) -> torch.Tensor:
    """The observation `pack_views` kept, as the network reads it."""
    if env.obs != "ego":
        return packed
    k, channels = 2 * env.ego_radius + 1, obs_channels(env)
    constant = EGO_CONSTANT_CHANNELS
    varying = [c for c in range(channels) if c not in constant]
    n, p = packed.shape[:2]
    obs = packed.new_empty(n, p, channels, k, k, k)
    obs[:, :, varying] = packed[..., :len(varying) * k**3].view(n, p, len(varying), k, k, k)
    obs[:, :, constant] = packed[..., len(varying) * k**3:, None, None, None]
    return obs


def drive(env: SwarmEnv, controller, num_episodes: int, label, progress: bool, desc: str
          ) -> tuple[Labels, dict]:
    """Run `controller` on `env` until `num_episodes` episodes have finished, labelling the visited states.

    label(env, action) -> (B,) actions, -1 where a state gets no label. Returns the labels and the finished
    episodes' reached-all and collision-free rates. The episodes are numbered on from the env's previous drive, so
    a DAgger round meets new random targets, not the ones the cloning round already labelled."""
    obs = env.reset(first_episode=env.episodes_started)
    kept, reached, free = [], [], []
    collisions = torch.zeros(env.num_envs, dtype=torch.long)
    bar = tqdm(total=num_episodes, desc=desc, unit="episode", disable=not progress)
    while len(reached) < num_episodes:
        action = controller(env, obs)
        labelled = label(env, action)
        use = labelled >= 0
        kept.append(Labels(env.positions[use], env.map_index[use], env.steps[use], env.target[use],
                           pack_views(obs[use], env.cfg),
                           labelled[use],  # boolean indexing copies: the env's next step does not touch these
                           torch.nn.functional.one_hot(labelled[use], env.num_actions).bool()))
        obs, _, terminated, truncated, info = env.step(action)
        collisions += info.collisions.long()
        done = info.done_index
        reached += terminated[done].tolist()
        free += (collisions[done] == 0).tolist()
        collisions[done] = 0
        bar.update(len(done))
    bar.close()
    labels = Labels(*(torch.cat(parts) for parts in zip(*(part.columns() for part in kept), strict=True)))
    return labels, {"reached_all_rate": float(np.mean(reached)), "collision_free_rate": float(np.mean(free))}


def oracle_labels_along_its_plans(oracle: OracleController):
    """Label each state with the oracle's own action while it follows a plan it found (not its fallback)."""
    def label(env: SwarmEnv, action: torch.Tensor) -> torch.Tensor:
        planned = torch.tensor([r is not None and r.delivered for r in oracle.results])
        return torch.where(planned & (env.steps < oracle.lengths), action, -1)
    return label


def mpc_labels(mpc: ReplanningOracleController):
    """Label each state with the replanning oracle's action where this step's search found a plan from it."""
    def label(env: SwarmEnv, action: torch.Tensor) -> torch.Tensor:
        return torch.where(mpc.planned, action, -1)
    return label


def controller_labels(teacher):
    """Label each state with the action `teacher` (a controller that reads the env, not the observation) takes there.
    Called at every step of the episodes it labels, so a teacher with memory follows them."""
    def label(env: SwarmEnv, action: torch.Tensor) -> torch.Tensor:
        return teacher(env, None)
    return label


def oracle_labels_from_here(budget: int, objective: str = "collisions"):
    """Label each state with the first action of the oracle's best plan from it to the episode's target, over the
    steps left. The oracle's tables are prepared once per map and target (`solve` is `prepare` then `search`)."""
    tables = {}

    def label(env: SwarmEnv, action: torch.Tensor) -> torch.Tensor:
        moves = env.moves.numpy()
        out = torch.full_like(action, -1)
        for b in range(env.num_envs):
            m, target = int(env.map_index[b]), env.target[b].numpy()
            where = (m, tuple(int(c) for c in target))
            if where not in tables:
                tables[where] = prepare(env.maps.obstacles[m], moves, env.cfg.obstacles, target, objective)
            result = search(tables[where], env.positions[b].numpy(), env.max_steps - int(env.steps[b]), budget)
            if result.delivered and len(result.actions):
                out[b] = int(result.actions[0])
        return out
    return label


def optimal_sets(env: SwarmEnv, labels: Labels, budget: int, objective: str, progress: bool) -> torch.Tensor:
    """(N, A) bool: every action that begins an optimal plan from each labelled state to its episode's target over
    the steps left (`oracle.optimal_first_actions`); the label alone where a search does not finish in `budget`.
    The oracle's tables are prepared once per map and target, for the labels that share them."""
    allowed = labels.allowed.clone()
    moves = env.moves.numpy()
    keys = torch.cat([labels.map_index[:, None], labels.target], 1)  # (N, 4): the map and the target
    groups, which = torch.unique(keys, dim=0, return_inverse=True)
    order = torch.argsort(which, stable=True)
    bar = tqdm(total=len(labels), desc="optimal sets", unit="label", disable=not progress)
    for group, members in zip(groups, torch.split(order, torch.bincount(which, minlength=len(groups)).tolist()),
                              strict=True):
        tables = prepare(env.maps.obstacles[int(group[0])], moves, env.cfg.obstacles, group[1:].numpy(), objective)
        for i in members.tolist():
            found = optimal_first_actions(tables, labels.positions[i].numpy(), env.max_steps - int(labels.steps[i]),
                                          budget)
            if found is not None:
                allowed[i] = torch.from_numpy(found)
        bar.update(len(members))
    bar.close()
    return allowed


def set_cross_entropy(logits: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """-log of the probability the logits (B, A) give to the allowed actions (B, A) bool, averaged over the batch;
    with one action allowed, the cross-entropy."""
    return -torch.logsumexp(torch.log_softmax(logits, 1).masked_fill(~allowed, -torch.inf), 1).mean()


def fit(net: torch.nn.Module, labels: Labels, config: Config, generator: torch.Generator) -> dict:
    """The actor's logits fitted to the labels, `imitate.epochs` passes in shuffled minibatches: cross-entropy with
    the label's action, or with imitate.labels=optimal_set -log of the summed probability of the allowed actions.
    Returns the last pass's mean loss and the accuracy of the fitted network's argmax (an allowed action) on all
    labels."""
    im = config.imitate
    optimizer = torch.optim.Adam(net.parameters(), lr=im.learning_rate)
    net.train()
    for _ in range(im.epochs):
        total, count = 0.0, 0
        for batch in torch.randperm(len(labels), generator=generator).split(im.batch_size):
            logits, _ = net(unpack_views(labels.obs[batch], config.env))
            if im.labels == "optimal_set":
                loss = set_cross_entropy(logits, labels.allowed[batch])
            else:
                loss = torch.nn.functional.cross_entropy(logits, labels.action[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total, count = total + loss.item() * len(batch), count + len(batch)
    net.eval()
    with torch.no_grad():
        hits = sum(int(labels.allowed[b].gather(1, net(unpack_views(labels.obs[b], config.env))[0].argmax(
            1, keepdim=True)).sum())
                   for b in torch.arange(len(labels)).split(4096))
    return {"loss": total / count, "accuracy": hits / len(labels)}


def imitate(cfg: DictConfig | Config, run_dir: str | Path | None = None) -> dict:
    config = validate(cfg)
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    im, progress = config.imitate, config.logger.progress
    process.apply(config)
    torch.manual_seed(config.seed)
    maps = dataset.training_maps(config)
    fingerprint = dataset.training_fingerprint(maps, config)
    env = SwarmEnv(config.env, maps, config.ppo.num_envs, seed=config.seed)
    net = model.build(config.model, config.env, maps.size, env.num_actions, config.compute)
    generator = torch.Generator().manual_seed(config.seed)

    objective = config.eval.oracle_objective  # the experiment's (steps: the block-mode target settings)

    def with_sets(labels: Labels) -> Labels:
        if im.labels == "action":
            return labels
        return dataclasses.replace(labels, allowed=optimal_sets(env, labels, im.oracle_budget, objective, progress))

    if im.teacher == "drift_track":
        track = DriftTrackController()
        labels, outcome = drive(env, track, im.episodes, lambda env, action: action, progress, "drift_track")
        from_here = controller_labels(DriftTrackController())  # a second tracker follows the policy's episodes
    else:
        from_here = oracle_labels_from_here(im.oracle_budget, objective)
        if drifts(config.env):  # the plan of the deterministic model is stale: clone the oracle replanning each step
            mpc = ReplanningOracleController(config.eval.oracle_mpc_budget, objective)
            labels, outcome = drive(env, mpc, im.episodes, mpc_labels(mpc), progress, "oracle_mpc")
        else:
            oracle = OracleController(im.oracle_budget, objective)
            labels, outcome = drive(env, oracle, im.episodes, oracle_labels_along_its_plans(oracle), progress,
                                    "oracle")
    labels = with_sets(labels)
    rows = []
    for round_ in range(im.dagger_rounds + 1):
        if round_:
            more, outcome = drive(env, PolicyController(net, greedy=False, shield=im.shield), im.dagger_episodes,
                                  from_here, progress, f"dagger {round_}")
            labels = labels.join(with_sets(more))
        row = {"round": round_, "labels": len(labels), **{f"rollout_{k}": v for k, v in outcome.items()},
               **({"allowed_per_label": float(labels.allowed.sum(1).float().mean())} if im.labels == "optimal_set"
                  else {}),
               **fit(net, labels, config, generator)}
        rows.append(row)
        log.info("round %d: %s", round_, row)
        checkpoint.save_policy(dataclasses.asdict(config), net.state_dict(), fingerprint, run_dir / "policy.pt",
                               imitated=True)
        with open(run_dir / "metrics.jsonl", "a") as fh:
            fh.write(json.dumps(row) + "\n")
    return {"rounds": rows, "policy": str(run_dir / "policy.pt")}


main = hydra_entry(imitate)

if __name__ == "__main__":
    main()
