"""Gymnasium front end: `import swarm_ppo.gym` registers `SwarmNav-v0`.

Both classes are thin wrappers over the batched `SwarmEnv` (paper §3.2), so dynamics, rewards, start
sets and the order in which maps are visited are that code, not a copy:

- `SwarmNavEnv`: one environment (`gymnasium.make("SwarmNav-v0", **kwargs)`), a SwarmEnv with B = 1.
- `SwarmNavVectorEnv`: B environments in ONE batched SwarmEnv, no Python object per environment
  (`gymnasium.make_vec("SwarmNav-v0", num_envs=B, **kwargs)`).

Keyword arguments: every field of `DataConfig` (except `out`) and `EnvConfig`, by its name or with
its group prefix (`size` or `data_size`, `path` or `data_path`, `moves` or `env_moves`), checked by
OmegaConf's typed merge and `config.validate` (`target="random"` moves the target, docs/targets.md); plus
`maps` (a MapSet to use instead of generating or loading one), `device` and `render_mode`. Every info holds
`target_voxel`, the episode's target.

SwarmEnv resets a finished environment in place during `step`. The single env returns the episode's
last observation from that step and hands out the next episode's first one on `reset()`; stepping on
without `reset()` continues that next episode (the map cursor and start-set generator advance exactly
as in SwarmEnv). The vector env uses gymnasium's `AutoresetMode.SAME_STEP`: the observation of a
finished environment is already the next episode's first; the last one is in `infos["final_obs"]`
and that step's info in `infos["final_info"]`, each with its `_final_obs` / `_final_info` mask.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from swarm_ppo.core.cli import describe
from swarm_ppo.core.config import Config, ConfigError, DataConfig, EnvConfig, validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps import dataset
from swarm_ppo.maps.dataset import MapSet, training_maps

ENV_ID = "SwarmNav-v0"
TERMS = ("target", "on_path", "collisions", "distance")  # eq. 8 terms a, b, c, d summed over particles
_GROUPS = {"data": DataConfig, "env": EnvConfig}
_SKIPPED = {"out", "overwrite"}  # how the `generate` command writes; an environment writes no data set
# keyword -> (group, field); bare names are unambiguous because the two groups share no field name
KEYS = {alias: (group, f.name) for group, cls in _GROUPS.items() for f in fields(cls) if f.name not in _SKIPPED
        for alias in (f.name, f"{group}_{f.name}")}


def make_config(device: str | torch.device = "cpu", **kwargs: Any) -> Config:
    """A validated `Config` whose data and env groups take the keyword arguments (see module doc), on
    `device` (checked like the `device` key: cuda needs a CUDA build and a GPU)."""
    groups: dict[str, Any] = {"data": {}, "env": {}, "device": str(device)}
    for key, value in kwargs.items():
        if key not in KEYS:
            allowed = {g: ", ".join(name for alias, (group, name) in KEYS.items() if group == g and alias == name)
                       for g in _GROUPS}
            raise ConfigError(f"{ENV_ID}: unknown keyword argument {key!r}; allowed: data keys {allowed['data']}; "
                              f"env keys {allowed['env']} (each also as data_<key> / env_<key>); maps, device, "
                              "render_mode, and num_envs for the vector env")
        group, name = KEYS[key]
        if name in groups[group]:
            raise ConfigError(f"{ENV_ID}: {group}.{name} is given twice ({name} and {group}_{name})")
        groups[group][name] = value
    try:
        return validate(OmegaConf.merge(OmegaConf.structured(Config), groups))
    except OmegaConfBaseException as exc:  # a wrong type: one line naming the key
        raise ConfigError(f"{ENV_ID}: {describe(exc)}") from None


def _build(maps: MapSet | None, device: str | torch.device, kwargs: dict[str, Any]) -> tuple[Config, MapSet]:
    config = make_config(device, **kwargs)
    if maps is None:
        return config, training_maps(config)  # the file data.path, or maps generated from data.seed, as in training
    if config.data.path:
        raise ConfigError(f"{ENV_ID}: give maps or data_path, not both")
    dataset.check_compatible(maps, config.data, config.env, "maps")
    return config, maps


def _observation_space(swarm: SwarmEnv) -> spaces.Box:
    """uint8 (C, X, Y, Z) with the tightest bounds of `SwarmEnv.observe`'s encoding; for env.obs=ego float32
    (P, C, k, k, k) views with each channel's bounds."""
    if swarm.cfg.obs == "ego":
        low = [0, 0, -3, 0, 0] + [-1] * 3 * swarm.cfg.ego_flow  # env.ego_flow: a carry per axis in [-1, 1]
        # the largest D(p) / max_steps on these maps; for random targets a bound over all targets: a cheapest
        # plan visits each voxel at most once, at 1 + w per move (unreachable voxels get at most that too)
        most = swarm.voxels * (1 + swarm.cfg.potential_collision_cost) if swarm.per_episode else \
            float(swarm.cost_flat.max())
        own = most / swarm.max_steps
        high = [1, 1, 3, 1, own] + [1] * 3 * swarm.cfg.ego_flow
        low, high = (np.array(b, dtype=np.float32)[None, :, None, None, None] for b in (low, high))
        return spaces.Box(np.broadcast_to(low, swarm.obs_shape), np.broadcast_to(high, swarm.obs_shape),
                          dtype=np.float32)
    p = swarm.num_particles
    high = [1 + 2 * p] if swarm.cfg.obs == "paper" else [1, p, 1]
    high = np.array(high + [1] * (swarm.obs_channels - len(high)), dtype=np.uint8)  # per channel; 1: the target
    high = np.broadcast_to(high[:, None, None, None], swarm.obs_shape)
    return spaces.Box(0, high, dtype=np.uint8)


