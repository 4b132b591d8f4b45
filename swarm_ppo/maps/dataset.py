"""Map data sets (paper §2): obstacle grids, optimal single-particle paths and start sets, in one file.

A data set file is a NumPy .npz archive (no pickles) holding the arrays below and a JSON header with
the format name, version, the generator parameters, the seed and a SHA-256 of the arrays, so that a
wrong, truncated, corrupted or foreign file is rejected with a message that says which and why.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from swarm_ppo.core.atomic import atomic_write, strict_json
from swarm_ppo.core.config import (
    MIXED_GENERATORS,
    Config,
    ConfigError,
    DataConfig,
    DatasetError,
    EnvConfig,
    start_cells,
)
from swarm_ppo.core.moves import move_set
from swarm_ppo.maps import volumes
from swarm_ppo.maps.blobs import random_obstacles
from swarm_ppo.maps.starts import draw_start_sets, free_box_cells
from swarm_ppo.maps.targets import start_reach, usable_maps
from swarm_ppo.planning.pathfinding import shortest_path, walkable_mask

FORMAT = "swarm_ppo.mapset"
VERSION = 1
_ARRAYS = ("obstacles", "paths", "path_lengths", "starts")
MAX_ROUNDS = 1000  # resampling rounds before generation gives up
PROGRESS_DELAY_S = 1.0  # the progress bar appears once generation has run this long: quick sets stay quiet


@dataclass
class MapSet:
    obstacles: np.ndarray  # (N, X, Y, Z) bool
    paths: np.ndarray  # (N, L, 3) int16 optimal path voxels (0,0,0)..t, padded with -1 past path_lengths
    path_lengths: np.ndarray  # (N,) int32 voxels on each path (moves + 1)
    starts: np.ndarray  # (N, P, 3) int16 one start set per map, for fixed-start evaluation
    meta: dict = field(default_factory=dict)  # generator parameters, seed, planner, moves, footprint

    @property
    def num_maps(self) -> int:
        return self.obstacles.shape[0]

    @property
    def size(self) -> tuple[int, int, int]:
        return tuple(int(s) for s in self.obstacles.shape[1:])  # type: ignore[return-value]

    def path_mask(self) -> np.ndarray:
        """(N, X, Y, Z) bool: voxels on each map's optimal path (b(s) of eq. 10)."""
        mask = np.zeros(self.obstacles.shape, dtype=bool)
        valid = np.arange(self.paths.shape[1])[None, :] < self.path_lengths[:, None]  # (N, L)
        rows, cols = np.nonzero(valid)
        p = self.paths[rows, cols].astype(np.int64)
        mask[rows, p[:, 0], p[:, 1], p[:, 2]] = True
        return mask

    def subset(self, index: np.ndarray | slice) -> MapSet:
        return MapSet(self.obstacles[index], self.paths[index], self.path_lengths[index], self.starts[index],
                      dict(self.meta))


def generate(data: DataConfig, env: EnvConfig, seed: int | None = None, num_maps: int | None = None,
             progress: bool = False) -> MapSet:
    """Random maps (data.generator) with a path (0,0,0) -> t and at least P free start cells; others are
    resampled."""
    seed = data.seed if seed is None else seed
    num_maps = data.num_maps if num_maps is None else num_maps
    rng = np.random.default_rng(seed)
    kept_obstacles, kept_paths = [], []
    bar = tqdm(total=num_maps, desc="maps", unit="map", disable=not progress, delay=PROGRESS_DELAY_S)
    for round_ in range(MAX_ROUNDS):  # rounds of resampling; settings that (almost) never give a usable map end here
        if len(kept_paths) >= num_maps:
            break
        drawn = num_maps - len(kept_paths)
        batch = _draw_maps(rng, drawn, data)
        roomy = free_box_cells(batch, env.start_box, start_reach(batch, env)).sum(1) >= env.num_particles
        batch = batch[roomy & usable_maps(batch, env)]
        for grid, path in zip(batch, plan_paths(batch, data, env), strict=True):
            if path is not None:
                kept_obstacles.append(grid)
                kept_paths.append(path)
                bar.update(1)
        if round_ == 0:
            _check_feasible(len(kept_paths), drawn, env)
    bar.close()
    if len(kept_paths) < num_maps:
        raise DatasetError(f"data: only {len(kept_paths)} of {num_maps} random maps had a path (0,0,0) -> t and "
                           f"{env.num_particles} free start cells after {MAX_ROUNDS} rounds; lower "
                           "data.max_obstacles or data.max_obstacle_size")
    return assemble(np.stack(kept_obstacles), kept_paths, data, env, seed)


