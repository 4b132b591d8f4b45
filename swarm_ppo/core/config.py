"""Typed configuration: the single source of defaults (paper values where the paper gives one).

Every group is a dataclass registered with Hydra's ConfigStore, so a misspelt key or a value of the
wrong type in a YAML file or an override is an error. Cross-field checks that types cannot express
live in `validate`, which every entry point calls before doing any work.

Long on purpose: it is the whole schema, one commented line per key, and the checks that tie keys
together; each group's dataclass reads on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

MOVE_SETS = ("paper12", "face6", "edge18", "moore26")
OBSTACLE_MODES = ("pass", "block")
OBS_MODES = ("paper", "channels", "ego")
PLANNERS = ("astar", "dijkstra")
MIXED_GENERATORS = ("blobs", "rooms", "tunnels")  # data.generator=mixed: each map one of these, uniformly
MAP_GENERATORS = (*MIXED_GENERATORS, "mixed")
START_MODES = ("random", "dataset")
VALUE_HEADS = ("tanh", "linear")
DELIVERED_REWARDS = ("every_step", "once")
TARGETS = ("corner", "random", "point")
FLOW_INLETS = ("start", "target")  # env.flow_inlet
ROLLOUT_STORAGE = ("obs", "state")
PRECISIONS = ("fp32", "bf16", "auto")  # auto: bf16 where the hardware has it (precision.py)
ORACLE_OBJECTIVES = ("collisions", "steps")  # fewest collisions then steps | fewest steps (Min-Gathering)
MAX_PARTICLES = 127  # observations are uint8: 1 (obstacle) + 2 per particle must fit in 255


class ConfigError(ValueError):
    """A configuration that cannot work; the message names the key and what is allowed."""


class DatasetError(ValueError):
    """A data set or map file that cannot be used; the message names the file and the reason."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the file and the reason."""


class TrainingError(RuntimeError):
    """Training cannot go on (e.g. a non-finite loss); the last good checkpoint is kept.

    The error classes live here, the lowest module, so that the one-line error handler (`cli`) catches
    them without importing the layers that raise them."""


@dataclass
class DataConfig:
    """Random voxel maps (paper §2)."""

    size: list[int] = field(default_factory=lambda: [10, 10, 10])  # (n, m, l)
    # blobs: the paper's random obstacle objects (the max/min_obstacle keys below) | rooms: buildings of storeys,
    # walls with doors, shafts and pipes | tunnels: a winding vessel with branches in solid (ours, structured.py)
    # | mixed: each map drawn from one of the three, uniformly
    generator: str = "blobs"
    max_obstacles: int = 8  # each map gets 1..max_obstacles obstacle objects
    min_obstacle_size: int = 1  # voxels per obstacle object (6-connected blob)
    max_obstacle_size: int = 3
    num_maps: int = 1000  # maps in the training data set
    planner: str = "astar"  # astar | dijkstra: optimal single-particle path (0,0,0) -> t
    path_cost: str = "moves"  # moves: each move costs 1 (paper) | octile: 1, √2, √3 by axes changed (Moving AI)
    corner_cutting: bool = True  # true: a move needs only its destination walkable (paper) | false: its whole box
    footprint: list[int] = field(default_factory=lambda: [1, 1, 1])  # the paper's "walkable function"
    seed: int = 0  # generator seed of the training data set
    path: str | None = None  # load this data set file instead of generating one
    source: str | None = None  # real maps: a .npy/.3dmap file or a directory of them (docs/maps.md)
    crop: list[int] | None = None  # source: box x0 y0 z0 sx sy sz cut from each volume before down-sampling
    clear_corners: bool = False  # source: free (0,0,0) and t where a volume blocks them (else it is refused)
    out: str = "data/${experiment_name}_seed${data.seed}.npz"  # where `generate` writes
    overwrite: bool = False  # generate: replace an existing data.out (runs trained on it can then not resume)


