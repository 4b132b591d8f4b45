"""Random obstacle maps (paper §2): up to `max_obstacles` random 6-connected blobs per map."""

from __future__ import annotations

import numpy as np

_FACE_DIRS = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], dtype=np.int64)


def grow_blobs(rng: np.random.Generator, sizes: np.ndarray, shape: tuple[int, int, int], width: int) -> np.ndarray:
    """Random 6-connected blobs, grown voxel by voxel from a random seed voxel.

    sizes: (K,) voxels per blob, each <= width. Returns (K, width, 3) int64 voxel coordinates; entries at
    index >= sizes[k] repeat the seed voxel so they can be scattered harmlessly.
    """
    k_blobs, s_max = len(sizes), width
    hi = np.array(shape, dtype=np.int64) - 1
    voxels = np.empty((k_blobs, s_max, 3), dtype=np.int64)
    voxels[:, 0] = rng.integers(0, hi + 1, size=(k_blobs, 3))
    voxels[:, 1:] = voxels[:, :1]
    for s in range(1, s_max):
        pending = np.flatnonzero(sizes > s)
        # Each pass attaches a random face neighbour of a random blob voxel; draws that land on the
        # blob (or are clipped back onto it) are redrawn. A connected blob smaller than the map
        # always has a free face neighbour, so this ends.
        while pending.size:
            grow_from = voxels[pending, rng.integers(0, s, size=pending.size)]
            candidate = np.clip(grow_from + _FACE_DIRS[rng.integers(0, 6, size=pending.size)], 0, hi)
            taken = (voxels[pending, :s] == candidate[:, None]).all(-1).any(-1)
            voxels[pending[~taken], s] = candidate[~taken]
            pending = pending[taken]
    return voxels


def random_obstacles(rng: np.random.Generator, num_maps: int, shape: tuple[int, int, int], max_obstacles: int,
                     min_size: int, max_size: int) -> np.ndarray:
    """(num_maps, X, Y, Z) bool obstacle grids; (0,0,0) and t = shape - 1 are never blocked.

    Each map holds 1..max_obstacles blobs (uniform), each of min_size..max_size voxels (uniform);
    blobs may touch or overlap. A blob that would cover (0,0,0) or t is redrawn whole, so every
    blob keeps its drawn size and connectivity.
    """
    grids = np.zeros((num_maps, *shape), dtype=bool)
    if max_obstacles == 0 or num_maps == 0:
        return grids
    counts = rng.integers(1, max_obstacles + 1, size=num_maps)
    owner = np.repeat(np.arange(num_maps), counts)  # (K,) map of each blob
    sizes = rng.integers(min_size, max_size + 1, size=owner.size)
    voxels = grow_blobs(rng, sizes, shape, max_size)
    corners = np.array([(0, 0, 0), tuple(d - 1 for d in shape)], dtype=np.int64)
    while True:
        bad = np.flatnonzero((voxels[:, :, None, :] == corners).all(-1).any((1, 2)))
        if not bad.size:
            break
        voxels[bad] = grow_blobs(rng, sizes[bad], shape, max_size)
    grids[owner[:, None], voxels[..., 0], voxels[..., 1], voxels[..., 2]] = True
    return grids
