"""3D episode figures as in the paper's Figures 5, 6 and 11: obstacle voxels, the optimal single-particle
path (red) to the target t, and each particle's trajectory (green) from its start.

`python -m swarm_ppo.plot --checkpoint RUN --map-index 3 --out fig.png [--gif]` runs one episode of a
trained policy on one held-out map and draws it; the maps and start sets are those of
`python -m swarm_ppo.evaluate` for the checkpoint's own data/env settings, so map i here is episode i
there. `--controller corner --experiment exp1` draws a baseline controller instead. Trailing
`KEY=VALUE` arguments override config keys (e.g. `env.num_particles=5`). `--html FILE` writes the interactive
viewer (`figures/viewer.py`), and `--compare oracle` adds a baseline's episode on the same map and start set to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from swarm_ppo.core.atomic import atomic_write
from swarm_ppo.core.config import CONTROLLERS, SHIELDED_CONTROLLERS, Config, EnvConfig, validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.factory import make_controller
from swarm_ppo.maps.dataset import MapSet, training_maps

BASELINES = tuple(c for c in CONTROLLERS if c != "checkpoint")  # what --compare takes
OBSTACLE_FACE = (0.35, 0.45, 0.6, 0.22)  # semi-transparent, so paths behind obstacles stay visible
OBSTACLE_EDGE = (0.2, 0.25, 0.35, 0.45)
LUMEN_FACE = (0.85, 0.55, 0.55, 0.10)  # a vessel's free voxels, faint: the flow and the particles inside show
LUMEN_EDGE = (0.6, 0.3, 0.3, 0.15)


@dataclass
class Episode:
    """One episode on one map, as recorded by `rollout_trajectory`."""

    map_index: int
    obstacles: np.ndarray  # (X, Y, Z) bool
    path: np.ndarray  # (L, 3) optimal single-particle path (0,0,0) -> t; empty for other targets
    positions: np.ndarray  # (T+1, P, 3) voxels at the start and after each of the T steps
    actions: np.ndarray  # (T,)
    collisions: np.ndarray  # (T,) c(s) summed over the particles, per step
    rewards: np.ndarray  # (T,)
    reached_all: bool  # terminated: every particle was delivered to t
    target: np.ndarray  # (3,) the target voxel, t unless env.target says otherwise
    hits: np.ndarray  # (T, P) bool: which particles collided at each step (c(s) per particle; sums to collisions)
    flow: np.ndarray | None = None  # (X, Y, Z, 3) with env.flow_strength: each voxel's expected flow carry per step

    @property
    def steps(self) -> int:
        return len(self.actions)


def rollout_trajectory(source: SwarmEnv | MapSet, controller, map_index: int = 0,
                       env_cfg: EnvConfig | None = None, seed: int = 0) -> Episode:
    """Run one episode on map `map_index` from its data-set start set, until the first done.

    `source` is a MapSet (then `env_cfg` is required) or a SwarmEnv whose maps, config and device are
    reused. `controller(env, obs) -> actions (1,)` sees a one-map environment (`env.maps` holds just
    this map), so controllers that plan on `env.maps` work unchanged. With env.target=random the target is
    the one `evaluate` meets on that map with the env seed `seed` (its episode number is the map's index).
    """
    if isinstance(source, SwarmEnv):
        maps, env_cfg, device = source.maps, env_cfg or source.cfg, source.device
    else:
        maps, device = source, torch.device("cpu")
    if env_cfg is None:
        raise TypeError("rollout_trajectory(maps, ...) needs env_cfg")
    if not 0 <= map_index < maps.num_maps:
        raise ValueError(f"map index {map_index} is out of range: the maps hold {maps.num_maps} "
                         f"(0..{maps.num_maps - 1})")
    if maps.starts.shape[1] < env_cfg.num_particles:
        raise ValueError(f"the maps' start sets hold {maps.starts.shape[1]} particles but env.num_particles="
                         f"{env_cfg.num_particles}; see evaluate.with_start_sets")
    one_map = maps.subset(slice(map_index, map_index + 1))
    env = SwarmEnv(dataclasses.replace(env_cfg, starts="dataset"), one_map, 1, device, seed=seed)
    obs = env.reset(first_episode=map_index)
    target = env.target[0].cpu().numpy().copy()
    positions, actions, collisions, rewards, hits = [env.positions[0].clone()], [], [], [], []
    while True:
        action = controller(env, obs)
        before, delivered, on_map = env.positions.clone(), env.delivered.clone(), env.map_index.clone()
        obs, reward, terminated, _, info = env.step(action)
        # which particles this step made collide, by the env's own movement rule under the move the field applied
        # (env.actuation_error may apply another than the one commanded; `step` returns only the sum)
        _, hit = env.successors(before, on_map, env.moves[info.applied][:, None, :])
        hits.append(hit[0] & ~delivered[0])
        actions.append(action[0])
        collisions.append(info.collisions[0])
        rewards.append(reward[0])
        if len(info.done_index):
            positions.append(info.final_positions[0])  # `step` has already reset the env in place
            break
        positions.append(env.positions[0].clone())
    path = one_map.paths[0, : one_map.path_lengths[0]].astype(np.int64) if env_cfg.target == "corner" else \
        np.zeros((0, 3), dtype=np.int64)  # b(s) of another target is a set of voxels, not one path
    drift = env.perturbations
    flow = drift.expected_carry()[0].view(*env.size, 3).cpu().numpy() if drift is not None and drift.flow else None
    return Episode(map_index, one_map.obstacles[0], path, torch.stack(positions).cpu().numpy(),
                   torch.stack(actions).cpu().numpy(), torch.stack(collisions).cpu().numpy(),
                   torch.stack(rewards).cpu().numpy(), bool(terminated[0]), target, torch.stack(hits).cpu().numpy(),
                   flow)


# ---------------------------------------------------------------------------------------------- drawing
def particle_colors(num_particles: int) -> np.ndarray:
    from matplotlib import colormaps

    return colormaps["Greens"](np.linspace(0.55, 0.95, num_particles))  # greens, told apart by shade


def _summary(episode: Episode, upto: int | None = None) -> str:
    """Panel title: the outcome of the episode, or its progress after `upto` steps."""
    t = episode.steps if upto is None else upto
    collisions = int(episode.collisions[:t].sum())
    counted = f"{collisions} collision{'' if collisions == 1 else 's'}"
    head = f"map {episode.map_index}, {episode.positions.shape[1]} particles"
    if upto is not None:
        return f"{head}: step {t} of {episode.steps}, {counted} so far"
    if episode.reached_all:
        return f"{head}: all delivered in {t} steps, {counted}"
    delivered = int((episode.positions[-1] == episode.target).all(-1).sum())
    return f"{head}: {delivered} delivered at the time limit ({t} steps), {counted}"


def draw_map(ax, obstacles: np.ndarray, path: np.ndarray, target: np.ndarray | None = None) -> bool:
    """The scene under every figure (episodes here, `gym` render frames): obstacle voxels (X, Y, Z), the
    optimal single-particle path (L, 3) in red and the target (3,) (default t), on equal-aspect axes. Voxel
    (i, j, k) is drawn around the point (i, j, k), so particles and paths are plotted at their integer
    coordinates. A map more solid than free (a vessel network in tissue) is drawn inverted: its free voxels,
    the lumen, since the solid around them would hide everything inside. Returns whether it was inverted."""
    from matplotlib.ticker import MaxNLocator

    size = np.array(obstacles.shape)
    # Draw in a fixed order rather than by depth: mplot3d sorts whole artists by their mean depth, which
    # would hide trajectories behind cubes they pass in front of. The translucent cubes go first.
    ax.computed_zorder = False
    corners = np.indices(size + 1) - 0.5
    inverted = bool(obstacles.mean() > 0.5)
    if inverted:
        ax.voxels(*corners, ~obstacles, facecolors=LUMEN_FACE, edgecolor=LUMEN_EDGE, linewidth=0.2)
    else:
        ax.voxels(*corners, obstacles, facecolors=OBSTACLE_FACE, edgecolor=OBSTACLE_EDGE, linewidth=0.4)
    # wider than the trajectories, so that a particle on the optimal path leaves it visible as an outline
    ax.plot(*path.T, color="red", lw=4.5, alpha=0.85, marker="o", ms=3)
    ax.scatter(*(size - 1 if target is None else target), s=260, color="red", edgecolors="darkred", depthshade=False)
    ax.set(xlim=(-0.5, size[0] - 0.5), ylim=(-0.5, size[1] - 0.5), zlim=(-0.5, size[2] - 0.5),
           xlabel="x", ylabel="y", zlabel="z")
    ax.set_box_aspect(tuple(size))  # equal aspect: one voxel is a cube
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(6, integer=True))
    ax.view_init(elev=22, azim=-58)
    return inverted


FLOW_COLOR = "steelblue"


def thinned_flow(flow: np.ndarray | None, most: int) -> tuple[np.ndarray, np.ndarray]:
    """The voxels (M, 3) and expected carries (M, 3) of at most `most` of the moving voxels of a flow field
    (X, Y, Z, 3), the grid thinned evenly per axis; empty without a field."""
    if flow is None:
        return np.zeros((0, 3), dtype=int), np.zeros((0, 3))
    moving = np.argwhere(np.abs(flow).sum(-1) > 0)  # (M, 3)
    every = max(1, int(np.ceil((len(moving) / most) ** (1 / 3))))
    shown = moving[(moving % every == 0).all(1)]
    return shown, flow[tuple(shown.T)]


def draw_flow(ax, flow: np.ndarray, most: int = 600) -> None:
    """The flow field (X, Y, Z, 3) as arrows of its expected carry per step (the carry probability times the offset it
    carries to: an arrow of length 1 carries every step), at most `most` of the moving voxels, evenly spread."""
    shown, arrows = thinned_flow(flow, most)
    ax.quiver(*shown.T, *arrows.T, length=0.9, normalize=False, color=FLOW_COLOR, linewidth=0.8, alpha=0.7)


def draw_episode(ax, episode: Episode, upto: int | None = None, legend: bool = True) -> None:
    """Draw on a 3D axes; `upto` = number of steps shown (default all)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    inverted = draw_map(ax, episode.obstacles, episode.path, episode.target)
    if episode.flow is not None:
        draw_flow(ax, episode.flow)
    shown = episode.positions[: (episode.steps if upto is None else upto) + 1]  # (t+1, P, 3)
    colors = particle_colors(shown.shape[1])
    ax.add_collection3d(Line3DCollection(shown.transpose(1, 0, 2), colors=colors, linewidths=2))
    ax.scatter(*shown.reshape(-1, 3).T, s=9, color=np.tile(colors, (len(shown), 1)), depthshade=False)
    # With env.obstacles=pass a particle standing in an obstacle voxel is a collision (c(s), eq. 11).
    hits = shown[1:][episode.obstacles[tuple(shown[1:].transpose(2, 0, 1))]]  # (H, 3)
    ax.plot(*hits.T, ls="", marker="X", ms=8, color="darkorange", mec="black", mew=0.5)
    ax.scatter(*shown[0].T, s=110, color=colors, edgecolors="darkgreen", depthshade=False)
    ax.plot(*shown[-1].T, ls="", marker="o", ms=6, mfc="white", mec="darkgreen", mew=1.5)
    if legend:
        path = [Line2D([], [], color="red", lw=4, alpha=0.85, label="optimal path")] if len(episode.path) else []
        scene = Patch(facecolor=LUMEN_FACE, edgecolor=LUMEN_EDGE, label="free voxels (the solid is not drawn)") \
            if inverted else Patch(facecolor=OBSTACLE_FACE, edgecolor=OBSTACLE_EDGE, label="obstacle")
        handles = [scene, *path,
                   Line2D([], [], ls="", marker="o", ms=11, color="red", label="target"),
                   Line2D([], [], color=colors[-1], lw=2, label="particle trajectories"),
                   Line2D([], [], ls="", marker="o", ms=9, color=colors[0], mec="darkgreen", label="start"),
                   Line2D([], [], ls="", marker="o", ms=6, mfc="white", mec="darkgreen", label="last position"),
                   Line2D([], [], ls="", marker="X", ms=8, color="darkorange", mec="black", mew=0.5,
                          label="particle in an obstacle")]
        if episode.flow is not None:
            handles.append(Line2D([], [], color=FLOW_COLOR, lw=1.5, label="flow: expected carry per step"))
        ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    ax.set_title(_summary(episode, upto), fontsize=9)


def episode_figure(episodes: Episode | list[Episode], label: str = ""):
    """A matplotlib Figure with one 3D panel per episode (no pyplot: safe in scripts and notebooks)."""
    from matplotlib.figure import Figure

    episodes = [episodes] if isinstance(episodes, Episode) else episodes
    fig = Figure(figsize=(5.6 * len(episodes), 5.8), layout="constrained")
    for i, episode in enumerate(episodes):
        draw_episode(fig.add_subplot(1, len(episodes), i + 1, projection="3d"), episode, legend=i == 0)
    if label:  # a policy under every decision-time rule is a long label: wrapped to the figure's width
        fig.suptitle(textwrap.fill(label, 60 * len(episodes)))
    return fig


def plot_episode(episodes: Episode | list[Episode], out: str | Path, label: str = "", dpi: int = 110) -> Path:
    """Write the PNG atomically; returns its path."""
    fig = episode_figure(episodes, label)
    with atomic_write(out) as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    return Path(out)


def animate_episode(episode: Episode, out: str | Path, label: str = "", fps: int = 4, dpi: int = 64) -> Path:
    """An animated GIF, one frame per step (plus the start), written atomically; returns its path."""
    from matplotlib.animation import PillowWriter
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.6, 5.8), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    if label:
        fig.suptitle(textwrap.fill(label, 60))
    writer = PillowWriter(fps=fps)
    out = Path(out)
    # PillowWriter saves by file name and picks the format from its suffix: render into a temporary
    # .gif, then move the bytes into place atomically.
    with tempfile.TemporaryDirectory() as tmp:
        frames = Path(tmp) / "episode.gif"
        with writer.saving(fig, str(frames), dpi):
            for t in range(episode.steps + 1):
                ax.cla()  # simpler than updating every 3D artist in place, and the few voxels redraw fast
                draw_episode(ax, episode, upto=t if t < episode.steps else None)
                writer.grab_frame()
        with atomic_write(out) as fh:
            fh.write(frames.read_bytes())
    return out


