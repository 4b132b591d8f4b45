"""The voxel grid the planners search: the paper's walkable function (a voxel is walkable for an agent of
footprint (x, y, z) when the box of that size anchored at it, extending +x, +y, +z and clipped to the map, holds
no obstacle: `walkable_mask`), the indexing of a voxel's 3x3x3 neighbourhood that every move table uses, and
`PlannerError`, raised for any planning request that cannot run."""

from __future__ import annotations

import numpy as np

from swarm_ppo.core.config import ConfigError


class PlannerError(ConfigError):
    """A planning request that cannot run (bad key value, a point outside the map, a map too large for memory).

    A ConfigError, so every command-line entry point reports it in one line with exit status 2."""


def walkable_mask(obstacles: np.ndarray, footprint: tuple[int, int, int] | list[int]) -> np.ndarray:
    """(..., X, Y, Z) bool: the box of `footprint` anchored at each voxel (clipped to the map) is free."""
    blocked = obstacles.astype(bool)
    for axis, extent in zip((-3, -2, -1), footprint, strict=True):
        grown = blocked.copy()
        n = blocked.shape[axis]
        for shift in range(1, min(extent, n)):
            # voxel i is blocked if voxel i + shift (still inside the map) is an obstacle
            dst = [slice(None)] * blocked.ndim
            src = [slice(None)] * blocked.ndim
            dst[axis] = slice(0, n - shift)
            src[axis] = slice(shift, n)
            grown[tuple(dst)] |= blocked[tuple(src)]
        blocked = grown
    return ~blocked


# The 3x3x3 neighbourhood: offset (ox, oy, oz) has index 9 (ox+1) + 3 (oy+1) + (oz+1).
_NEIGHBOURHOOD = np.array([(i // 9 - 1, i // 3 % 3 - 1, i % 3 - 1) for i in range(27)], np.int64)


def _check_choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise PlannerError(f"{key}={value!r} is not allowed; choose one of {', '.join(allowed)}")
