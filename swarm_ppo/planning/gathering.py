"""Classical plans that gather a swarm with one uniform input (docs/baselines.md).

- `corner_sequence`: the shortest push that clamps every start into the paper's corner t.

The plans for any target (issue 22) each work on one map and one start set, on the single-particle tables of
`oracle.transitions` (the env's own movement rule, the target absorbing), and return an action sequence cut at
the horizon:

- `compaction_plan` (`pass` mode): push the swarm into a corner of the map, where the clamp stacks every
  particle on one voxel, then move the stack along one particle's best route to the target. Of the eight corners it
  takes the one whose whole plan has the fewest collisions, then steps.
- `collect_pairs_plan` (Mahadev, Krupke, Reinhardt, Fekete, Becker, CASE 2016): while the undelivered particles
  stand on more than one voxel, take the closest pair (L1) and apply the shortest action sequence that brings those
  two onto one voxel (a breadth-first search over pairs of voxels; the border, `block` obstacles and the absorbing
  target are what can merge them); a pair that cannot merge has its farther particle delivered alone. Then the
  stack moves to the target as one.
"""

from __future__ import annotations

import functools
import hashlib
import itertools

import numba
import numpy as np

from swarm_ppo.planning.oracle import Tables, prepare, search


def corner_sequence(moves: np.ndarray, size) -> np.ndarray:
    """(L,) int64 shortest action sequence that clamps every start into t = size - 1.

    After a sequence of moves, coordinate k of the particle that started at the origin (always in the
    start set) is at most the number of moves with a positive k component, so a sequence that works needs
    at least n_k - 1 of those per axis. Replacing each move by its positive part (itself a move in every
    set of `swarm_ppo.core.moves`) keeps a sequence working, and with non-negative moves that bound suffices:
    the clamp holds every particle at t_k once it has had n_k - 1 pushes. So the shortest sequence is a
    smallest multiset of non-negative moves covering (n-1, m-1, l-1), found by dynamic programming.
    """
    return push_sequence(moves, tuple(int(n) - 1 for n in size))


def push_sequence(moves: np.ndarray, need) -> np.ndarray:
    """(L,) int64 fewest actions whose moves, counting only those with no negative component, push axis k at least
    need[k] times (`corner_sequence`'s argument, for any corner: flip the moves' signs toward it first)."""
    moves = tuple(tuple(int(c) for c in m) for m in moves)
    return np.array(_cover(moves, tuple(int(n) for n in need)), dtype=np.int64)


def _pushes(moves: tuple) -> list[tuple[int, tuple]]:
    return [(a, m) for a, m in enumerate(moves) if min(m) >= 0]


def _rest(r: tuple, m: tuple) -> tuple:
    return tuple(max(x - y, 0) for x, y in zip(r, m, strict=True))


# moves -> (box, fewest, choice): fewest[r], the fewest non-negative moves covering the residual requirement r, and
# choice[r], the action a push takes there (-1 at r = 0), for every r in the box. They do not depend on the requirement
# a push starts from, so one pair of tables per move set serves every push; they grow to the largest requirement asked
# (plans from a DAgger round's scattered swarms ask many).
_FEWEST: dict[tuple, tuple[tuple, np.ndarray, np.ndarray]] = {}


def _push_tables(moves: tuple, need: tuple) -> tuple[np.ndarray, np.ndarray]:
    box, fewest, choice = _FEWEST.get(moves, ((-1,) * len(need), None, None))
    if fewest is not None and all(n <= b for n, b in zip(need, box, strict=True)):
        return fewest, choice
    box = tuple(max(n, b) for n, b in zip(need, box, strict=True))
    pushes = _pushes(moves)
    actions = np.array([a for a, _ in pushes], dtype=np.int64)
    fewest, choice = _tables_of_pushes(np.array([m for _, m in pushes], dtype=np.int64).reshape(-1, 3), actions, *box)
    _FEWEST[moves] = box, fewest, choice
    return fewest, choice


@numba.njit(cache=True)
def _tables_of_pushes(pushes, actions, bx, by, bz):
    """(bx+1, by+1, bz+1) int64 tables fewest and choice. fewest[r] = 1 + min over the pushes m that push an axis
    still short of r of fewest[max(r - m, 0)]; lexicographic order reaches every max(r - m, 0) before
    r. choice[r]: among the pushes reaching that minimum, the one pushing the axes with the most left to go (the
    largest r . m; the swarm travels near the diagonal), the lowest action on ties."""
    fewest = np.zeros((bx + 1, by + 1, bz + 1), dtype=np.int64)
    choice = np.full((bx + 1, by + 1, bz + 1), -1, dtype=np.int64)
    for x in range(bx + 1):
        for y in range(by + 1):
            for z in range(bz + 1):
                if x == 0 and y == 0 and z == 0:
                    continue
                best = -1
                for k in range(len(pushes)):
                    mx, my, mz = pushes[k, 0], pushes[k, 1], pushes[k, 2]
                    if (x > 0 and mx > 0) or (y > 0 and my > 0) or (z > 0 and mz > 0):
                        rest = fewest[max(x - mx, 0), max(y - my, 0), max(z - mz, 0)]
                        if best < 0 or rest < best:
                            best = rest
                fewest[x, y, z] = best + 1
                top = -1
                for k in range(len(pushes)):  # pushes are in action order: a strictly larger r . m replaces
                    mx, my, mz = pushes[k, 0], pushes[k, 1], pushes[k, 2]
                    if not ((x > 0 and mx > 0) or (y > 0 and my > 0) or (z > 0 and mz > 0)):
                        continue
                    if fewest[max(x - mx, 0), max(y - my, 0), max(z - mz, 0)] == best:
                        along = x * mx + y * my + z * mz
                        if along > top:
                            top, choice[x, y, z] = along, actions[k]
    return fewest, choice