def _draw_maps(rng: np.random.Generator, count: int, data: DataConfig) -> np.ndarray:
    """(count, X, Y, Z) bool maps of data.generator; `mixed` draws each map's generator uniformly from
    MIXED_GENERATORS (blobs with the data.*_obstacle* keys), so one data set trains on every kind."""
    if data.generator == "mixed":
        kinds = rng.integers(len(MIXED_GENERATORS), size=count)
        grids = np.empty((count, *data.size), dtype=bool)
        for i, kind in enumerate(MIXED_GENERATORS):
            grids[kinds == i] = _draw_maps(rng, int((kinds == i).sum()), replace(data, generator=kind))
        return grids
    if data.generator == "blobs":
        return random_obstacles(rng, count, tuple(data.size), data.max_obstacles, data.min_obstacle_size,
                                data.max_obstacle_size)
    from swarm_ppo.maps.structured import structured_obstacles  # scipy loads only for these maps

    return structured_obstacles(rng, count, tuple(data.size), data.generator)


def _check_feasible(kept: int, drawn: int, env: EnvConfig) -> None:
    """Fail after the first round, not after MAX_ROUNDS, when too few random maps are usable.

    The first round draws all `drawn` maps; round r then draws the ones still missing, so about
    drawn * (1 - a)^r are missing after it (a: the share usable), and the set is complete once that is
    below one map. `a` is taken at the 95% upper confidence bound of `kept` of `drawn` (Clopper-Pearson),
    so a small first round that kept none by chance does not fail."""
    from swarm_ppo.core.stats import clopper_pearson_upper  # scipy loads only when generation needs it

    if kept == drawn:
        return
    share = clopper_pearson_upper(kept, drawn)
    rounds = math.log(drawn) / -math.log1p(-share)
    if rounds > MAX_ROUNDS:
        raise DatasetError(f"data: {kept} of the first {drawn} random maps had a path (0,0,0) -> t and "
                           f"{env.num_particles} free start cells; at that rate (at most {share:.2%}) {drawn} maps "
                           f"would take about {rounds:,.0f} rounds of resampling, more than {MAX_ROUNDS}; lower "
                           "data.max_obstacles or data.max_obstacle_size")


def plan_paths(grids: np.ndarray, data: DataConfig, env: EnvConfig) -> list[np.ndarray | None]:
    """Optimal single-particle path (0,0,0) -> t of each (N, X, Y, Z) grid, None where there is none."""
    target = tuple(s - 1 for s in grids.shape[1:])
    moves = move_set(env.moves)
    return [shortest_path(walk, moves, (0, 0, 0), target, data.planner, data.path_cost, data.corner_cutting)
            for walk in walkable_mask(grids, data.footprint)]


def assemble(obstacles: np.ndarray, paths: list[np.ndarray], data: DataConfig, env: EnvConfig, seed: int,
             **meta) -> MapSet:
    """Pad the paths, draw one start set per map (eq. 13) and record the parameters."""
    lengths = np.array([len(p) for p in paths], dtype=np.int32)
    padded = np.full((len(paths), int(lengths.max()), 3), -1, dtype=np.int16)
    for i, p in enumerate(paths):
        padded[i, : len(p)] = p
    starts = draw_start_sets(obstacles, env.start_box, env.num_particles, seed,
                             start_reach(obstacles, env))  # (N, P, 3)
    info = {"seed": seed, "data": asdict(data), "moves": env.moves, "start_box": env.start_box,
            "num_particles": env.num_particles, **meta}
    for key in ("out", "path"):  # where the file goes or came from is not a property of the maps
        info["data"].pop(key, None)
    return MapSet(obstacles, padded, lengths, starts, info)


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def fingerprint(mapset: MapSet) -> dict:
    """Content hashes of a map set: `sha256` over every array (as in a data set file's header: what a
    resume must find again), `maps_sha256` over the obstacle grids alone, and `map_digests`, one 64-bit
    digest per grid (start sets and paths follow from other keys, so held-out checks compare grids)."""
    arrays = {name: getattr(mapset, name) for name in _ARRAYS}
    grids = np.ascontiguousarray(mapset.obstacles)
    shape = f"{grids.shape[1:]}".encode()
    maps = hashlib.sha256(shape)
    maps.update(grids.tobytes())
    digests = [int.from_bytes(hashlib.blake2b(shape + grid.tobytes(), digest_size=8).digest(), "little", signed=True)
               for grid in grids]
    return {"sha256": _checksum(arrays), "maps_sha256": maps.hexdigest(), "num_maps": mapset.num_maps,
            "map_digests": digests}