def _check_render(render_mode: str | None, config: Config) -> None:
    if render_mode and config.env.obs == "ego":
        raise ValueError("render_mode='rgb_array' draws the particles from the map grids; env.obs=ego views "
                         "cannot be drawn (use python -m swarm_ppo.plot)")


def _check_options(options: dict | None) -> None:
    if options:
        raise ValueError(f"{ENV_ID}: reset options are not supported, got {sorted(options)}")


def _seed_swarm(swarm: SwarmEnv, seed: int | None, np_random: np.random.Generator) -> None:
    # gymnasium seeds np_random; the start sets come from SwarmEnv's torch generator, which takes the
    # same seed so that reset(seed=s) replays SwarmEnv(..., seed=s), random targets included. No seed: draw one
    # from np_random.
    swarm.seed = int(np_random.integers(2**63)) if seed is None else seed
    swarm.generator.manual_seed(swarm.seed)


class SwarmNavEnv(gymnasium.Env):
    """One swarm environment: observations (C, X, Y, Z) uint8, Discrete(|A|) actions (paper §3.2)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, maps: MapSet | None = None, device: str = "cpu",
                 **kwargs: Any):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r}; choose one of {self.metadata['render_modes']} or None")
        self.config, self.maps = _build(maps, device, kwargs)
        _check_render(render_mode, self.config)
        self.swarm = SwarmEnv(self.config.env, self.maps, num_envs=1, device=device)
        self.observation_space = _observation_space(self.swarm)
        self.action_space = spaces.Discrete(self.swarm.num_actions)
        self.render_mode = render_mode
        self._started = False
        self._next_obs: torch.Tensor | None = None  # first observation of the episode SwarmEnv began in place
        self._shown: tuple[np.ndarray, int] | None = None  # last observation handed out and its map, for render

    def _emit(self, obs: torch.Tensor, map_index: int) -> np.ndarray:
        out = obs.cpu().numpy().copy()
        self._shown = (out.copy(), map_index)
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        _check_options(options)
        swarm = self.swarm
        if seed is not None or not self._started:
            _seed_swarm(swarm, seed, self.np_random)
            obs = swarm.reset()[0]  # back to map 0, as SwarmEnv.reset
            self._started = True
        elif self._next_obs is not None:
            obs = self._next_obs
        else:  # mid-episode: move on to the next map, as SwarmEnv does when an episode ends
            swarm.start_episodes(torch.zeros(1, dtype=torch.long, device=swarm.device))
            obs = swarm.observe(swarm.positions, swarm.map_index)[0]
        self._next_obs = None
        map_index = int(swarm.map_index[0])
        return self._emit(obs, map_index), {"map_index": map_index, "target_voxel": swarm.target[0].tolist()}

    def step(self, action):
        if not self._started:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        map_index, target = int(self.swarm.map_index[0]), self.swarm.target[0].tolist()
        obs, reward, terminated, truncated, info = self.swarm.step(
            torch.tensor([int(action)], dtype=torch.long, device=self.swarm.device))
        done = len(info.done_index) > 0
        self._next_obs = obs[0] if done else None
        out = self._emit(info.final_obs[0] if done else obs[0], map_index)
        step_info = {name: getattr(info, name)[0].item() for name in TERMS}
        step_info.update(delivered=int(info.delivered[0]), map_index=map_index, target_voxel=target)
        return out, reward[0].item(), bool(terminated[0]), bool(truncated[0]), step_info

    def render(self):
        if not _can_render(self):
            return None
        obs, map_index = self._shown
        return render_frame(obs, self.maps, map_index, self.config.env)


def _can_render(env) -> bool:
    """Gymnasium's contract: warn without a render mode, refuse before the first reset."""
    if env.render_mode is None:
        gymnasium.logger.warn("render() needs render_mode='rgb_array' at creation")
        return False
    if env._shown is None:
        raise gymnasium.error.ResetNeeded("call reset() before render()")
    return True


