"""Hand-written baseline controllers for the batched `SwarmEnv` (docs/baselines.md).

Every controller is a callable `controller(env, obs) -> actions (B,) int64`, called once per step before
`env.step`. Planning controllers plan an environment when its episode starts (`env.steps == 0`, which
holds right after `reset` and after the env's in-place auto-reset), keep the plans as a padded (B, L)
action tensor and replay them by `env.steps`. Closed-loop controllers read `env.positions` every step.
Per-step work is batched over environments and particles; only planning loops over the environments
that just started. A trained network is a controller the same way (`control/policy.py`), and
`evaluation.factory.make_controller(config)` builds whichever controller `eval.controller` names.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from swarm_ppo.control.revisits import RevisitGuard
from swarm_ppo.control.rules import allowed_actions, successors_flat
from swarm_ppo.planning.cost_to_go import distances
from swarm_ppo.planning.drift_cost import drift_cost_to_go
from swarm_ppo.planning.gathering import collect_pairs_plan, compaction_plan, corner_sequence
from swarm_ppo.planning.oracle import OracleResult, prepare, search, solve


def _corner(env) -> torch.Tensor:
    return torch.from_numpy(corner_sequence(env.moves.cpu().numpy(), env.size)).to(env.device)


class RandomController:
    """Uniform random actions from its own generator, so it does not disturb the env's random stream."""

    def __init__(self, seed: int = 0):
        self.seed = seed
        self.generator: torch.Generator | None = None

    def __call__(self, env, obs) -> torch.Tensor:
        if self.generator is None:  # created on first use, on the env's device ("cuda" vs "cuda:0" compare unequal)
            self.generator = torch.Generator(env.device).manual_seed(self.seed)
        return torch.randint(env.num_actions, (env.num_envs,), generator=self.generator, device=env.device)


class CornerController:
    """The open-loop corner push (`corner_sequence`), repeated so that blocked particles keep trying.

    In pass mode it delivers every particle from any start within len(sequence) <= n + m + l - 3 steps.
    """

    def __init__(self):
        self.env = None

    def __call__(self, env, obs) -> torch.Tensor:
        if self.env is not env:
            self.env, self.sequence = env, _corner(env)
        return self.sequence[env.steps % len(self.sequence)]