@dataclass
class EnvConfig:
    """The batched swarm environment (paper §3.2)."""

    num_particles: int = 2
    start_box: int = 2  # k of eq. 13: start voxels are drawn from {0..k}^3
    max_steps: int | None = None  # None: n + m + l + 20 (paper §3.2)
    moves: str = "paper12"  # paper12 | face6 | edge18 | moore26
    obstacles: str = "pass"  # pass: particles may enter obstacles (paper) | block: obstacles stop them
    # paper: one channel, obstacle 1 + 2 per particle | channels: obstacle/count/path | ego: per-particle views of
    # obstacles, map border and cost-to-go around each particle, read by a shared Conv3d (ours, docs/paper.md)
    obs: str = "paper"
    starts: str = "random"  # random: fresh start set each episode | dataset: the data set's start sets
    reward_target: float = 100.0  # eq. 8 weight of a(s)
    reward_path: float = 20.0  # weight of b(s)
    reward_collision: float = -5.0  # weight of c(s)
    reward_distance: float = -5.0  # weight of d(s)
    # every_step: delivered particles keep earning a(s) and b(s) each step, as eq. 8 reads (the paper).
    # once: they earn them on arrival only, so holding the last particle back no longer pays (ours).
    delivered_reward: str = "every_step"
    # corner: t = (n-1, m-1, l-1) (the paper) | random: a free voxel outside the start box per episode, reachable
    # from every start cell | point: env.target_point on every map (ours, issue 22; docs/targets.md)
    target: str = "corner"
    target_point: list[int] | None = None  # target=point: the voxel [x, y, z]
    # Our navigation recipe (docs/paper.md, experiments/nav.md); the defaults are the paper's setup.
    # Potential-based shaping F = w * (gamma * Phi(s') - Phi(s)), Phi(s) = -sum over particles of the cost-to-go
    # D (steps + potential_collision_cost * collisions to t, one particle alone); 0: off (the paper)
    reward_potential: float = 0.0
    potential_gamma: float = 0.99  # the gamma of F; must equal ppo.gamma for the shaping to keep the optimal policy
    potential_collision_cost: float = 10.0  # cost of one collision in D, in steps (shaping and obs=ego)
    ego_radius: int = 2  # obs=ego: each particle sees the (2r+1)^3 box around itself
    ego_field: bool = True  # obs=ego: show the cost-to-go channels (false: zeros, the views show only the map)
    # Drift (ours, issue 44; swarm_ppo/env/perturbations.py, docs/drift.md): what moves the particles besides the
    # control input, each off at 0. Flow: after the control move each undelivered particle is carried one voxel along
    # a Darcy flow through the free voxels, with probability min(1, flow_strength * speed / the map's mean speed)
    flow_strength: float = 0.0
    # where the flow enters: start: the free voxels of the three faces through (0,0,0), leaving through the three
    # faces through the far corner (with the paper's delivery direction) | target: the reverse (against it)
    flow_inlet: str = "start"
    brownian: float = 0.0  # then, with this probability, each undelivered particle steps to a random neighbour of 26
    actuation_error: float = 0.0  # with this probability per env and step, the field applies another action
    # domain randomisation (issue 44): each episode draws its own intensities, uniformly in [0, env.brownian],
    # [0, env.actuation_error], and its flow's carry probabilities scaled by a factor uniform in [0, 1)
    drift_randomise: bool = False
    # obs=ego: three more channels, each voxel's expected flow carry per step (probability times direction), so a
    # policy sees what pushes it; zeros where env.flow_strength is 0
    ego_flow: bool = False


@dataclass
class ModelConfig:
    """Conv3d actor-critic (paper §3.3, Figure 1)."""

    kernel_size: int = 3
    conv_channels: list[int] = field(default_factory=lambda: [4, 8])
    feature_dim: int = 32  # 64 in the doubled network of experiments 2-5
    head_dim: int = 16  # 32 in the doubled network
    value_head: str = "tanh"  # tanh: the paper's bounded critic | linear: an unbounded one (ours, docs/paper.md)