@functools.lru_cache(maxsize=4096)
def _cover(moves: tuple, need: tuple) -> tuple:
    _, choice = _push_tables(moves, need)
    sequence, r = [], need
    while any(r):
        a = int(choice[r])
        sequence.append(a)
        r = _rest(r, moves[a])
    return tuple(sequence)


def _flat(voxels: np.ndarray, shape) -> np.ndarray:
    return np.ravel_multi_index(tuple(np.asarray(voxels, dtype=np.int64).reshape(-1, 3).T), shape)


def _apply(nxt: np.ndarray, hit: np.ndarray, at: np.ndarray, actions, goal: int) -> tuple[np.ndarray, int]:
    """Particles at flat voxels `at` (P,) after `actions`: where they end, and the collisions on the way (delivered
    particles are static and collide no more)."""
    at, collisions = at.copy(), 0
    for a in actions:
        moving = at != goal
        collisions += int(hit[at[moving], a].sum())
        at = np.where(moving, nxt[at, a], at)
    return at, collisions


class _Key:
    """An array by value, as a cache key (a map's obstacles, a move set): equal by shape, dtype and a 128-bit digest
    of the contents, so the thousands of kept routes of a map do not each hold a copy of it."""

    __slots__ = ("array", "_value", "_hash")

    def __init__(self, array: np.ndarray):
        self.array = np.ascontiguousarray(array)
        digest = hashlib.blake2b(self.array.tobytes(), digest_size=16).digest()
        self._value = (self.array.shape, self.array.dtype.str, digest)
        self._hash = hash(self._value)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, _Key) and self._value == other._value


# Per-map tables (`transitions`, the oracle's search `Tables`), least recently used first; bounded in bytes, since
# a 40^3 map's take 4-9 MB with 12 moves and a DAgger round keeps one map per environment in use (64 by default).
_TABLES: dict[tuple, tuple[object, int]] = {}
_TABLES_BYTES = 512 << 20


def _kept(key: tuple, make):
    """The value kept under `key`, or `make()` kept now: plans made from every state of an episode, and the eight
    corners of one plan, ask for the same map's tables."""
    value, size = _TABLES.pop(key, (None, 0))
    if value is None:
        value = make()
        arrays = value if isinstance(value, tuple) else tuple(vars(value).values())
        size = sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
    _TABLES[key] = value, size  # now the most recently used
    while len(_TABLES) > 1 and sum(size for _, size in _TABLES.values()) > _TABLES_BYTES:
        del _TABLES[next(iter(_TABLES))]
    return value


def _where(target) -> tuple[int, int, int]:
    return tuple(int(c) for c in np.asarray(target).reshape(3))


def _search_tables(obstacles: _Key, moves: _Key, mode: str, target: tuple) -> Tables:
    """The oracle's search tables of one map and target, kept: every route to that target shares them."""
    return _kept(("search", obstacles, moves, mode, target),
                 lambda: prepare(obstacles.array, moves.array, mode, target))


def _tables(obstacles: _Key, moves: _Key, mode: str, target: tuple) -> tuple[np.ndarray, np.ndarray]:
    """`transitions` of one map and target (the target absorbing), kept: the search tables' own with the ids of
    the target and t swapped back (the swap is its own inverse), so a map's tables are built once."""
    def unswap():
        t = _search_tables(obstacles, moves, mode, target)
        return t.label[t.nxt[t.label]], t.hit[t.label]
    return _kept(("transitions", obstacles, moves, mode, target), unswap)


# (map, start, target, moves, mode) -> (horizon, route or None) of the last finished search; bounded by clearing.
_ROUTES: dict[tuple, tuple[int, np.ndarray | None]] = {}
_ROUTES_KEPT = 1 << 16  # a route is a few hundred bytes


