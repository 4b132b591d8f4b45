"""The binary heaps, compiled with numba: `heap_push`/`heap_pop` over packed int64 keys (the joint-state search
of `swarm_ppo.planning.oracle`), and the planner's heap of (f, h, voxel id) entries in three parallel arrays
(`_push`, `_pop`, `_grown`), which A*, Dijkstra and jump-point search share. Planner entries are ordered by
(f, h, voxel id): ties on f pop the entry closest to the goal first, which keeps A* from flooding the
equal-cost plateaus of a grid, and the voxel id makes the order total, so results are deterministic."""

from __future__ import annotations

import numba
import numpy as np

HEAP_ENTRY_BYTES = 8 + 8 + 4  # f and h (int64 cost units), voxel id (uint32)


# ---------------------------------------------------------------- the packed int64 heap of swarm_ppo.planning.oracle
@numba.njit(cache=True, inline="always")
def heap_push(heap, size, key):
    i = size
    heap[i] = key
    while i > 0:
        parent = (i - 1) >> 1
        if heap[parent] <= key:
            break
        heap[i] = heap[parent]
        i = parent
    heap[i] = key
    return size + 1


@numba.njit(cache=True, inline="always")
def heap_pop(heap, size):
    top = heap[0]
    size -= 1
    last = heap[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap[child + 1] < heap[child]:
            child += 1
        if heap[child] >= last:
            break
        heap[i] = heap[child]
        i = child
    heap[i] = last
    return top, size


# ---------------------------------------------------------------- the planner's (f, h, voxel) heap
@numba.njit(cache=True, inline="always")
def _before(fa, ha, na, fb, hb, nb):
    return fa < fb or (fa == fb and (ha < hb or (ha == hb and na < nb)))


@numba.njit(cache=True, inline="always")
def _push(hf, hh, hn, size, f, h, n):
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(f, h, n, hf[parent], hh[parent], hn[parent]):
            break
        hf[i], hh[i], hn[i] = hf[parent], hh[parent], hn[parent]
        i = parent
    hf[i], hh[i], hn[i] = f, h, n
    return size + 1


@numba.njit(cache=True, inline="always")
def _pop(hf, hh, hn, size):
    """Removes the first entry; returns its voxel id and the new size."""
    top = hn[0]
    size -= 1
    lf, lh, ln = hf[size], hh[size], hn[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _before(hf[child + 1], hh[child + 1], hn[child + 1], hf[child], hh[child], hn[child]):
            child += 1
        if not _before(hf[child], hh[child], hn[child], lf, lh, ln):
            break
        hf[i], hh[i], hn[i] = hf[child], hh[child], hn[child]
        i = child
    hf[i], hh[i], hn[i] = lf, lh, ln
    return top, size


@numba.njit(cache=True)
def _grown(hf, hh, hn, size):
    """The heap arrays doubled, their first `size` entries copied: the workspace keeps the larger arrays for
    later searches."""
    hf2, hh2, hn2 = np.empty(2 * size, hf.dtype), np.empty(2 * size, hh.dtype), np.empty(2 * size, hn.dtype)
    hf2[:size], hh2[:size], hn2[:size] = hf, hh, hn
    return hf2, hh2, hn2
