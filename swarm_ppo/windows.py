"""compute.particle_windows: the paper network's features with each map's convolutions computed once (issue 23).

A grid observation is its map plus a few particles. Two unpadded k^3 convolutions see a cube of r = 2k - 1
voxels (5 for k = 3), so an output voxel farther than that from every particle equals what the map without
particles gives there. The features of a minibatch are therefore computed exactly as
  1. the conv stack once per distinct particle-free map (U maps, U << B in a PPO minibatch);
  2. the stack again over windows around the particles: per voxel holding particles, the (2r - 1)^3 input that
     feeds the r^3 output voxels it can change, or one larger window around all of a sample's particles where
     they lie close together (`plan`), each window's start clamped to stay inside the map;
  3. the Linear split by linearity: once over each map's output, plus once per sample over the difference the
     windows make (a voxel in several windows of one sample counted once), then what follows the Linear.
Every value comes from the same layers on the same inputs, so logits, values and all gradients equal the dense
network's up to float rounding (autograd differentiates the gathers and the index_put; tests/test_windows.py).
The particles are read off the observation itself (paper: value >= 2; channels: the count channel), so the
trainer needs nothing new. Only forwards with gradients use it (model.ActorCritic): a rollout step holds each
map once, and there the dense stack was faster (docs/performance.md).
"""

from __future__ import annotations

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
    """Tensors kept from one minibatch to the next. The Linear's per-sample input and its gradient are (B, c2 O^3)
    floats, 134 MB for exp2's 1,024-sample minibatch: a fresh one costs about as much in page faults as the product
    that fills it (experiments/probe_kept_buffers.py; docs/performance.md)."""

    def __init__(self):
        self._tensors: dict[str, torch.Tensor] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype: torch.dtype, device: torch.device) -> torch.Tensor:
        kept = self._tensors.get(name)
        if kept is None or kept.shape != shape or kept.dtype != dtype or kept.device != device:
            kept = self._tensors[name] = torch.empty(shape, dtype=dtype, device=device)
        return kept


class ScatteredLinear(torch.autograd.Function):
    """x W^T for x (B, C, T) that is zero except `change` (N, C) at (row, :, voxel), both in buffers of a
    Workspace. The same products autograd runs for `linear(x)`; the backward's gradient of x is written into a kept
    buffer and only its (row, :, voxel) entries are read. A kept x saved for one backward and overwritten by the
    next forward before it ran would be caught by autograd's version check, not used."""

    @staticmethod
    def forward(ctx, change, weight, row, voxel, workspace: Workspace, shape):
        x = workspace.get("x", shape, change.dtype, change.device)
        x.zero_()
        x[row, :, voxel] = change
        ctx.save_for_backward(weight, row, voxel, x)
        ctx.workspace = workspace
        return x.flatten(1) @ weight.t()

    @staticmethod
    def backward(ctx, grad):
        weight, row, voxel, x = ctx.saved_tensors
        grad = grad.to(x.dtype)
        grad_weight = grad.t() @ x.flatten(1) if ctx.needs_input_grad[1] else None
        grad_x = ctx.workspace.get("grad_x", (x.shape[0], weight.shape[1]), x.dtype, x.device)
        torch.mm(grad, weight, out=grad_x)
        return grad_x.view(x.shape)[row, :, voxel], grad_weight, None, None, None, None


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
    channels = per_map.shape[1]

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
    # output there). The first product runs once per map; only the second is per sample, over a tensor that is
    # zero outside the windows (the dense gather of every sample's map output, and its backward, are saved).
    change = values - per_map[inverse[row], :, voxel].to(values.dtype)
    per_sample = ScatteredLinear.apply(change, linear.weight.to(change.dtype), row, voxel, workspace or Workspace(),
                                       (b, channels, total))
    return after(linear(per_map.flatten(1))[inverse] + per_sample)
