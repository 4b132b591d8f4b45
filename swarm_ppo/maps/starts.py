"""Start sets (paper eq. 13): P distinct free voxels of {0..k}^3, (0,0,0) always among them."""

from __future__ import annotations

import numpy as np
import torch


def box_cells(k: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(C, 3) int64 voxels of the start box {0..k}^3, (0,0,0) first."""
    r = torch.arange(k + 1, device=device)
    return torch.cartesian_prod(r, r, r)


def sample_start_sets(box_free: torch.Tensor, num_particles: int, generator: torch.Generator) -> torch.Tensor:
    """Draw one start set per row.

    box_free: (B, C) bool, the free cells of the start box in `box_cells` order (cell 0 is (0,0,0)).
    Returns (B, P) int64 cell indices: cell 0 first, then P-1 distinct free cells uniformly at random.
    The caller guarantees every row has at least P free cells.
    """
    scores = torch.rand(box_free.shape, generator=generator, device=box_free.device)
    scores = scores.masked_fill(~box_free, -1.0)  # blocked cells are never chosen
    scores[:, 0] = 2.0  # (0,0,0) is always in the start set
    return scores.topk(num_particles, dim=1).indices


def free_box_cells(obstacles: np.ndarray, k: int, reach: np.ndarray | None = None) -> np.ndarray:
    """(N, C) bool: which cells of the start box {0..k}^3 (in `box_cells` order) are obstacle-free,
    for (N, X, Y, Z) obstacle grids, and lie in `reach` (N, X, Y, Z) bool where given (`targets.start_reach`)."""
    cells = box_cells(k).numpy()
    free = ~obstacles[:, cells[:, 0], cells[:, 1], cells[:, 2]]
    return free if reach is None else free & reach[:, cells[:, 0], cells[:, 1], cells[:, 2]]


def draw_start_sets(obstacles: np.ndarray, k: int, num_particles: int, seed: int,
                    reach: np.ndarray | None = None) -> np.ndarray:
    """(N, P, 3) int16: one seeded start set of eq. 13 per grid (N, X, Y, Z), from the cells in `reach`."""
    chosen = sample_start_sets(torch.from_numpy(free_box_cells(obstacles, k, reach)), num_particles,
                               torch.Generator().manual_seed(seed))
    return box_cells(k).numpy()[chosen.numpy()].astype(np.int16)