class SwarmNavVectorEnv(VectorEnv):
    """B swarm environments stepped as one batched SwarmEnv; autoreset mode SAME_STEP."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, maps: MapSet | None = None,
                 device: str = "cpu", **kwargs: Any):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r}; choose one of {self.metadata['render_modes']} or None")
        if num_envs < 1:
            raise ConfigError(f"{ENV_ID}: num_envs={num_envs} must be >= 1")
        self.config, self.maps = _build(maps, device, kwargs)
        _check_render(render_mode, self.config)
        self.swarm = SwarmEnv(self.config.env, self.maps, num_envs=num_envs, device=device)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.single_observation_space = _observation_space(self.swarm)
        self.single_action_space = spaces.Discrete(self.swarm.num_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._started = False
        self._shown: tuple[np.ndarray, np.ndarray] | None = None  # (B, C, X, Y, Z) obs and (B,) maps, for render

    def _maps(self) -> np.ndarray:
        # a copy: on the CPU .numpy() shares memory with map_index, which SwarmEnv updates in place on resets
        return self.swarm.map_index.cpu().numpy().copy()

    def _targets(self) -> np.ndarray:
        return self.swarm.target.cpu().numpy().copy()  # (B, 3) each episode's target voxel

    def _emit(self, obs: torch.Tensor) -> np.ndarray:
        out = obs.cpu().numpy().copy()
        self._shown = (out.copy(), self._maps())
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Every environment starts on the maps 0..B-1 again; a seed also reseeds the start sets."""
        super().reset(seed=seed)
        _check_options(options)
        if seed is not None or not self._started:
            _seed_swarm(self.swarm, seed, self.np_random)
            self._started = True
        obs = self.swarm.reset()
        return self._emit(obs), {"map_index": self._maps(), "target_voxel": self._targets()}

    def step(self, actions):
        if not self._started:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(actions)
        if (actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer)
                or not self.action_space.contains(actions.astype(np.int64))):
            raise ValueError(f"actions must be {self.num_envs} integers in [0, {self.single_action_space.n}), "
                             f"got {actions!r}")
        finished_maps, finished_targets = self._maps(), self._targets()
        obs, reward, terminated, truncated, info = self.swarm.step(
            torch.as_tensor(actions, dtype=torch.long, device=self.swarm.device))
        # Every environment's reward terms of this step, also for those that finished and were reset.
        infos: dict[str, Any] = {name: getattr(info, name).cpu().numpy() for name in (*TERMS, "delivered")}
        infos["map_index"], infos["target_voxel"] = self._maps(), self._targets()
        done = info.done_index.cpu().numpy()
        if len(done):
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[done] = True
            final_obs = np.full(self.num_envs, None, dtype=object)  # gymnasium's layout: one array per env
            for i, o in zip(done, info.final_obs.cpu().numpy(), strict=True):
                final_obs[i] = o
            final_info = {key: np.where(mask, infos[key], 0) for key in (*TERMS, "delivered")}
            final_info["map_index"] = np.where(mask, finished_maps, 0)
            final_info["target_voxel"] = np.where(mask[:, None], finished_targets, 0)
            final_info.update({f"_{key}": mask.copy() for key in list(final_info)})
            infos.update(final_obs=final_obs, _final_obs=mask, final_info=final_info, _final_info=mask.copy())
        return (self._emit(obs), reward.cpu().numpy(), terminated.cpu().numpy(), truncated.cpu().numpy(), infos)

    def render(self):
        """One RGB frame per environment (matplotlib draws each: slow for many environments)."""
        if not _can_render(self):
            return None
        obs, maps = self._shown
        return tuple(render_frame(o, self.maps, int(m), self.config.env) for o, m in zip(obs, maps, strict=True))


def render_frame(obs: np.ndarray, maps: MapSet, map_index: int, env: EnvConfig) -> np.ndarray:
    """(H, W, 3) uint8 3D view of one observation: the scene of `plot.draw_map` (obstacles, the optimal path
    and t, or the target the observation marks) and the particles, each voxel's dot sized by how many stand in
    it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from swarm_ppo.figures.plot import draw_map

    obstacles = maps.obstacles[map_index]
    counts = obs[1] if env.obs == "channels" else obs[0] // 2  # paper encoding: obstacle 1 + 2 per particle
    occupied = np.argwhere(counts)
    if env.target == "corner":
        target, path = np.array(obstacles.shape) - 1, maps.paths[map_index, : maps.path_lengths[map_index]]
    else:  # the last channel marks it; b(s) of another target is a set of voxels, not one path to draw
        target, path = np.argwhere(obs[-1])[0], np.zeros((0, 3), dtype=np.int64)
    fig = Figure(figsize=(4.8, 4.8), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    draw_map(ax, obstacles, path, target)
    ax.scatter(*occupied.T, s=60 * counts[tuple(occupied.T)], color="tab:green", edgecolors="darkgreen",
               depthshade=False)
    ax.set_title(f"map {map_index}: {int(counts[tuple(target)])}/{int(counts.sum())} particles on the target")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


if ENV_ID not in gymnasium.registry:  # a re-import must not re-register (gymnasium warns on overrides)
    # string entry points keep the spec serialisable (EnvSpec.to_json) and picklable for AsyncVectorEnv
    gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:SwarmNavEnv",
                       vector_entry_point=f"{__name__}:SwarmNavVectorEnv")