def _route(obstacles, start: np.ndarray, target, moves, mode, horizon) -> np.ndarray | None:
    """One particle's fewest-collision, then fewest-step actions from `start` (3,) to the target within `horizon`
    actions, or None. Kept per map, start and target, because plans made from every state of an episode ask for
    the same routes under shrinking horizons: an optimal route within a longer horizon that fits this one is
    optimal within it too (a shorter horizon only removes candidates), and none within a longer horizon means none
    within this one. Only finished searches are kept (a search cut by the oracle's budget proves nothing); the
    search tables of a map and target are shared by every start (`_kept`)."""
    horizon = max(horizon, 0)
    grid, move_set, where = _Key(obstacles), _Key(moves), _where(target)
    key = (grid, tuple(int(c) for c in start), where, move_set, mode)
    known = _ROUTES.get(key)
    if known is not None and known[0] >= horizon and (known[1] is None or len(known[1]) <= horizon):
        return known[1]
    result = search(_search_tables(grid, move_set, mode, where), start[None], horizon)
    route = result.actions if result.delivered else None
    if result.optimal and (known is None or horizon > known[0]):
        if len(_ROUTES) >= _ROUTES_KEPT:
            _ROUTES.clear()
        _ROUTES[key] = (horizon, route)
    return route


def compaction_plan(obstacles: np.ndarray, starts: np.ndarray, target, moves: np.ndarray, horizon: int) -> np.ndarray:
    """`pass` mode: the best corner compaction followed by one route to the target (module doc), at most
    `horizon` actions."""
    shape, upper = obstacles.shape, np.array(obstacles.shape) - 1
    goal, at = int(_flat(target, shape)[0]), _flat(starts, shape)
    nxt, hit = _tables(_Key(obstacles), _Key(moves), "pass", _where(target))
    best = None
    for corner in itertools.product(*[(0, u) for u in upper]):
        signs = np.where(np.array(corner) > 0, 1, -1)
        need = tuple(int(n) for n in np.abs(np.array(corner) - starts).max(0))
        push = list(push_sequence(moves * signs, need))
        stacked, hits = _apply(nxt, hit, at, push, goal)
        left = stacked[stacked != goal]
        route = [] if len(left) == 0 else _route(obstacles, np.array(corner), target, moves, "pass",
                                                 horizon - len(push))
        if route is None:
            continue
        _, route_hits = _apply(nxt, hit, stacked, route, goal)
        cost = (hits + route_hits, len(push) + len(route))
        if best is None or cost < best[0]:
            best = cost, push + list(route)
    return np.array([] if best is None else best[1][:horizon], dtype=np.int64)


@numba.njit(cache=True)
def _merge_search(nxt, p, q):
    """Fewest actions that bring particles at voxels p and q onto one voxel, by breadth-first search over
    unordered pairs (a, b), a < b; empty when none exists. Memory: 17 bytes per ordered pair of voxels, 17 MB on
    10^3 maps and 1.1 GB on 20^3."""
    num_voxels, num_actions = nxt.shape
    parent = np.full(num_voxels * num_voxels, -1, np.int64)
    via = np.zeros(num_voxels * num_voxels, np.int8)
    start = min(p, q) * num_voxels + max(p, q)
    parent[start] = start
    queue = np.empty(num_voxels * num_voxels, np.int64)
    head, tail = 0, 1
    queue[0] = start
    while head < tail:
        state = queue[head]
        head += 1
        a, b = state // num_voxels, state % num_voxels
        for act in range(num_actions):
            a2, b2 = nxt[a, act], nxt[b, act]
            if a2 == b2:  # merged: walk back to the start
                length, walk = 1, state
                while walk != start:
                    length += 1
                    walk = parent[walk]
                out = np.empty(length, np.int64)
                out[length - 1] = act
                for i in range(length - 2, -1, -1):
                    out[i] = via[state]
                    state = parent[state]
                return out
            key = min(a2, b2) * num_voxels + max(a2, b2)
            if parent[key] < 0:
                parent[key] = state
                via[key] = act
                queue[tail] = key
                tail += 1
    return np.zeros(0, np.int64)


def collect_pairs_plan(obstacles: np.ndarray, starts: np.ndarray, target, moves: np.ndarray, mode: str,
                       horizon: int) -> np.ndarray:
    """Collect pairs, then move (module doc), at most `horizon` actions."""
    shape = obstacles.shape
    goal = int(_flat(target, shape)[0])
    nxt, hit = _tables(_Key(obstacles), _Key(moves), mode, _where(target))
    at, plan = _flat(starts, shape), []
    while len(plan) < horizon:
        left = np.unique(at[at != goal])
        if len(left) == 0:
            break
        if len(left) == 1:
            route = _route(obstacles, np.array(np.unravel_index(left[0], shape)), target, moves, mode,
                           horizon - len(plan))
            plan += [] if route is None else list(route)
            break
        coords = np.stack(np.unravel_index(left, shape), -1)  # (K, 3)
        gaps = np.abs(coords[:, None] - coords[None]).sum(-1) + np.eye(len(left), dtype=np.int64) * (1 << 40)
        i, j = np.unravel_index(gaps.argmin(), gaps.shape)
        step = list(_merge_search(nxt.astype(np.int64), int(left[i]), int(left[j])))
        if not step:  # this pair never meets: deliver the farther of the two alone (the target absorbs it)
            far = max((i, j), key=lambda k: np.abs(coords[k] - np.asarray(target)).sum())
            step = _route(obstacles, coords[far], target, moves, mode, horizon - len(plan))
            if step is None:
                break
            step = list(step)
        plan += step
        at, _ = _apply(nxt, hit, at, step, goal)
    return np.array(plan[:horizon], dtype=np.int64)