class PlanReplay:
    """Per-environment plans made at episode start and replayed by env.steps; past the end of its plan an
    environment continues with the corner push, repeated."""

    def __init__(self):
        self.env = None

    def _bind(self, env) -> None:
        self.env = env
        self.corner = _corner(env)
        self.plans = torch.zeros(env.num_envs, 1, dtype=torch.long, device=env.device)  # (B, L) padded
        self.lengths = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)

    def plan(self, env, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(D, L) padded plans and (D,) lengths for the environments `idx` (D,) that start an episode."""
        raise NotImplementedError

    def __call__(self, env, obs) -> torch.Tensor:
        if self.env is not env:
            self._bind(env)
        starting = (env.steps == 0).nonzero().squeeze(1)  # a host sync on CUDA
        if len(starting):
            plans, lengths = self.plan(env, starting)
            if plans.shape[1] > self.plans.shape[1]:
                self.plans = torch.nn.functional.pad(self.plans, (0, plans.shape[1] - self.plans.shape[1]))
            self.plans[starting] = 0
            self.plans[starting, : plans.shape[1]] = plans
            self.lengths[starting] = lengths
        steps = env.steps
        planned = self.plans.gather(1, steps.clamp(max=self.plans.shape[1] - 1)[:, None]).squeeze(1)
        tail = self.corner[(steps - self.lengths).clamp(min=0) % len(self.corner)]
        return torch.where(steps < self.lengths, planned, tail)


class FollowPathController(PlanReplay):
    """Apply the map's single-particle optimal path (0,0,0) -> t (the data set's A*/Dijkstra path) to the
    whole swarm, then the corner push. The particle that starts at (0,0,0) follows the path exactly."""

    def _bind(self, env) -> None:
        super()._bind(env)
        paths = env.maps.paths.astype(np.int64)  # (N, L, 3)
        steps = np.diff(paths, axis=1)  # (N, L-1, 3)
        valid = np.arange(steps.shape[1])[None, :] < (env.maps.path_lengths[:, None] - 1)
        code = ((steps + 1) * np.array([9, 3, 1])).sum(-1)  # each unit step as one of 27 codes
        action_of = np.full(27, -1, dtype=np.int64)
        moves = env.moves.cpu().numpy()
        action_of[((moves + 1) * np.array([9, 3, 1])).sum(-1)] = np.arange(len(moves))
        actions = np.where(valid, action_of[np.where(valid, code, 13)], 0)
        if (actions[valid] < 0).any():
            raise ValueError("data set paths take steps outside env.moves; regenerate the maps with env.moves="
                             f"{env.cfg.moves!r}")
        self.path_actions = torch.from_numpy(actions).to(env.device)  # (N, L-1)
        self.path_steps = torch.from_numpy(env.maps.path_lengths.astype(np.int64) - 1).to(env.device)

    def plan(self, env, idx):
        maps = env.map_index[idx]
        return self.path_actions[maps], self.path_steps[maps]


class OracleController(PlanReplay):
    """Replay the joint-state oracle's plan (`swarm_ppo.planning.oracle.solve`): fewest collisions, then fewest steps
    (objective="steps": fewest steps), within env.max_steps. Where it finds no plan the environment gets the
    corner push."""

    def __init__(self, budget: int = 200_000, objective: str = "collisions"):
        super().__init__()
        self.budget, self.objective = budget, objective
        self.results: list[OracleResult | None] = []  # the latest plan of each environment
        self.by_episode: dict[int, OracleResult] = {}  # every plan, by env.episode_id: evaluate reports them

    def _bind(self, env) -> None:
        super()._bind(env)
        self.moves = env.moves.cpu().numpy()
        self.results = [None] * env.num_envs
        self.by_episode = {}  # another env numbers its episodes from 0 again

    def plan(self, env, idx):
        maps = env.map_index[idx].tolist()
        positions = env.positions[idx].cpu().numpy()
        plans = []
        targets = env.target[idx].cpu().numpy()
        episodes = env.episode_id[idx].tolist()
        for b, m, pos, target, episode in zip(idx.tolist(), maps, positions, targets, episodes, strict=True):
            result = solve(env.maps.obstacles[m], pos, self.moves, env.cfg.obstacles, env.max_steps, self.budget,
                           target, self.objective)
            self.results[b] = self.by_episode[episode] = result
            plans.append(result.actions)
        lengths = torch.tensor([len(p) for p in plans], dtype=torch.long, device=env.device)
        padded = np.zeros((len(plans), max(1, int(lengths.max()))), dtype=np.int64)
        for row, p in zip(padded, plans, strict=True):
            row[: len(p)] = p
        return torch.from_numpy(padded).to(env.device), lengths


class ReplanningOracleController:
    """The oracle replanning from the current state every step (model-predictive control, issue 44): each step each
    environment's plan is searched again from where its particles are, within the steps left and `budget` labels,
    and its first action is taken. Where a search finds no plan within the budget, the rest of the last plan found
    is played (the corner push once it runs out). Under drift the plan of the deterministic model is stale one step
    later; replanning is how a planner meets it. `decision_seconds` keeps each step's wall time per environment (the
step's searches run one environment after the other)."""

    def __init__(self, budget: int = 20_000, objective: str = "collisions"):
        self.budget, self.objective = budget, objective
        self.env = None
        self.decision_seconds: list[float] = []

    def _bind(self, env) -> None:
        self.env, self.moves, self.corner = env, env.moves.cpu().numpy(), _corner(env)
        self.tables: dict[tuple, object] = {}  # (map, target) -> the oracle's prepared tables
        self.rest: list[list[int]] = [[] for _ in range(env.num_envs)]  # the rest of each env's last plan

    def __call__(self, env, obs) -> torch.Tensor:
        if self.env is not env:
            self._bind(env)
        started = time.perf_counter()
        maps, steps = env.map_index.tolist(), env.steps.tolist()
        positions, targets = env.positions.cpu().numpy(), env.target.cpu().numpy()
        actions = []
        self.planned = torch.zeros(env.num_envs, dtype=torch.bool)  # (B,) this step's search found a plan
        for b, (m, step) in enumerate(zip(maps, steps, strict=True)):
            if step == 0:
                self.rest[b] = []
            where = (m, tuple(int(c) for c in targets[b]))
            if where not in self.tables:
                self.tables[where] = prepare(env.maps.obstacles[m], self.moves, env.cfg.obstacles, targets[b],
                                             self.objective)
            result = search(self.tables[where], positions[b], env.max_steps - step, self.budget)
            if result.delivered and len(result.actions):
                self.rest[b] = result.actions.tolist()
                self.planned[b] = True
            actions.append(self.rest[b].pop(0) if self.rest[b] else int(self.corner[step % len(self.corner)]))
        self.decision_seconds.append((time.perf_counter() - started) / env.num_envs)
        return torch.tensor(actions, dtype=torch.long, device=env.device)


