"""Structured obstacle maps (ours, issue 21): places that look built or grown, beside the paper's random blobs.

`data.generator=rooms`: a building. Storeys are separated by floor slabs, each cut by one or two shafts (a
stairwell or a lift); each storey is split into rooms by walls (binary space partition), each wall with a door;
a few pipes run straight through the whole map.
`data.generator=tunnels`: a vessel network in solid tissue. A tube winds from a chamber at (0,0,0) to a chamber at
t, and side branches leave it; everything else is solid.

Both keep (0,0,0) and t free, and fill every free pocket that (0,0,0) cannot reach through face-adjacent free
voxels: in `block` mode a particle started there could never leave, and in any mode such a pocket is a wall
whose inside nobody sees. Generation runs once per data set, map by map (it is not in a hot path).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

MIN_ROOM = 3  # free voxels across a room or a storey


def _reachable(free: np.ndarray) -> np.ndarray:
    """The free voxels face-connected to (0,0,0)."""
    labels, _ = ndimage.label(free)  # the default structure: the 6 face neighbours
    return labels == labels[0, 0, 0]


def _finish(grid: np.ndarray) -> np.ndarray | None:
    """The map with its pockets filled, or None where t is cut off from (0,0,0) (the draw is discarded)."""
    grid[0, 0, 0] = grid[-1, -1, -1] = False
    reachable = _reachable(~grid)
    return ~reachable if reachable[-1, -1, -1] else None


def _split_rooms(rng: np.random.Generator, grid: np.ndarray, x0: int, x1: int, y0: int, y1: int, z0: int, z1: int
                 ) -> None:
    """Walls across the storey box [x0, x1) x [y0, y1) x [z0, z1), recursively, each with one door."""
    axis = 0 if x1 - x0 >= y1 - y0 else 1  # split the longer side
    (low, high), (other_low, other_high) = ((x0, x1), (y0, y1)) if axis == 0 else ((y0, y1), (x0, x1))
    if high - low < 2 * MIN_ROOM + 1 or rng.random() < 0.15:  # small enough, or an open hall
        return
    at = int(rng.integers(low + MIN_ROOM, high - MIN_ROOM))  # both sides keep MIN_ROOM free voxels
    width = int(rng.integers(1, 3))
    door = int(rng.integers(other_low, other_high - width + 1))
    height = min(z1 - z0, int(rng.integers(2, 4)))
    plane = grid.transpose(1, 0, 2) if axis else grid  # a view with the split axis first: writes go to grid
    plane[at, other_low:other_high, z0:z1] = True
    plane[at, door:door + width, z0:z0 + height] = False
    for a, b in ((low, at), (at + 1, high)):
        _split_rooms(rng, grid, *((a, b, y0, y1) if axis == 0 else (x0, x1, a, b)), z0, z1)


def rooms(rng: np.random.Generator, shape: tuple[int, int, int]) -> np.ndarray | None:
    """(X, Y, Z) bool: one building of storeys, rooms, doors, shafts and pipes (None: t was cut off)."""
    nx, ny, nz = shape
    grid = np.zeros(shape, dtype=bool)
    floors = [0]
    z = int(rng.integers(MIN_ROOM, MIN_ROOM + 4))
    while z <= nz - 1 - MIN_ROOM:  # a slab at z, with at least MIN_ROOM free layers above it
        grid[:, :, z] = True
        for _ in range(int(rng.integers(1, 3))):  # shafts
            side = int(rng.integers(1, 3))
            sx, sy = int(rng.integers(0, nx - side + 1)), int(rng.integers(0, ny - side + 1))
            grid[sx:sx + side, sy:sy + side, z] = False
        floors.append(z + 1)
        z += int(rng.integers(MIN_ROOM + 1, MIN_ROOM + 5))
    for z0, z1 in zip(floors, [f - 1 for f in floors[1:]] + [nz], strict=True):
        _split_rooms(rng, grid, 0, nx, 0, ny, z0, z1)
    for _ in range(int(rng.integers(0, 4))):  # pipes: rods along one axis, through everything
        axis = int(rng.integers(0, 3))
        a, b = (int(rng.integers(0, s)) for s in np.delete(np.array(shape), axis))
        index = [a, b]
        index.insert(axis, slice(None))
        grid[tuple(index)] = True
    return _finish(grid)


def tunnels(rng: np.random.Generator, shape: tuple[int, int, int]) -> np.ndarray | None:
    """(X, Y, Z) bool: solid everywhere but a winding tube from a chamber at (0,0,0) to one at t, and branches."""
    upper = np.array(shape) - 1
    grid = np.ones(shape, dtype=bool)
    chamber = [min(3, s) for s in shape]  # where the swarm is injected and where it is collected
    grid[:chamber[0], :chamber[1], :chamber[2]] = False
    grid[-chamber[0]:, -chamber[1]:, -chamber[2]:] = False

    def carve(at: np.ndarray, radius: int) -> None:
        lo, hi = np.maximum(at - radius, 0), np.minimum(at + radius, upper) + 1
        grid[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = False

    at, radius, tube = np.zeros(3, dtype=np.int64), int(rng.integers(0, 2)), []
    while (at != upper).any():  # mostly toward t, sometimes sideways: a vessel winds
        remaining = np.flatnonzero(at < upper)
        axis = int(rng.choice(remaining)) if rng.random() < 0.8 else int(rng.integers(0, 3))
        step = 1 if at[axis] < upper[axis] and (rng.random() < 0.85 or at[axis] == 0) else -1
        at[axis] = np.clip(at[axis] + step, 0, upper[axis])
        carve(at, radius)
        tube.append(at.copy())
    for _ in range(int(rng.integers(2, 7))):  # side branches, each a straight-ish run off the tube
        at = tube[int(rng.integers(0, len(tube)))].copy()
        axis, step = int(rng.integers(0, 3)), int(rng.choice([-1, 1]))
        for _ in range(int(rng.integers(3, max(4, max(shape) // 2)))):
            if rng.random() < 0.2:
                axis = int(rng.integers(0, 3))
            at[axis] = np.clip(at[axis] + step, 0, upper[axis])
            carve(at, 0)
    return _finish(grid)


GENERATORS = {"rooms": rooms, "tunnels": tunnels}
MAX_DRAWS = 100  # draws per map before a shape is declared hopeless


def structured_obstacles(rng: np.random.Generator, num_maps: int, shape: tuple[int, int, int], generator: str
                         ) -> np.ndarray:
    """(num_maps, X, Y, Z) bool maps of `generator` (rooms | tunnels), each redrawn until t is reachable."""
    draw = GENERATORS[generator]
    grids = np.zeros((num_maps, *shape), dtype=bool)
    for i in range(num_maps):
        for _ in range(MAX_DRAWS):
            grid = draw(rng, shape)
            if grid is not None:
                grids[i] = grid
                break
        else:
            raise ValueError(f"data.generator={generator}: {MAX_DRAWS} draws of size {list(shape)} never connected "
                             "(0,0,0) to t")
    return grids
