"""compute.particle_windows: the paper network's features with each map's convolutions computed once (issue 23).

A grid observation is its map plus a few particles. Two unpadded k^3 convolutions see a cube of r = 2k - 1
voxels (5 for k = 3), so an output voxel farther than that from every particle equals what the map without
particles gives there. The features of a minibatch are therefore computed exactly as
  1. the conv stack once per distinct particle-free map (U maps, U << B in a PPO minibatch);
  2. the stack again over windows around the particles: per voxel holding particles, the (2r - 1)^3 input that
     feeds the r^3 output voxels it can change, or one larger window around all of a sample's particles where
     they lie close together (`plan`), each window's start clamped to stay inside the map;
  3. the Linear split by linearity: once over each map's output, plus once per sample over the difference the
     windows make (a voxel in several windows of one sample counted once), multiplied only over the tiles of the
     output grid the windows touch (`TiledLinear`), then what follows the Linear.
Every value comes from the same layers on the same inputs, so logits, values and all gradients equal the dense
network's up to float rounding (autograd differentiates the gathers and the index_put; tests/test_windows.py).
The particles are read off the observation itself (paper: value >= 2; channels: the count channel), so the
trainer needs nothing new. Only forwards with gradients use it (model.ActorCritic): a rollout step holds each
map once, and there the dense stack was faster (docs/performance.md).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def reach(kernel_size: int) -> int:
    """Side of the input cube one output voxel of the two-layer stack depends on."""
    return 2 * kernel_size - 1


def applies(size, kernel_size: int) -> bool:
    """Whether maps of `size` run windowed at all. A window needs the valid output to hold one whole r^3 window
    (every extent >= 2r - 1), and it must be small beside the map: on 10^3 maps one 9^3 window is 73% of the map
    and exp1 trained slower with windows in every variant measured (docs/performance.md), so a window may be at
    most a quarter of the map (20^3: 9%)."""
    side = 2 * reach(kernel_size) - 1
    return min(size) >= side and 4 * side**3 <= size[0] * size[1] * size[2]


def split(obs: torch.Tensor, obs_mode: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, C, X, Y, Z) observations -> the particle-free maps (same shape and dtype) and (B, X, Y, Z) bool, the
    voxels that hold particles."""
    if obs_mode == "paper":  # obstacle 1 + 2 per particle (paper §3.2)
        obstacles = obs & 1 if obs.dtype == torch.uint8 else obs.remainder(2)  # the bit test is 4x faster
        return obstacles, obs[:, 0] >= 2
    empty = obs.clone()
    empty[:, 1] = 0  # channels: obstacles, particle counts, optimal path
    return empty, obs[:, 1] > 0


def map_words(empty: torch.Tensor) -> torch.Tensor:
    """(B, W) int64: the exact identity of each particle-free map, 8 voxels a word."""
    flat = empty.reshape(empty.shape[0], -1).to(torch.uint8)
    pad = -flat.shape[1] % 8
    if pad:
        flat = torch.nn.functional.pad(flat, (0, pad))
    return flat.view(torch.int64)