class _Gathering:
    """Closed-loop gathering with the episode's target as the gathering point (docs/baselines.md).

    Both algorithms track one particle at a time and move it along a shortest path to the target, read from a
    field of single-particle cost-to-go (`cost_to_go.distances`: steps in `block` mode, where a refused move
    never helps; steps + env.potential_collision_cost per collision in `pass` mode), computed per map and target
    when an environment starts an episode there, and cached. A particle that cannot reach the target is ignored.
    `tracked` is -1 while no particle is tracked.
    """

    def __init__(self):
        self.env = None

    def _bind(self, env) -> None:
        self.env = env
        self.field = torch.zeros(env.num_envs, env.voxels, device=env.device)  # (B, V) each episode's field
        self.cache: dict[tuple[int, int], torch.Tensor] = {}  # (map, flat target) -> (V,)
        self.tracked = torch.full((env.num_envs,), -1, dtype=torch.long, device=env.device)

    def _fields_for(self, env, idx: torch.Tensor) -> None:
        maps, goals = env.map_index[idx], (env.target[idx] * env.strides).sum(-1)
        keys = list(zip(maps.tolist(), goals.tolist(), strict=True))
        missing = sorted(set(keys) - set(self.cache))
        if missing:
            m, g = (torch.tensor(c, device=env.device) for c in zip(*missing, strict=True))
            self.cache.update(zip(missing, self._solve(env, m, g), strict=True))
        self.field[idx] = torch.stack([self.cache[k] for k in keys])

    def _solve(self, env, maps: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """(M, V) the field on `maps` (M,) to the flat voxels `goals` (M,): the deterministic cost-to-go."""
        return distances(env.obstacles[maps], env.moves, env.cfg.obstacles, env.cfg.potential_collision_cost, goals)

    def __call__(self, env, obs) -> torch.Tensor:
        if self.env is not env:
            self._bind(env)
        starting = env.steps == 0
        if bool(starting.any()):  # a host sync on CUDA
            self._fields_for(env, starting.nonzero().squeeze(1))
        flat = (env.positions * env.strides).sum(-1)  # (B, P)
        dist = self.field.gather(1, flat)  # (B, P) cost to the target
        active = ~env.delivered & torch.isfinite(dist)
        tracked_done = ~active.gather(1, self.tracked.clamp(min=0)[:, None]).squeeze(1)
        self.tracked = torch.where(starting | ((self.tracked >= 0) & tracked_done), -1, self.tracked)
        b, p = flat.shape
        after, hit = successors_flat(env, env.positions)
        succ = self.field.gather(1, after.view(b, -1)).view(b, p, -1)  # (B, P, A) cost to the target after each
        return self.act(env, dist, active, succ, hit, after)

    def act(self, env, dist, active, succ, hit, after) -> torch.Tensor:
        """dist (B, P): each particle's cost to the target; active (B, P); succ (B, P, A): the cost after each
        action; hit (B, P, A): whether that move collides; after (B, P, A): the flat voxel it moves to."""
        raise NotImplementedError

    def _follow(self, succ: torch.Tensor) -> torch.Tensor:
        """(B,) the first move of the tracked particle's shortest path: the lowest-index action that brings
        it one step closer to the target. A fixed tie-break makes the path from where it was picked a static one."""
        b, _, a = succ.shape
        return succ.gather(1, self.tracked.clamp(min=0)[:, None, None].expand(b, 1, a)).squeeze(1).argmin(1)


class StaticShortestPathController(_Gathering):
    """StaticShortestPath (Becker, Fekete et al., ICRA 2020; Mahadev et al., CASE 2016): one particle at a time.
    Track the undelivered particle farthest from the target, move it along its shortest path until it is
    delivered, repeat. Delivers every particle that can reach the target within P * max distance steps."""

    def act(self, env, dist, active, succ, hit, after):
        pick = torch.where(active, dist, -1).argmax(1)  # farthest; ties: lowest particle index
        self.tracked = torch.where(self.tracked < 0, pick, self.tracked)
        return self._follow(succ)


class MoveToExtremumController(_Gathering):
    """MoveToExtremum (Mahadev et al., CASE 2016; Becker, Fekete et al., ICRA 2020) in 3D, gathering at the
    target (for the paper's t, the free voxel farthest along (1, 1, 1): the extremum).

    Between tracked particles, while some action lowers the sum over undelivered particles of the cost to the
    target, take the action that lowers it most (greedy=True; this gathers the swarm against walls and towards
    the target with every particle moving). Then track the undelivered particle with the largest L1 gap to the
    target and move it along its shortest path until it is delivered. Delivers every particle that can reach the
    target within (initial sum) + P * max distance steps.
    """

    def __init__(self, greedy: bool = True):
        super().__init__()
        self.greedy = greedy

    def act(self, env, dist, active, succ, hit, after):
        idle = self.tracked < 0
        total = torch.where(active, dist, 0).sum(1)  # (B,)
        total_after = torch.where(active[..., None], succ, 0).sum(1)  # (B, A) the sum after each action
        best = total_after.argmin(1)  # ties: lowest action index
        descend = idle & (total_after.gather(1, best[:, None]).squeeze(1) < total) & self.greedy
        gap = (env.target[:, None] - env.positions).abs().sum(-1)  # (B, P) L1 gap to the target
        pick = torch.where(active, gap, -1).argmax(1)
        self.tracked = torch.where(idle & ~descend, pick, self.tracked)
        return torch.where(descend, best, self._follow(succ))


class DescendController(_Gathering):
    """Greedy descent of the cost-to-go field, closed loop: every step the action with the lowest sum over the
    undelivered particles of the field's Bellman value of the move, its collisions (env.potential_collision_cost
    each) plus the cost to the target after it (ties: lowest action index). Like MoveToExtremum's greedy phase, but
    it also charges each move's collisions and never switches to tracking one particle, so a swarm can stall where
    the particles pull apart. With `shield` (eval.shield) it chooses among the safe actions only: the classical
    controller to set beside a shielded policy (docs/baselines.md). With `avoid_revisits` (eval.avoid_revisits)
    it never returns to a state of its episode where a move to a new one exists (`revisits.RevisitGuard`)."""

    def __init__(self, shield: bool = False, avoid_revisits: bool = False):
        super().__init__()
        self.shield = shield
        self.guard = RevisitGuard() if avoid_revisits else None

    def act(self, env, dist, active, succ, hit, after):
        value = succ + env.cfg.potential_collision_cost * hit  # the field's own step costs, as cost_to_go charges
        cost = torch.where(active[..., None], value, 0).sum(1)  # (B, A)
        allowed = allowed_actions(env, self.shield, self.guard, after, hit)
        if allowed is not None:
            cost = cost.masked_fill(~allowed, torch.inf)
        return cost.argmin(1)


class DriftDescendController(DescendController):
    """The flow-aware classical controller (issue 44): `descend` on the cost-to-go that charges moves against the
    expected drift (`planning/drift_cost.py`). Each step it takes the action with the lowest sum over the
    undelivered particles of the collisions it makes (env.potential_collision_cost each) plus the expected
    cost-to-go W after the flow carry and the Brownian kick that follow the move, at the env's own intensities
    (env.flow_strength through its flow tables, env.brownian, env.actuation_error). The slips do not change the
    choice (their expectation is an increasing affine map of each action's cost) but are in W's values. With
    every perturbation off W is the deterministic field and this is `descend`, action for action.
    `decision_seconds` as `oracle_mpc`'s: each step's wall time per environment, the fields solved for the
    episodes starting at that step included."""

    def __init__(self, shield: bool = False, avoid_revisits: bool = False, drift_aware: bool = True):
        super().__init__(shield, avoid_revisits)
        self.drift_aware = drift_aware  # false (eval.drift_aware): the deterministic field, the lever's ablation
        self.decision_seconds: list[float] = []

    def __call__(self, env, obs) -> torch.Tensor:
        started = time.perf_counter()
        actions = super().__call__(env, obs)
        self.decision_seconds.append((time.perf_counter() - started) / env.num_envs)
        return actions

    def _solve(self, env, maps: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """W, the expected cost-to-go right after a move under the env's drift (the deterministic field when
        `drift_aware` is off)."""
        if not self.drift_aware:
            return super()._solve(env, maps, goals)
        drift = env.perturbations
        if drift is not None and drift.flow:
            direction, probability = drift.carry_direction[maps], drift.carry_probability[maps]
        else:
            direction = torch.zeros(len(maps), env.voxels, dtype=torch.long, device=env.device)
            probability = torch.zeros(len(maps), env.voxels, device=env.device)
        return drift_cost_to_go(env.obstacles[maps], env.moves, env.cfg.obstacles, env.cfg.potential_collision_cost,
                                goals, direction, probability, env.cfg.brownian, env.cfg.actuation_error)[1]


class DriftTrackController(DriftDescendController):
    """StaticShortestPath on the drift-aware field (issue 44): track one undelivered particle, the nearest to
    delivery in expected cost W, until it is delivered; each step take the action with the lowest expected cost for
    it (its collisions at env.potential_collision_cost plus W after the move), ties broken by the lowest summed cost
    of the other undelivered particles. Descending the sum over the swarm stalls where particles pull apart
    (`drift_descend`); one particle at a time never does, and under drift the others are gathered by nothing but
    the walls and the flow. With every perturbation off it tracks on the deterministic field."""

    def act(self, env, dist, active, succ, hit, after):
        value = succ + env.cfg.potential_collision_cost * hit  # (B, P, A)
        nearest = torch.where(active, dist, torch.inf).argmin(1)  # ties: lowest particle index
        self.tracked = torch.where(self.tracked < 0, nearest, self.tracked)
        b, _, a = value.shape
        own = value.gather(1, self.tracked.clamp(min=0)[:, None, None].expand(b, 1, a)).squeeze(1)  # (B, A)
        others = torch.where(active[..., None], value, 0).sum(1)
        cost = torch.where(own <= own.amin(1, keepdim=True), others, torch.inf)
        allowed = allowed_actions(env, self.shield, self.guard, after, hit)
        if allowed is not None:
            cost = torch.where(allowed, cost, torch.inf)
            cost = torch.where(torch.isinf(cost).all(1, keepdim=True), own.masked_fill(~allowed, torch.inf), cost)
        return cost.argmin(1)


class CompactionController(PlanReplay):
    """`pass` mode: push the swarm into the corner of the map that makes the cheapest whole plan, where the clamp
    stacks it on one voxel, then move the stack to the target as one (`gathering.compaction_plan`)."""

    def _bind(self, env) -> None:
        if env.cfg.obstacles != "pass":
            raise ValueError(f"CompactionController needs env.obstacles='pass', got {env.cfg.obstacles!r}")
        super()._bind(env)

    def plan(self, env, idx):
        return _plans(env, idx, lambda grid, starts, target: compaction_plan(
            grid, starts, target, env.moves.cpu().numpy(), env.max_steps))


class ReplanningCompactionController(CompactionController):
    """Compaction replanned whenever the world did not do what the plan said (issue 44): each environment follows
    its `gathering.compaction_plan` while every particle lands where the deterministic move puts it, and plans
    again from where its particles are (delivered ones stay on the target, which the plan treats as absorbing),
    within the steps left, as soon as a perturbation moved one or the field slipped. Replanning every step
    instead makes the plan flip between corners of equal cost, and the swarm never stacks (10 particles, 20^3
    vessels, 20 maps: 0.1 delivered with no drift at all, against 1.0 planned once). An environment without a
    plan (no route within the steps left) pushes into the corner. With every perturbation off this is
    `compaction`, action for action. `decision_seconds` as `oracle_mpc`'s."""

    def _bind(self, env) -> None:
        super()._bind(env)
        self.decision_seconds: list[float] = []
        self.rest: list[list[int]] = [[] for _ in range(env.num_envs)]
        self.expected = torch.full((env.num_envs, env.num_particles), -1, dtype=torch.long, device=env.device)

    def __call__(self, env, obs) -> torch.Tensor:
        if self.env is not env:
            self._bind(env)
        started = time.perf_counter()
        flat = (env.positions * env.strides).sum(-1)  # (B, P)
        replan = ((env.steps == 0) | (flat != self.expected).any(1)).tolist()  # drift moved one, or a slip
        moves, steps = env.moves.cpu().numpy(), env.steps.tolist()
        actions = []
        for b, (m, positions, target) in enumerate(zip(env.map_index.tolist(), env.positions.cpu().numpy(),
                                                       env.target.cpu().numpy(), strict=True)):
            if replan[b]:
                self.rest[b] = compaction_plan(env.maps.obstacles[m], positions, target, moves,
                                               env.max_steps - steps[b]).tolist()
            actions.append(self.rest[b].pop(0) if self.rest[b] else int(self.corner[steps[b] % len(self.corner)]))
        chosen = torch.tensor(actions, dtype=torch.long, device=env.device)
        after, _ = successors_flat(env, env.positions)  # (B, P, A): where the deterministic move puts each
        landing = after.gather(2, chosen[:, None, None].expand(-1, flat.shape[1], 1)).squeeze(2)
        self.expected = torch.where(env.delivered, flat, landing)
        self.decision_seconds.append((time.perf_counter() - started) / env.num_envs)
        return chosen


class CollectPairsController(PlanReplay):
    """Collect pairs, then move (Mahadev et al., CASE 2016; `gathering.collect_pairs_plan`), both modes."""

    def plan(self, env, idx):
        return _plans(env, idx, lambda grid, starts, target: collect_pairs_plan(
            grid, starts, target, env.moves.cpu().numpy(), env.cfg.obstacles, env.max_steps))


def _plans(env, idx: torch.Tensor, planner) -> tuple[torch.Tensor, torch.Tensor]:
    """(D, L) padded plans and (D,) lengths of `planner(grid, starts, target)` for the environments `idx`."""
    plans = [planner(env.maps.obstacles[m], pos, target) for m, pos, target in
             zip(env.map_index[idx].tolist(), env.positions[idx].cpu().numpy(), env.target[idx].cpu().numpy(),
                 strict=True)]
    lengths = torch.tensor([len(p) for p in plans], dtype=torch.long, device=env.device)
    padded = np.zeros((len(plans), max(1, int(lengths.max()))), dtype=np.int64)
    for row, p in zip(padded, plans, strict=True):
        row[: len(p)] = p
    return torch.from_numpy(padded).to(env.device), lengths


# The baselines by name; with "checkpoint" (a trained policy) they are config.CONTROLLERS, the values
# eval.controller allows.
BASELINES = {
    "random": RandomController,
    "corner": CornerController,
    "follow_path": FollowPathController,
    "oracle": OracleController,
    "oracle_mpc": ReplanningOracleController,
    "move_to_extremum": MoveToExtremumController,
    "static_shortest_path": StaticShortestPathController,
    "compaction": CompactionController,
    "compaction_mpc": ReplanningCompactionController,
    "collect_pairs": CollectPairsController,
    "descend": DescendController,
    "drift_descend": DriftDescendController,
    "drift_track": DriftTrackController,
}


def make_baseline(name: str, **kwargs):
    """A baseline controller by name, with its constructor arguments (seed for random, budget for oracle,
    greedy for move_to_extremum, shield for descend)."""
    if name not in BASELINES:
        raise ValueError(f"controller={name!r} is not allowed; choose one of {', '.join(BASELINES)}")
    return BASELINES[name](**kwargs)