@dataclass
class PPOConfig:
    """PPO (paper eq. 5-7). Values the paper does not state are marked `ours` in docs/paper.md."""

    total_episodes: int = 30_000  # stop at the first update after this many finished episodes
    num_envs: int = 64  # environments stepped in parallel (ours)
    rollout_steps: int = 64  # steps per environment per update; batch = num_envs * rollout_steps (ours)
    gamma: float = 0.99  # discount (paper)
    gae_lambda: float = 0.95  # GAE lambda (ours)
    learning_rate: float = 8e-5  # Adam step size, constant (paper)
    clip_eps: float = 0.2  # epsilon of eq. 5 (paper)
    value_coef: float = 0.5  # c1 of eq. 7 (paper)
    entropy_coef: float = 0.002  # c2 of eq. 7 (paper: 0.002 exp1, 0.0008 exp2)
    epochs: int = 4  # passes over each batch (ours)
    minibatches: int = 4  # minibatches per pass (ours)
    max_grad_norm: float = 0.5  # global gradient-norm clip (ours)
    normalize_advantages: bool = True  # per minibatch (ours)
    normalize_rewards: bool = True  # "The rewards are normalized" (§4.1): running return scale
    # Start from the network of a checkpoint or policy file (ours), e.g. the actor `python -m swarm_ppo.imitate`
    # fitted to a teacher; checked like evaluation's (the network's keys must match). A resume keeps its own weights.
    init_policy: str | None = None
    # The first N iterations fit the critic alone, actor and features kept (ours): imitation fits no critic, and an
    # initial actor is not to be updated against advantages from an untrained one.
    critic_warmup_iterations: int = 0
    # Train under the one-step shield (ours; eval.shield's rule, swarm_ppo/shield.py): actions are sampled among the
    # safe ones and the update masks the same actions, so the ratio and entropy are those of the policy that acted.
    shield: bool = False
    # Train with eval.stack_descend's hand-off (ours, issue 21; env.obs=ego): while the undelivered particles stand on
    # one voxel, the only action allowed is the descent of the field the views show, through the same mask as the
    # shield, so those steps carry no gradient to the actor and the policy is trained on the gathering alone.
    stack_descend: bool = False


@dataclass
class ComputeConfig:
    """How the network and the update compute, not what: the same algorithm up to float rounding
    (docs/performance.md). A resume or an evaluation may change any of these keys."""

    # fp32 | bf16: autocast the network's forward and backward | auto: bf16 where the device runs it natively
    precision: str = "fp32"
    channels_last: bool = False  # run the Conv3d layers in channels-last-3d layout
    inference_chunk: int = 0  # 0: one pass | N: forwards without gradients (rollout, evaluation) in N-sample pieces
    # 0: forward and backward each minibatch at once. N: in microbatches of N samples, gradients summed
    # before the one optimiser step: the same update up to float rounding, in cache-sized pieces that run
    # faster on CPU
    microbatch_size: int = 0
    # obs: store the rendered grids, (C, n, m, l) uint8 per step | state: store particle positions and the map
    # index, a few integers per step, and re-render each minibatch (the same observations)
    rollout_storage: str = "obs"
    # env.obs=paper|channels: compute the conv stack once per distinct map of a batch and only in windows around
    # the particles (swarm_ppo/windows.py): the same function up to float rounding
    particle_windows: bool = False


@dataclass
class LoggerConfig:
    log_every_episodes: int = 100  # one metrics line per this many episodes; the paper's curves are per 100
    checkpoint_every_iterations: int = 50  # periodic checkpoints (and a final one)
    progress: bool = True  # tqdm progress bar with episodes, env-steps/s, reached and collision-free rates
    tensorboard: bool = True  # write tensorboard/ events and HParams


@dataclass
class ImitateConfig:
    """Learning from the exact oracle (`python -m swarm_ppo.imitate`, ours, issue 21): behaviour cloning on the
    oracle's plans, then DAgger rounds that label the policy's own states with the oracle's next action."""

    episodes: int = 2000  # oracle-planned episodes on training maps before the first fit
    dagger_rounds: int = 0  # 0: behaviour cloning only | N: N rounds of policy rollouts, oracle labels and a refit
    dagger_episodes: int = 500  # policy episodes per DAgger round (sampled actions)
    epochs: int = 10  # passes over all labels per fit
    batch_size: int = 256
    learning_rate: float = 1e-3
    oracle_budget: int = 200_000  # labels the oracle expands per plan (eval.oracle_budget's meaning)
    # DAgger rollouts under the one-step shield (eval.shield's rule): the labelled states are those the policy visits
    # when it is deployed shielded, not those of its unshielded mistakes (ours, issue 22)
    shield: bool = False
    # action: the oracle's own next action, fitted by cross-entropy | optimal_set: every action that begins an
    # optimal plan from the state (oracle.optimal_first_actions), fitted as the log of their summed probability, so
    # the network may put its mass on any of them rather than split it to match one arbitrary label (ours, issue 22)
    labels: str = "action"
    # oracle: the exact oracle (its plans; under drift the replanning oracle) | drift_track: the drift-aware tracker
    # (eval.controller=drift_track, unshielded), whose action at every state the policy visits is its label: under
    # drift it delivers more of the swarm than the replanning oracle (experiments/flow.md; ours, issue 44)
    teacher: str = "oracle"