def save(mapset: MapSet, path: str | os.PathLike) -> Path:
    """Write atomically: an interrupted save leaves any previous file untouched."""
    arrays = {name: getattr(mapset, name) for name in _ARRAYS}
    header = {"format": FORMAT, "version": VERSION, "sha256": _checksum(arrays), "meta": mapset.meta}
    with atomic_write(path) as fh:
        np.savez(fh, header=np.frombuffer(strict_json(header).encode(), dtype=np.uint8), **arrays)
    return Path(path)


def load(path: str | os.PathLike) -> MapSet:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"data set {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            if "header" not in archive.files:
                raise DatasetError(f"data set {path}: not a {FORMAT} file (no header)")
            header = json.loads(archive["header"].tobytes().decode())
            arrays = {name: archive[name] for name in _ARRAYS if name in archive.files}
    except DatasetError:
        raise
    except Exception as exc:  # zip, npy and JSON parsers raise many types on truncated or foreign bytes
        raise DatasetError(f"data set {path}: unreadable ({type(exc).__name__}: {exc}); "
                           "truncated, corrupted, or not a data set") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise DatasetError(f"data set {path}: not a {FORMAT} file")
    if header.get("version") != VERSION:
        raise DatasetError(f"data set {path}: format version {header.get('version')} is not supported "
                           f"(this code reads version {VERSION})")
    missing = [name for name in _ARRAYS if name not in arrays]
    if missing:
        raise DatasetError(f"data set {path}: missing arrays {missing}")
    if _checksum(arrays) != header.get("sha256"):
        raise DatasetError(f"data set {path}: checksum mismatch, the file is corrupted")
    mapset = MapSet(**arrays, meta=header.get("meta", {}))
    n = mapset.obstacles.shape[0]
    if (mapset.obstacles.ndim != 4 or mapset.paths.ndim != 3 or mapset.paths.shape[2] != 3
            or mapset.starts.ndim != 3 or mapset.starts.shape[2] != 3
            or mapset.paths.shape[0] != n or mapset.path_lengths.shape != (n,) or mapset.starts.shape[0] != n):
        raise DatasetError(f"data set {path}: inconsistent array shapes "
                           f"{ {name: getattr(mapset, name).shape for name in _ARRAYS} }")
    return mapset


def check_compatible(mapset: MapSet, data: DataConfig, env: EnvConfig, source: str) -> None:
    """A loaded data set must match the run's map size and leave room for the swarm."""
    if list(mapset.size) != list(data.size):
        raise DatasetError(f"data set {source}: maps are {list(mapset.size)} but data.size={list(data.size)}")
    if mapset.meta.get("moves", env.moves) != env.moves:
        raise DatasetError(f"data set {source}: paths were planned with moves={mapset.meta.get('moves')!r} "
                           f"but env.moves={env.moves!r}")
    if env.starts == "dataset" and mapset.starts.shape[1] != env.num_particles:
        raise DatasetError(f"data set {source}: start sets hold {mapset.starts.shape[1]} particles but "
                           f"env.num_particles={env.num_particles} (env.starts=dataset)")
    free = free_box_cells(mapset.obstacles, env.start_box).sum(1)
    if free.min() < env.num_particles:
        raise DatasetError(f"data set {source}: map {int(free.argmin())} has {int(free.min())} free cells in the "
                           f"start box of {start_cells(env)} but env.num_particles={env.num_particles}")