# ---------------------------------------------------------------------------------------------- setup
def run_config(checkpoint: str | Path | None = None, controller: str | None = None, experiment: str | None = None,
               greedy: bool = False, overrides: tuple[str, ...] | list[str] = ()) -> Config:
    """The validated config of a figure: a checkpoint's own saved config (its maps, swarm and network),
    or `experiment` composed by Hydra for another controller; `overrides` are `KEY=VALUE` strings."""
    from omegaconf import OmegaConf

    from swarm_ppo.learn import checkpoint as ckpt

    controller = controller or ("checkpoint" if checkpoint else None)
    if controller is None:
        raise ValueError("give a checkpoint (run directory or .pt file) or a controller name")
    if controller == "checkpoint":
        if checkpoint is None:
            raise ValueError("controller=checkpoint needs a checkpoint (run directory or .pt file)")
        if experiment:
            raise ValueError("a checkpoint brings its own config; an experiment is only for other controllers")
        path = ckpt.resolve(checkpoint)
        config = validate(OmegaConf.merge(OmegaConf.structured(Config), ckpt.saved_config(ckpt.load(path)),
                                          OmegaConf.from_dotlist(list(overrides))))
        config.eval = dataclasses.replace(config.eval, controller="checkpoint", checkpoint=str(path), greedy=greedy)
        return config
    if checkpoint is not None:
        raise ValueError(f"a checkpoint is only for controller=checkpoint, not {controller!r}")
    from swarm_ppo.core.cli import compose_config

    return compose_config([*([f"experiment={experiment}"] if experiment else []), f"eval.controller={controller}",
                           *overrides])