def distinct_rows(words: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices (U,) of one row per distinct row of `words` (B, W), and each row's group (B,) as an index into
    them."""
    # Group by a random projection of the words' 32-bit halves (one float64 product; each half is exact), then
    # check that every row equals its group's first row: exact, and several times faster than
    # torch.unique(dim=0), which copies row by row. The same draw every call (the group order, and so the
    # rounding of summed gradients, depends on it), never from the global generator that training samples from.
    weights = torch.rand(words.shape[1] * 2, generator=torch.Generator().manual_seed(0x5EED),
                         dtype=torch.float64).to(words.device)
    _, inverse = torch.unique(words.view(torch.int32).to(torch.float64) @ weights, return_inverse=True)
    first = _first_of_each_group(inverse)
    if torch.equal(words, words[first[inverse]]):
        return first, inverse
    _, inverse = torch.unique(words, dim=0, return_inverse=True)  # two maps met on the projection
    return _first_of_each_group(inverse), inverse


def _first_of_each_group(inverse: torch.Tensor) -> torch.Tensor:
    """(G,) the lowest row index of each group of `inverse` (B,)."""
    rows = torch.arange(len(inverse), device=inverse.device)
    first = torch.full((int(inverse.max()) + 1,), len(inverse), dtype=torch.long, device=inverse.device)
    return first.scatter_reduce_(0, inverse, rows, "amin")


def plan(cells: torch.Tensor, num_samples: int, out, kernel_size: int
         ) -> tuple[torch.Tensor, int, int, torch.Tensor]:
    """Which samples get one window around all their particle voxels instead of one per voxel.

    cells: (K, 4) sample, x, y, z of the voxels holding particles. A swarm moved by one uniform input keeps
    its shape, so a sample's particles usually lie within a few voxels of each other and their windows overlap:
    one window of side 2r - 1 + e covers every voxel of a sample whose particles span <= e voxels per axis.
    Input volume is the cost (docs/performance.md); the one `e` of the call is the one that minimises it.
    Returns merged (B,) bool, e, the input voxels the windows read, and each sample's lowest particle voxel
    (B, 3) per axis."""
    side = 2 * reach(kernel_size) - 1
    sample = cells[:, 0]
    count = torch.zeros(num_samples, dtype=torch.long, device=cells.device).index_add_(
        0, sample, torch.ones_like(sample))
    low = torch.full((num_samples, 3), 1 << 30, dtype=torch.long, device=cells.device)
    high = torch.full((num_samples, 3), -1, dtype=torch.long, device=cells.device)
    low.scatter_reduce_(0, sample[:, None].expand(-1, 3), cells[:, 1:], "amin")
    high.scatter_reduce_(0, sample[:, None].expand(-1, 3), cells[:, 1:], "amax")
    span = (high - low).amax(1)  # (B,) per-axis extent of each sample's particle voxels, -2^30 when none
    apart = count * side**3  # what per-voxel windows read
    best = (torch.zeros(num_samples, dtype=torch.bool, device=cells.device), 0, int(apart.sum()))
    for extra in range(1, min(out) - reach(kernel_size) + 1):
        merged = (count > 1) & (span <= extra) & (apart > (side + extra) ** 3)
        cost = int(torch.where(merged, (side + extra) ** 3, apart).sum())
        if cost < best[2]:
            best = (merged, extra, cost)
    return (*best, low)


def pays(num_samples: int, num_maps: int, window_voxels: int, size) -> bool:
    """Whether the per-map stack and the windows read fewer input voxels than the dense stack. On 2 AVX-512 cores
    oneDNN runs the stack at about the same time per input voxel on 9^3 windows as on whole maps
    (docs/performance.md), so input volume is the cost: many particles on a small map (10^3) run densely."""
    voxels = size[0] * size[1] * size[2]
    return num_maps * voxels + window_voxels < num_samples * voxels


def _box_index(start: torch.Tensor, side: int, extent) -> torch.Tensor:
    """(K, side^3) flat indices of the boxes of side `side` at `start` (K, 3) in a grid of `extent`."""
    d = torch.arange(side, device=start.device)
    x, y, z = (start[:, i, None] + d for i in range(3))  # (K, side) each
    return ((x[:, :, None, None] * extent[1] + y[:, None, :, None]) * extent[2] + z[:, None, None, :]).flatten(1)


def _window_values(stack, obs, to_input, sample, start, extra: int, r: int, size, out):
    """The conv stack over the windows of side 2r - 1 + extra at `start` (W, 3) of the samples `sample` (W,):
    their (W * (r + extra)^3, c2) output values and each value's key, sample * O^3 + output voxel."""
    b, c = obs.shape[:2]
    side = 2 * r - 1 + extra
    voxels = size[0] * size[1] * size[2]
    source = obs.transpose(0, 1).reshape(c, b * voxels)  # (C, B*V); a view for one channel
    gather = sample[:, None] * voxels + _box_index(start, side, size)  # (W, side^3)
    windows = source[:, gather.reshape(-1)].view(c, len(sample), side, side, side).transpose(0, 1)
    window_out = stack(to_input(windows))  # (W, c2, r + extra, r + extra, r + extra)
    values = window_out.flatten(2).transpose(1, 2).reshape(-1, window_out.shape[1])
    keys = sample[:, None] * (out[0] * out[1] * out[2]) + _box_index(start, r + extra, out)
    return values, keys.reshape(-1)


class Workspace:
    """Tensors kept from one minibatch to the next. The tiled Linear's input and its gradient are tens of MB per
    exp2 minibatch: a fresh one costs about as much in page faults as the product that fills it
    (experiments/probe_kept_buffers.py; docs/performance.md). Their size varies a little with the minibatch, so
    each name keeps one flat buffer, grown with some room, and hands out a view of its start."""

    def __init__(self):
        self._tensors: dict[str, torch.Tensor] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: torch.dtype, device: torch.device) -> torch.Tensor:
        numel = math.prod(shape)
        kept = self._tensors.get(name)
        if kept is None or kept.numel() < numel or kept.dtype != dtype or kept.device != device:
            kept = self._tensors[name] = torch.empty(numel + numel // 8, dtype=dtype, device=device)
        return kept[:numel].view(shape)


TILE = 4  # voxels per side of a tile: 45 ms for the Linear's forward+backward on an exp2 minibatch, 70 ms with 2,
# 50 ms with 8, 147 ms as one dense product (experiments/probe_tiled_linear.py, AVX2 EPYC, 2 threads)


def _tiled_weight(weight: torch.Tensor, channels: int, out, tile: int) -> torch.Tensor:
    """(H, C O^3) -> (tiles, H, C tile^3): the weight of each tile of the output grid, contiguous (the grid padded
    with zero weights up to whole tiles)."""
    h = weight.shape[0]
    counts = [-(-o // tile) for o in out]
    grid = weight.view(h, channels, *out)
    padding = [p for o, n in zip(reversed(out), reversed(counts), strict=True) for p in (0, n * tile - o)]
    grid = torch.nn.functional.pad(grid, padding)
    grid = grid.view(h, channels, counts[0], tile, counts[1], tile, counts[2], tile)
    return grid.permute(2, 4, 6, 0, 1, 3, 5, 7).reshape(counts[0] * counts[1] * counts[2], h, channels * tile**3)


def _untiled_weight(tiled: torch.Tensor, channels: int, out, tile: int) -> torch.Tensor:
    """The inverse of `_tiled_weight`: (tiles, H, C tile^3) -> (H, C O^3)."""
    h = tiled.shape[1]
    counts = [-(-o // tile) for o in out]
    grid = tiled.view(*counts, h, channels, tile, tile, tile).permute(3, 4, 0, 5, 1, 6, 2, 7)
    grid = grid.reshape(h, channels, counts[0] * tile, counts[1] * tile, counts[2] * tile)
    return grid[:, :, :out[0], :out[1], :out[2]].reshape(h, -1)


class TiledLinear(torch.autograd.Function):
    """x W^T for x (B, C, O_x, O_y, O_z) that is zero except `change` (N, C) at (row, :, voxel), multiplying only
    what the entries touch: the output grid is cut into tiles of tile^3 voxels, and per tile one product over the
    samples with an entry in it. A sample's windows touch a few tiles of the grid, so the three products do a
    fraction of the dense work (x W^T, its weight gradient, its input gradient) on a tensor of that fraction."""

    @staticmethod
    def forward(ctx, change, weight, row, voxel, num_samples: int, out, tile: int, workspace: Workspace):
        channels = change.shape[1]
        counts = [-(-o // tile) for o in out]
        x, y, z = voxel // (out[1] * out[2]), voxel // out[2] % out[1], voxel % out[2]
        tile_of = ((x // tile) * counts[1] + y // tile) * counts[2] + z // tile  # (N,)
        local = ((x % tile) * tile + y % tile) * tile + z % tile  # (N,) voxel within its tile
        # One slot per (tile, sample) pair some entry falls in, ordered tile-major so that each tile's samples
        # are one contiguous block: the pairs live in a (tiles, B) table, numbered by a cumulative sum.
        pair = tile_of * num_samples + row
        used = torch.zeros(counts[0] * counts[1] * counts[2] * num_samples, dtype=torch.bool, device=change.device)
        used[pair] = True
        slot = (used.cumsum(0) - 1)[pair]  # (N,) each entry's slot
        pair_row = used.nonzero().squeeze(1) % num_samples  # (P,) each slot's sample
        blocks = used.view(-1, num_samples).sum(1).tolist()  # slots per tile
        xs = workspace.get("x", (len(pair_row), channels, tile**3), change.dtype, change.device)
        xs.zero_()
        xs[slot, :, local] = change
        tiled = _tiled_weight(weight, channels, out, tile)
        products = torch.empty(len(pair_row), weight.shape[0], dtype=change.dtype, device=change.device)
        start = 0
        for t, n in enumerate(blocks):
            if n:
                torch.mm(xs[start:start + n].flatten(1), tiled[t].t(), out=products[start:start + n])
            start += n
        ctx.save_for_backward(tiled, pair_row, slot, local, xs)
        ctx.blocks, ctx.out, ctx.tile, ctx.workspace = blocks, out, tile, workspace
        # summed over a sample's tiles in fp32 (bf16 products would otherwise round once more per tile)
        per_sample = torch.zeros(num_samples, weight.shape[0], dtype=torch.float32, device=change.device)
        return per_sample.index_add_(0, pair_row, products.float()).to(change.dtype)

    @staticmethod
    def backward(ctx, grad):
        tiled, pair_row, slot, local, xs = ctx.saved_tensors
        grad_pairs = grad.to(xs.dtype)[pair_row]  # (P, H)
        grad_xs = ctx.workspace.get("grad_x", tuple(xs.shape), xs.dtype, xs.device)
        grad_tiled = torch.zeros_like(tiled) if ctx.needs_input_grad[1] else None
        start = 0
        for t, n in enumerate(ctx.blocks):
            if n:
                rows = slice(start, start + n)
                torch.mm(grad_pairs[rows], tiled[t], out=grad_xs[rows].view(n, -1))
                if grad_tiled is not None:
                    torch.mm(grad_pairs[rows].t(), xs[rows].flatten(1), out=grad_tiled[t])
            start += n
        grad_weight = None if grad_tiled is None else _untiled_weight(grad_tiled, xs.shape[1], ctx.out, ctx.tile)
        return grad_xs[slot, :, local], grad_weight, None, None, None, None, None, None


def features(stack: nn.Sequential, linear: nn.Linear, after: nn.Module, obs: torch.Tensor, obs_mode: str,
             kernel_size: int, to_input, workspace: Workspace | None = None) -> torch.Tensor:
    """The dense `after(linear(flatten(stack(to_input(obs)))))`, computed per map and in windows around the
    particles (or densely, where that reads fewer input voxels).

    stack: the conv layers with their ReLUs, (B, C, X, Y, Z) -> (B, c2, O, O, O) with O = X - r + 1.
    linear, after: the Linear over the flattened output and what follows it. to_input: the dtype and
    memory-format conversion. workspace: the buffers kept between calls (a fresh one when not given)."""
    b, c, *size = obs.shape
    r = reach(kernel_size)
    out = [s - r + 1 for s in size]  # valid output extents
    total = out[0] * out[1] * out[2]
    empty, occupied = split(obs, obs_mode)
    words = map_words(empty)
    first, inverse = distinct_rows(words)
    cells = occupied.nonzero()  # (K, 4): sample, x, y, z of each voxel holding particles
    merged, extra, window_voxels, low = plan(cells, b, out, kernel_size)
    if not pays(b, len(first), window_voxels, size):
        return after(linear(stack(to_input(obs)).flatten(1)))
    per_map = stack(to_input(empty.index_select(0, first))).flatten(2)  # (U, c2, O^3)

    # A window's start is clamped so that it stays inside the valid output: the output voxels a particle voxel
    # v can change, [v - r + 1, v] per axis, lie inside it all the same (docs/performance.md).
    upper = torch.tensor(out, device=obs.device)
    alone = cells[~merged[cells[:, 0]]]  # voxels of the samples that keep one window per voxel
    parts = [_window_values(stack, obs, to_input, alone[:, 0],
                            (alone[:, 1:] - (r - 1)).clamp(min=0).minimum(upper - r), 0, r, size, out)]
    if extra:
        together = merged.nonzero().squeeze(1)
        start = (low[together] - (r - 1)).clamp(min=0).minimum(upper - r - extra)
        parts.append(_window_values(stack, obs, to_input, together, start, extra, r, size, out))
    values, key = (torch.cat(t) for t in zip(*parts, strict=True))

    # Each (sample, output voxel) once: overlapping windows of one sample hold the same values (to rounding),
    # and counting a voxel twice would add its change twice.
    key_sorted, order = torch.sort(key, stable=True)
    keep = torch.ones_like(key_sorted, dtype=torch.bool)
    keep[1:] = key_sorted[1:] != key_sorted[:-1]
    values = values[order[keep]]  # (N, c2)
    row, voxel = key_sorted[keep] // total, key_sorted[keep] % total  # (N,) sample and output voxel
    # The Linear is linear: W (map output with the windows written in) = W (map output) + W (windows - map
    # output there). The first product runs once per map; only the second is per sample, and it multiplies only
    # the tiles the windows touch (the dense gather of every sample's map output, and its backward, are saved).
    change = values - per_map[inverse[row], :, voxel].to(values.dtype)
    per_sample = TiledLinear.apply(change, linear.weight.to(change.dtype), row, voxel, b, out, TILE,
                                   workspace or Workspace())
    return after(linear(per_map.flatten(1))[inverse] + per_sample)
