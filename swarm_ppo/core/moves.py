"""Action sets, and the movement rule: each action shifts every particle by one voxel (paper §3.2, |A| = 12
by default)."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import torch

_FACE = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
# The paper counts 12 directions "including all diagonal, horizontal and vertical movements"; 6 face
# moves plus the 6 same-sign planar diagonals is our reading (docs/paper.md).
_SAME_SIGN_DIAGONALS = [(1, 1, 0), (-1, -1, 0), (1, 0, 1), (-1, 0, -1), (0, 1, 1), (0, -1, -1)]
_ALL = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]
_PLANAR_DIAGONALS = [d for d in _ALL if sum(map(abs, d)) == 2]

MOVES: dict[str, np.ndarray] = {
    "paper12": np.array(_FACE + _SAME_SIGN_DIAGONALS, dtype=np.int64),
    "face6": np.array(_FACE, dtype=np.int64),
    "edge18": np.array(_FACE + _PLANAR_DIAGONALS, dtype=np.int64),
    "moore26": np.array(_FACE + [d for d in _ALL if sum(map(abs, d)) > 1], dtype=np.int64),
}


def move_set(name: str) -> np.ndarray:
    """(A, 3) int64 unit shifts of the named move set."""
    if name not in MOVES:
        raise ValueError(f"env.moves={name!r} is not allowed; choose one of {', '.join(MOVES)}")
    return MOVES[name]


def move_particles(positions: torch.Tensor, shift: torch.Tensor, upper: torch.Tensor,
                   occupied: Callable[[torch.Tensor], torch.Tensor],
                   obstacles: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The movement rule (paper §3.2), the one home of the dynamics that the env, the planning controllers,
    the oracle and the cost-to-go field all use (`reference.py` restates it on purpose, as the test oracle).

    positions (..., 3) int64 and shift, broadcastable to each other; upper (3,) the largest coordinate of the
    map; occupied maps positions (..., 3) to (...) bool, true on obstacle voxels. The shifted position is
    clamped to the map per axis. `pass`: the particle enters an obstacle voxel, and standing in one is the
    collision. `block`: the move is refused, and the refused move is the collision.
    Returns the next positions (..., 3) and hit (...) bool, the collisions.
    """
    dest = torch.minimum(torch.maximum(positions + shift, torch.zeros_like(upper)), upper)
    hit = occupied(dest)
    if obstacles == "block":
        dest = torch.where(hit[..., None], positions, dest)
    return dest, hit