def episode_maps(config: Config, which: str = "heldout") -> MapSet:
    """The maps of a figure with one start set of `env.num_particles` per map: `heldout` = the maps of
    `swarm_ppo.evaluate` (`eval.num_maps` from `eval.data_seed`), `train` = the training data set."""
    from swarm_ppo.evaluation.evaluate import held_out_maps, with_start_sets

    count = config.env.num_particles
    if which == "heldout":
        maps, seed = held_out_maps(config, [count]), config.eval.data_seed
    elif which == "train":
        maps, seed = training_maps(config), config.data.seed
    else:
        raise ValueError(f"maps={which!r} is not allowed; choose heldout or train")
    return with_start_sets(maps, config.env, count, seed)


def controller_label(config: Config) -> str:
    ev = config.eval
    shield = (", shielded" if ev.shield else "") + (", no revisits" if ev.avoid_revisits else "") + \
        (", stacks descend" if ev.stack_descend else "")
    if ev.controller != "checkpoint":
        return f"controller {ev.controller}{shield}"
    path = Path(ev.checkpoint)
    # a run's checkpoints/FILE, an exported RUN/policy.pt (nav_runs.sh's layout), or a named file such as nav5.pt
    run = path.parent.parent.name if path.parent.name == "checkpoints" else \
        path.parent.name if path.stem == "policy" else path.stem
    return f"policy {run} ({'greedy' if ev.greedy else 'sampled'} actions{shield})"