IMITATION_LABELS = ("action", "optimal_set")
IMITATION_TEACHERS = ("oracle", "drift_track")
CONTROLLERS = ("checkpoint", "random", "corner", "follow_path", "oracle", "oracle_mpc", "move_to_extremum",
               "static_shortest_path", "compaction", "compaction_mpc", "collect_pairs", "descend", "drift_descend",
               "drift_track")
# eval.shield, eval.avoid_revisits need a score for every action
SHIELDED_CONTROLLERS = ("checkpoint", "descend", "drift_descend", "drift_track")
CORNER_CONTROLLERS = ("corner", "follow_path")  # they steer toward t only


@dataclass
class EvalConfig:
    """Evaluation of one controller on held-out maps (`python -m swarm_ppo.evaluate`)."""

    controller: str = "checkpoint"  # checkpoint | random | corner | follow_path | oracle | move_to_extremum | ...
    checkpoint: str | None = None  # run directory or checkpoint file, for controller=checkpoint
    greedy: bool = False  # checkpoint: sampled actions, as trained (false), or argmax actions (true)
    # checkpoint, descend: rule out every action under which an undelivered particle would collide, wherever one is
    # safe (a one-step shield at decision time; docs/baselines.md). ppo.shield trains under it.
    shield: bool = False
    # checkpoint, descend: rule out every action that leads back to a state of the episode, wherever one leads to a
    # new state, so a greedy controller cannot loop until the time limit (ours, issue 22; swarm_ppo/revisits.py)
    avoid_revisits: bool = False
    # checkpoint with env.obs=ego: once the undelivered particles stand on one voxel, hand the stack to the descent of
    # the cost-to-go field the views show (among the shield's safe moves): a stack moves as one particle, for which
    # that descent is optimal (ours, issue 21; the policy lost 7-9 steps per failed stack on the 20^3 buildings)
    stack_descend: bool = False
    # eval.stack_descend under drift: once handed off, the swarm stays with the field to the episode's end; where a
    # drift splits the stack the field's descent moves the undelivered particle nearest to delivery (ours, issue 44:
    # the network never learned to move a stack). Without drift a stack never splits and nothing changes. false:
    # the split swarm returns to the network (the hand-off before issue 44, deterministic-only; the hold's ablation)
    hold_hand_off: bool = True
    num_maps: int = 100  # held-out maps per setting; each is run once from its data-set start set
    data_seed: int = 1_000_003  # generator seed of the held-out maps; training uses data.seed
    particles: list[int] = field(default_factory=list)  # particle counts to evaluate; empty: env.num_particles
    num_envs: int = 100  # maps stepped in parallel
    oracle_budget: int = 200_000  # oracle: expanded joint states per map before giving up on optimality
    oracle_mpc_budget: int = 20_000  # oracle_mpc: expanded joint states per decision (it replans every step)
    # record each episode's dose (the fraction of particles delivered at the end) also with every perturbation off,
    # as drift always does: the zero level of an intensity grid (experiments/flow.md)
    record_dose: bool = False
    # drift_descend, drift_track: descend the drift-aware cost-to-go (planning/drift_cost.py) | false: the
    # deterministic field, the same controller without that lever (its ablation, experiments/flow.md)
    drift_aware: bool = True
    # oracle: collisions = fewest collisions, then steps | steps = fewest steps (Min-Gathering; the block-mode
    # target experiments, docs/targets.md)
    oracle_objective: str = "collisions"
    timing: bool = False  # exp4 (Table 1): also time one map at a time, and A*/Dijkstra/scipy on the same maps
    report: str | None = None  # write a Markdown report here (exp4: the paper's Table 1 layout)
    out: str = "eval.json"  # relative paths land in the run directory
    # Evaluate on this file instead of maps generated from data_seed: a data set (.npz) or real maps (.npy, .3dmap
    # or a directory of them; docs/maps.md). data.path / data.source name training maps and are not used here.
    maps: str | None = None
    allow_training_maps: bool = False  # evaluate even on the checkpoint's training maps (eval.json says so)


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    compute: ComputeConfig = field(default_factory=ComputeConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    imitate: ImitateConfig = field(default_factory=ImitateConfig)
    experiment_name: str = "default"
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 0  # 0: every core this process may use (a launcher job: its share; swarm_ppo/process.py)
    resume: str | None = None
    experiment: Any = None  # filled by Hydra's experiment group selection; unused at run time


def register_configs() -> None:
    cs = ConfigStore.instance()
    # The whole schema is the first default of conf/config.yaml, so every group file and override
    # merges into typed nodes in struct mode: unknown keys and wrong types are errors.
    cs.store(name="config_schema", node=Config)


def dotted_leaves(tree: dict, prefix: str = "") -> dict[str, Any]:
    """A nested dict (a config as `dataclasses.asdict` or YAML gives it) as {dotted key: leaf value}, depth
    first in the dict's order: {"env": {"moves": "paper12"}} -> {"env.moves": "paper12"}."""
    out = {}
    for key, value in tree.items():
        out.update(dotted_leaves(value, f"{prefix}{key}.") if isinstance(value, dict) else {f"{prefix}{key}": value})
    return out


def _choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{key}={value!r} is not allowed; choose one of {', '.join(allowed)}")


def _positive(key: str, value: int | float) -> None:
    if value <= 0:
        raise ConfigError(f"{key}={value} must be > 0")


MAX_SEED = 2**32 - 1  # every generator here takes 64-bit seeds; 32 bits leave room for the per-count offsets


def _check_numbers(node: Any, prefix: str = "") -> None:
    """Every float of every config group must be finite (NaN passes `> 0` and `<= 1` checks), and every
    seed (a key named `seed` or `*_seed`) must lie in 0..MAX_SEED. Walks the dataclasses, so keys added
    later are covered without being listed."""
    for f in fields(node):
        key, value = f"{prefix}{f.name}", getattr(node, f.name)
        if is_dataclass(value):
            _check_numbers(value, f"{key}.")
            continue
        for item in value if isinstance(value, list) else [value]:
            if isinstance(item, float) and not math.isfinite(item):
                raise ConfigError(f"{key}={item} must be a finite number")
        if (f.name == "seed" or f.name.endswith("_seed")) and isinstance(value, int) and \
                not 0 <= value <= MAX_SEED:
            raise ConfigError(f"{key}={value} must be in 0..{MAX_SEED}")


def start_cells(env: EnvConfig) -> int:
    """Voxels in the start box {0..k}^3 of eq. 13."""
    return (env.start_box + 1) ** 3


def validate_env(e: EnvConfig, size: list[int] | tuple[int, ...]) -> None:
    """The checks an `EnvConfig` needs on its own and with the map size; `SwarmEnv` runs them on construction,
    so a library user who builds one directly gets the same one-line errors as the command line."""
    _check_numbers(e, "env.")
    _choice("env.moves", e.moves, MOVE_SETS)
    _choice("env.obstacles", e.obstacles, OBSTACLE_MODES)
    _choice("env.obs", e.obs, OBS_MODES)
    _choice("env.starts", e.starts, START_MODES)
    _choice("env.delivered_reward", e.delivered_reward, DELIVERED_REWARDS)
    _choice("env.target", e.target, TARGETS)
    _choice("env.flow_inlet", e.flow_inlet, FLOW_INLETS)
    if e.ego_flow and e.obs != "ego":
        raise ConfigError(f"env.ego_flow=true needs env.obs=ego (got {e.obs}): it adds channels to the ego views")
    if not e.flow_strength >= 0:  # also refuses NaN
        raise ConfigError(f"env.flow_strength={e.flow_strength} must be >= 0 (0: no flow)")
    for name in ("brownian", "actuation_error"):
        if not 0 <= getattr(e, name) <= 1:
            raise ConfigError(f"env.{name}={getattr(e, name)} must be a probability in [0, 1] (0: off)")
    if e.drift_randomise and not (e.flow_strength or e.brownian or e.actuation_error):
        raise ConfigError("env.drift_randomise=true draws each episode's intensities below env.flow_strength, "
                          "env.brownian and env.actuation_error; set at least one of them above 0")
    if (e.target == "point") != (e.target_point is not None):
        raise ConfigError(f"env.target_point={e.target_point} goes with env.target=point and only with it "
                          f"(env.target={e.target})")
    if e.target_point is not None and (len(e.target_point) != 3 or
                                       not all(0 <= c < s for c, s in zip(e.target_point, size, strict=False))):
        raise ConfigError(f"env.target_point={list(e.target_point)} must be a voxel [x, y, z] of maps of size "
                          f"{list(size)}")
    _positive("env.num_particles", e.num_particles)
    if e.num_particles > MAX_PARTICLES:
        raise ConfigError(f"env.num_particles={e.num_particles} must be <= {MAX_PARTICLES}")
    if e.start_box < 0 or e.start_box >= min(size):
        raise ConfigError(f"env.start_box={e.start_box} must be in 0..{min(size) - 1} for maps of size {list(size)}")
    if e.num_particles > start_cells(e):
        raise ConfigError(f"env.num_particles={e.num_particles} exceeds the {start_cells(e)} cells of the start box "
                          f"{{0..{e.start_box}}}^3 (env.start_box={e.start_box})")
    if e.max_steps is not None:
        _positive("env.max_steps", e.max_steps)
    if not e.reward_potential >= 0 or not e.potential_collision_cost >= 0:  # also refuses NaN
        raise ConfigError(f"env.reward_potential={e.reward_potential} and env.potential_collision_cost="
                          f"{e.potential_collision_cost} must be finite and >= 0")
    if e.ego_radius < 1:
        raise ConfigError(f"env.ego_radius={e.ego_radius} must be >= 1")
    if e.obs == "ego" and e.ego_radius > max(size) - 1:
        # a larger view shows only more of the outside: its tables would grow as (2r+1)^3 for nothing
        raise ConfigError(f"env.ego_radius={e.ego_radius} exceeds what maps of size {list(size)} can show: at most "
                          f"{max(size) - 1} (a view of 2r+1 voxels then sees the whole map from any voxel)")


def validate(cfg: Config | DictConfig) -> Config:
    """Reject values that cannot work together, before any work starts. Returns a typed `Config`."""
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_object(cfg)  # type: ignore[assignment]
    _check_numbers(cfg)
    d, e, m, p = cfg.data, cfg.env, cfg.model, cfg.ppo
    if len(d.size) != 3 or min(d.size) < 2:
        raise ConfigError(f"data.size={list(d.size)} must be three map extents, each >= 2")
    if len(d.footprint) != 3 or min(d.footprint) < 1:
        raise ConfigError(f"data.footprint={list(d.footprint)} must be three box extents, each >= 1")
    if d.max_obstacles < 0:
        raise ConfigError(f"data.max_obstacles={d.max_obstacles} must be >= 0")
    if cfg.torch_threads < 0:
        raise ConfigError(f"torch_threads={cfg.torch_threads} must be >= 0 (0: every core this process may use)")
    _positive("data.min_obstacle_size", d.min_obstacle_size)
    if d.min_obstacle_size > d.max_obstacle_size:
        raise ConfigError(f"data.min_obstacle_size={d.min_obstacle_size} must be <= "
                          f"data.max_obstacle_size={d.max_obstacle_size}")
    _positive("data.num_maps", d.num_maps)
    for key in ("episodes", "dagger_episodes", "epochs", "batch_size", "oracle_budget", "learning_rate"):
        _positive(f"imitate.{key}", getattr(cfg.imitate, key))
    if p.critic_warmup_iterations < 0:
        raise ConfigError(f"ppo.critic_warmup_iterations={p.critic_warmup_iterations} must be >= 0")
    if cfg.imitate.dagger_rounds < 0:
        raise ConfigError(f"imitate.dagger_rounds={cfg.imitate.dagger_rounds} must be >= 0")
    _choice("imitate.labels", cfg.imitate.labels, IMITATION_LABELS)
    _choice("imitate.teacher", cfg.imitate.teacher, IMITATION_TEACHERS)
    if cfg.imitate.teacher != "oracle" and cfg.imitate.labels != "action":
        raise ConfigError(f"imitate.labels={cfg.imitate.labels!r} needs imitate.teacher='oracle' (the optimal set is "
                          f"the oracle's); with imitate.teacher={cfg.imitate.teacher!r} use imitate.labels=action")
    _choice("data.generator", d.generator, MAP_GENERATORS)
    voxels = d.size[0] * d.size[1] * d.size[2] if len(d.size) == 3 else 0
    if d.max_obstacle_size > voxels - 2:
        raise ConfigError(f"data.max_obstacle_size={d.max_obstacle_size} does not fit data.size={list(d.size)}: "
                          f"a blob must leave (0,0,0) and t free, so at most {voxels - 2} voxels")
    # Beyond this many objects they cannot all be disjoint: more only overlap and multiply the generator's work.
    most_obstacles = max(voxels - 2, 0) // max(d.min_obstacle_size, 1)
    if d.max_obstacles > most_obstacles:
        raise ConfigError(f"data.max_obstacles={d.max_obstacles} does not fit data.size={list(d.size)}: at most "
                          f"{most_obstacles} objects of data.min_obstacle_size={d.min_obstacle_size} voxels fit "
                          "beside (0,0,0) and t")
    if d.source and d.path:
        raise ConfigError(f"data.source={d.source!r} and data.path={d.path!r} both set; choose one map source")
    if d.generator != "blobs" and (d.source or d.path):
        raise ConfigError(f"data.generator={d.generator} generates maps, data.{'source' if d.source else 'path'} "
                          "loads them; choose one map source")
    if d.crop is not None and (len(d.crop) != 6 or min(d.crop[:3]) < 0 or min(d.crop[3:]) < 1):
        raise ConfigError(f"data.crop={list(d.crop)} must be six integers x0 y0 z0 sx sy sz, origin >= 0, extent >= 1")
    _choice("data.planner", d.planner, PLANNERS)
    _choice("data.path_cost", d.path_cost, ("moves", "octile"))
    validate_env(e, d.size)
    if e.reward_potential and e.potential_gamma != p.gamma:
        raise ConfigError(f"env.potential_gamma={e.potential_gamma} must equal ppo.gamma={p.gamma}: shaping with "
                          "another discount changes the optimal policy (Ng et al. 1999)")
    reach = 2 * (m.kernel_size - 1)
    if e.obs == "ego" and (m.kernel_size < 1 or 2 * e.ego_radius + 1 - reach < 1):
        raise ConfigError(f"model.kernel_size={m.kernel_size} does not fit env.ego_radius={e.ego_radius}: two unpadded "
                          f"convolutions need a view of more than {reach} voxels (2r+1)")
    if e.obs != "ego" and (m.kernel_size < 1 or min(d.size) - reach < 1):
        raise ConfigError(f"model.kernel_size={m.kernel_size} does not fit data.size={list(d.size)}: two unpadded "
                          f"convolutions need every extent > {reach}")
    if len(m.conv_channels) != 2 or min(m.conv_channels) < 1:
        raise ConfigError(f"model.conv_channels={list(m.conv_channels)} must be two positive channel counts")
    _choice("model.value_head", m.value_head, VALUE_HEADS)
    _positive("model.feature_dim", m.feature_dim)
    _positive("model.head_dim", m.head_dim)
    c = cfg.compute
    _choice("compute.precision", c.precision, PRECISIONS)
    if c.inference_chunk < 0:
        raise ConfigError(f"compute.inference_chunk={c.inference_chunk} must be >= 0 (0: one pass)")
    _choice("compute.rollout_storage", c.rollout_storage, ROLLOUT_STORAGE)
    if c.microbatch_size < 0:
        raise ConfigError(f"compute.microbatch_size={c.microbatch_size} must be >= 0 (0: the whole minibatch at once)")
    if c.particle_windows and e.obs == "ego":
        raise ConfigError("compute.particle_windows=true needs env.obs=paper or channels; env.obs=ego's network "
                          "already reads only the views around the particles")
    if e.target != "corner" and c.particle_windows:
        raise ConfigError(f"compute.particle_windows=true needs env.target=corner (got {e.target}): the windows "
                          "reuse each map's features, and a per-episode target is part of the observation")
    if e.target != "corner" and c.rollout_storage == "state":
        raise ConfigError(f"compute.rollout_storage=state needs env.target=corner (got {e.target}): a state of "
                          "another target renders from fields computed per episode; use compute.rollout_storage=obs")
    for key in ("total_episodes", "num_envs", "rollout_steps", "epochs", "minibatches", "learning_rate"):
        _positive(f"ppo.{key}", getattr(p, key))
    if (p.num_envs * p.rollout_steps) % p.minibatches:
        raise ConfigError(f"ppo.minibatches={p.minibatches} must divide ppo.num_envs*ppo.rollout_steps="
                          f"{p.num_envs * p.rollout_steps}")
    if not 0 <= p.gamma <= 1 or not 0 <= p.gae_lambda <= 1:
        raise ConfigError(f"ppo.gamma={p.gamma} and ppo.gae_lambda={p.gae_lambda} must lie in [0, 1]")
    if not cfg.device.startswith(("cpu", "cuda")):
        raise ConfigError(f"device={cfg.device!r} is not allowed; choose cpu or cuda[:N]")
    if cfg.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"device={cfg.device!r} but CUDA is not available here; use device=cpu")
    for key in ("clip_eps", "max_grad_norm", "value_coef"):
        _positive(f"ppo.{key}", getattr(p, key))
    if p.entropy_coef < 0:
        raise ConfigError(f"ppo.entropy_coef={p.entropy_coef} must be >= 0")
    if p.normalize_advantages and p.num_envs * p.rollout_steps // p.minibatches < 2:
        raise ConfigError("ppo.num_envs*ppo.rollout_steps/ppo.minibatches must be >= 2 to normalise advantages "
                          "(ppo.normalize_advantages=true)")
    ev = cfg.eval
    _choice("eval.controller", ev.controller, CONTROLLERS)
    if ev.controller in ("compaction", "compaction_mpc") and e.obstacles != "pass":
        raise ConfigError(f"eval.controller={ev.controller} stacks the swarm in a corner, which obstacles can prevent; "
                          f"it needs env.obstacles=pass (got {e.obstacles!r})")
    for key in ("shield", "avoid_revisits"):
        if getattr(ev, key) and ev.controller not in SHIELDED_CONTROLLERS:
            allowed = ", ".join(SHIELDED_CONTROLLERS)
            raise ConfigError(f"eval.{key}=true needs a controller that scores every action ({allowed}); "
                              f"eval.controller={ev.controller} does not")
    if p.stack_descend and e.obs != "ego":
        raise ConfigError(f"ppo.stack_descend=true hands stacks to the descent of the field the ego views show: it "
                          f"needs env.obs=ego (got env.obs={e.obs})")
    if not ev.drift_aware and ev.controller not in ("drift_descend", "drift_track"):
        raise ConfigError(f"eval.drift_aware=false ablates the drift-aware field of drift_descend and drift_track; "
                          f"eval.controller={ev.controller} reads no such field")
    if ev.stack_descend and (ev.controller != "checkpoint" or e.obs != "ego"):
        raise ConfigError("eval.stack_descend=true hands a stacked swarm from an ego policy to the descent of the "
                          f"field its views show: it needs eval.controller=checkpoint and env.obs=ego (got "
                          f"eval.controller={ev.controller}, env.obs={e.obs})")
    if not ev.hold_hand_off and not ev.stack_descend:
        raise ConfigError("eval.hold_hand_off=false ablates the hold of eval.stack_descend's hand-off: it needs "
                          "eval.stack_descend=true")
    if e.target != "corner" and ev.controller in CORNER_CONTROLLERS:
        others = ", ".join(c for c in CONTROLLERS if c not in CORNER_CONTROLLERS)
        raise ConfigError(f"eval.controller={ev.controller} steers toward the paper's corner t; with env.target="
                          f"{e.target} choose one of {others}")
    for key in ("num_maps", "num_envs", "oracle_budget", "oracle_mpc_budget"):
        _positive(f"eval.{key}", getattr(ev, key))
    _choice("eval.oracle_objective", ev.oracle_objective, ORACLE_OBJECTIVES)
    most = min(MAX_PARTICLES, start_cells(e))
    for count in ev.particles:
        if not 1 <= count <= most:
            raise ConfigError(f"eval.particles contains {count}; each count must be in 1..{most} "
                              f"(the start box {{0..{e.start_box}}}^3 has {start_cells(e)} cells)")
    if ev.data_seed == d.seed:
        raise ConfigError(f"eval.data_seed={ev.data_seed} equals data.seed: evaluation maps must be held out")
    _positive("logger.log_every_episodes", cfg.logger.log_every_episodes)
    _positive("logger.checkpoint_every_iterations", cfg.logger.checkpoint_every_iterations)
    return cfg


EGO_CHANNELS = 5  # obs=ego, per voxel of a particle's view: obstacle, outside, cost-to-go step, active, own distance
EGO_CONSTANT_CHANNELS = (3, 4)  # active and own distance are constant over a view: the network reads them once
FLOW_CHANNELS = 3  # env.ego_flow: the expected flow carry per step along x, y, z, after the five


def obs_channels(env: EnvConfig) -> int:
    """Observation channels: 1 for the paper's single grid, 3 for obstacle/count/path, 5 per view for ego (+3 with
    env.ego_flow); the grids get one more, the target voxel, when the target is not the paper's fixed corner."""
    marked = env.target != "corner" and env.obs != "ego"
    return {"paper": 1, "channels": 3, "ego": EGO_CHANNELS + FLOW_CHANNELS * env.ego_flow}[env.obs] + marked


def max_steps(env: EnvConfig, size: list[int] | tuple[int, ...]) -> int:
    """Episode length limit: n + m + l + 20 unless set (paper §3.2)."""
    return env.max_steps if env.max_steps is not None else int(sum(size)) + 20