# ---------------------------------------------------------------- real maps
def mapset_from_volumes(volumes: Sequence[np.ndarray] | np.ndarray, data: DataConfig, env: EnvConfig,
                        seed: int | None = None, clear_corners: bool = False,
                        names: Sequence[str] | None = None) -> MapSet:
    """A data set of the given (X, Y, Z) occupancy volumes, each of size `data.size`.

    Optimal paths use `data.planner`, `env.moves` and `data.footprint`; start sets are drawn from
    `seed` (default `data.seed`) exactly as `dataset.generate` draws them. `clear_corners` frees
    (0,0,0) and t where a volume blocks them; otherwise such a volume is refused, as is one with no
    path (0,0,0) -> t or fewer free start cells than particles. `names` label volumes in messages.
    """
    seed = data.seed if seed is None else seed
    names = list(names) if names is not None else [f"volume {i}" for i in range(len(volumes))]
    wrong = [f"{name} {list(np.shape(v))}" for v, name in zip(volumes, names, strict=True)
             if list(np.shape(v)) != list(data.size)]
    if wrong or not len(volumes):
        raise DatasetError(f"every volume must have data.size={list(data.size)} "
                           "(use volumes.prepare(volume, size=...)); "
                           f"got {', '.join(wrong) or 'no volumes'}")
    grids = np.array([np.asarray(v, dtype=bool) for v in volumes])  # (N, X, Y, Z), a copy we may edit
    corners = ((0, 0, 0), tuple(s - 1 for s in data.size))
    if clear_corners:
        for c in corners:
            grids[(slice(None), *c)] = False
    for grid, name in zip(grids, names, strict=True):
        blocked = [c for c in corners if grid[c]]
        if blocked:
            raise DatasetError(f"{name}: {' and '.join(map(str, blocked))} blocked; the start (0,0,0) and the "
                               f"target t={corners[1]} must be free (clear_corners=True frees them)")
    free = free_box_cells(grids, env.start_box).sum(1)
    for name, f in zip(names, free, strict=True):
        if f < env.num_particles:
            raise DatasetError(f"{name}: {f} free cells in the start box {{0..{env.start_box}}}^3, fewer than "
                               f"env.num_particles={env.num_particles}")
    paths = plan_paths(grids, data, env)
    for name, path in zip(names, paths, strict=True):
        if path is None:
            raise DatasetError(f"{name}: no path (0,0,0) -> {corners[1]} with env.moves={env.moves!r} and "
                               f"data.footprint={list(data.footprint)}")
    return assemble(grids, paths, data, env, seed, sources=names)  # type: ignore[arg-type]


def mapset_from_source(source: str | os.PathLike, data: DataConfig, env: EnvConfig,
                       crop: Sequence[int] | None = None, seed: int | None = None,
                       clear_corners: bool = False) -> MapSet:
    """A data set of one map file, or of every .npy/.3dmap file in a directory (sorted by name),
    each cropped to `crop` and down-sampled to `data.size`."""
    source = Path(source)
    files = sorted(p for p in source.iterdir() if p.suffix in volumes.SUFFIXES) if source.is_dir() else [source]
    if not files:
        raise volumes.MapFileError(f"{source}: the directory holds no {' or '.join(volumes.SUFFIXES)} files")
    prepared = []
    for f in files:
        volume = volumes.load_volume(f)
        try:
            prepared.append(volumes.prepare(volume, crop, data.size))
        except ConfigError as exc:  # name the file: in a directory, the volumes' shapes differ
            raise ConfigError(f"{f}: data.{exc}") from None
    return mapset_from_volumes(prepared, data, env, seed, clear_corners, names=[str(f) for f in files])


# ---------------------------------------------------------------- what a run trains on
def training_maps(config: Config) -> MapSet:
    """The training maps: the data set file `data.path`, real volumes from `data.source`, or random maps
    generated from `data.seed`."""
    if config.data.source:
        return mapset_from_source(config.data.source, config.data, config.env, crop=config.data.crop,
                                  clear_corners=config.data.clear_corners)
    if config.data.path:
        maps = load(config.data.path)
        check_compatible(maps, config.data, config.env, config.data.path)
        return maps
    return generate(config.data, config.env, progress=config.logger.progress)


def training_fingerprint(maps: MapSet, config: Config) -> dict:
    """What a run records of its training maps: their content hashes and where they came from. A resume
    refuses other maps with it, an evaluation refuses these as held-out maps."""
    return {**fingerprint(maps), "source": map_source(config)}


def map_source(config: Config) -> dict:
    """Where the training maps come from, as recorded beside their fingerprint."""
    if config.data.source:
        return {"kind": "source", "path": str(Path(config.data.source).absolute())}
    if config.data.path:
        return {"kind": "file", "path": str(Path(config.data.path).absolute())}
    return {"kind": "generated", "seed": config.data.seed, "num_maps": config.data.num_maps}