# ---------------------------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


def compare_config(config: Config, controller: str) -> Config:
    """`config` with the baseline `controller` on the same maps, swarm and seed (`--compare`): it keeps the
    decision-time rules that this controller takes (the shield and no revisits: `descend`) and drops the rest."""
    ev = config.eval
    scores = controller in SHIELDED_CONTROLLERS
    return validate(dataclasses.replace(config, eval=dataclasses.replace(
        ev, controller=controller, checkpoint=None, shield=ev.shield and scores,
        avoid_revisits=ev.avoid_revisits and scores, stack_descend=False)))


def main(argv: list[str] | None = None) -> None:
    parser = _Parser(prog="python -m swarm_ppo.plot",
                     description="Draw one episode of a controller in 3D (PNG, GIF, interactive HTML viewer).")
    parser.add_argument("--checkpoint", help="run directory or checkpoint file (controller=checkpoint)")
    parser.add_argument("--controller", choices=CONTROLLERS, help="default: checkpoint when --checkpoint is given")
    parser.add_argument("--experiment", help="experiment config for a controller other than checkpoint, e.g. exp1")
    parser.add_argument("--greedy", action="store_true", help="argmax actions instead of sampled ones")
    parser.add_argument("--map-index", type=int, default=0)
    parser.add_argument("--maps", choices=("heldout", "train"), default="heldout")
    parser.add_argument("--seed", type=int, help="torch seed for sampled actions (default: the config's seed)")
    parser.add_argument("--out", help="PNG file to write")
    parser.add_argument("--gif", action="store_true", help="also write an animation beside --out (same name, .gif)")
    parser.add_argument("--fps", type=int, default=4)
    parser.add_argument("--html", help="interactive 3D viewer to write: one self-contained HTML file")
    parser.add_argument("--compare", action="append", default=[], choices=BASELINES, metavar="CONTROLLER",
                        help="in the viewer, also this baseline on the same map and start set (repeatable); "
                             f"one of {', '.join(BASELINES)}")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. env.num_particles=5")
    args = parser.parse_args(argv)
    out, page = (Path(args.out) if args.out else None), (Path(args.html) if args.html else None)
    if out is None and page is None:
        parser.error("give --out FILE.png, --html FILE.html or both")
    if out is not None and out.suffix.lower() != ".png":
        parser.error(f"--out {out}: must end in .png")
    if page is not None and page.suffix.lower() not in (".html", ".htm"):
        parser.error(f"--html {page}: must end in .html")
    if args.gif and out is None:
        parser.error("--gif writes the animation beside --out FILE.png; give --out")
    if args.compare and page is None:
        parser.error(f"--compare {args.compare[0]}: the comparison is drawn in the viewer; give --html FILE.html")
    if args.fps < 1:
        parser.error(f"--fps {args.fps}: must be >= 1")

    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from swarm_ppo.core.cli import describe
    from swarm_ppo.figures import viewer

    try:
        config = run_config(args.checkpoint, args.controller, args.experiment, args.greedy, args.overrides)
        configs = [config, *(compare_config(config, name) for name in args.compare)]
        controllers = [make_controller(c) for c in configs]
        maps = episode_maps(config, args.maps)
        if page is not None:
            try:
                viewer.check_map_size(maps.size)
            except ValueError as exc:
                raise ValueError(f"--html {page}: {exc}") from None
        episodes = []
        for cfg, controller in zip(configs, controllers, strict=True):  # each meets the same torch seed
            torch.manual_seed(config.seed if args.seed is None else args.seed)
            episodes.append(rollout_trajectory(maps, controller, args.map_index, cfg.env, cfg.seed))
    except (ValueError, HydraException, OmegaConfBaseException) as exc:  # config, checkpoint, data set, map index
        print(f"error: {describe(exc)}", file=sys.stderr)
        sys.exit(2)
    labels = [controller_label(c) for c in configs]
    writes = []  # (flag, file, write): the viewer is built before any file is written
    if out is not None:
        gif = out.with_suffix(".gif")
        writes.append(("--out", out, lambda: plot_episode(episodes[0], out, labels[0])))
        if args.gif:
            writes.append(("--out", gif, lambda: animate_episode(episodes[0], gif, labels[0], args.fps)))
    if page is not None:
        from swarm_ppo.evaluation.evaluate import setting_name

        where = setting_name(config, maps) if args.maps == "heldout" else "training maps"
        html = viewer.viewer_page(list(zip(labels, episodes, strict=True)), config.env,
                                  f"{where}, map {args.map_index}, {config.env.num_particles} particles")
        writes.append(("--html", page, lambda: html.write(page)))
    for flag, file, write in writes:
        try:
            print(write())
        except OSError as exc:  # an unwritable file: one line naming it, not a traceback
            print(f"error: {flag} {file}: {exc}", file=sys.stderr)
            sys.exit(2)


if __name__ == "__main__":
    main()
