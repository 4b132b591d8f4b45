"""An exact planner over joint swarm states, for one map and one start set (docs/baselines.md).

Particles do not interact in `SwarmEnv.step`: under one action each particle moves (or is refused) by its
own voxel alone. So the joint dynamics are P copies of one single-particle automaton driven by the same
input, and the whole search runs on two (V, A) tables built once per map, with exactly the env's rules:
per-axis clamping, `pass` / `block` obstacle modes, t absorbing (delivered particles are static).

The search is A* over multisets of particle voxels (sorted, so permuted swarms are one state; delivered
particles sit on t, the largest flat index, so they add no states), with cost lexicographic in
(collisions, steps), encoded as collisions * (horizon + 1) + steps. Plans are limited to `horizon`
actions (the env's max_steps), so a state keeps every label that is not dominated in both collisions
and steps: a label with more collisions but fewer steps can be the only one that still finishes in time.
The heuristic is (sum of per-particle minimum collisions, max of per-particle minimum steps), each
particle planned alone in the same automaton; it is admissible and consistent, so the first goal
label popped is optimal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import torch

from swarm_ppo.core.config import OBSTACLE_MODES, ORACLE_OBJECTIVES
from swarm_ppo.planning import cost_to_go
from swarm_ppo.planning.pathfinding.heap import heap_pop, heap_push

UNREACHABLE = 1 << 30  # distance-field value of voxels from which t cannot be reached
# Heap keys pack (f, h_steps, label) into one int64: ties on f pop the label closest to t first.
_LABEL_BITS = 28
_H_BITS = 8
_F_BITS = 63 - _LABEL_BITS - _H_BITS
_LABEL_MASK = (1 << _LABEL_BITS) - 1


@dataclass
class OracleResult:
    delivered: bool  # a plan delivering every particle within the horizon was found
    optimal: bool  # the search finished within budget: the plan is optimal, or no plan exists
    collisions: int  # of the plan; -1 without one
    steps: int  # actions in the plan; -1 without one
    actions: np.ndarray  # (steps,) int64 action indices into the move set
    expanded: int  # labels expanded


def transitions(obstacles: np.ndarray, moves: np.ndarray, mode: str,
                target: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One particle under each action, as `SwarmEnv.step` moves it (`cost_to_go.transitions` on one map).

    Returns next (V, A) int32 flat voxel and hit (V, A) int8 collisions (flat index x*Y*Z + y*Z + z).
    The target (flat index `target`; None: t, V-1) is absorbing and free of collisions, as delivered particles
    are static.
    """
    if mode not in OBSTACLE_MODES:
        raise ValueError(f"env.obstacles={mode!r} is not allowed; choose one of {', '.join(OBSTACLE_MODES)}")
    goal = None if target is None else torch.tensor([target])
    nxt, hit = cost_to_go.transitions(torch.from_numpy(obstacles)[None], torch.from_numpy(moves), mode, goal)
    return nxt[0].numpy().astype(np.int32), hit[0].numpy().astype(np.int8)


@numba.njit(cache=True)
def _fields(nxt, hit):
    num_voxels, num_actions = nxt.shape
    steps = np.full(num_voxels, UNREACHABLE, np.int32)
    collisions = np.full(num_voxels, UNREACHABLE, np.int32)
    steps[num_voxels - 1] = 0
    collisions[num_voxels - 1] = 0
    # Value iteration to the fixed point: the graph is tiny (V*A edges) and the sweep needs no reverse graph.
    # Sweeping from t (the largest flat index) down lets one sweep carry values along paths that head to t.
    changed = True
    while changed:
        changed = False
        for v in range(num_voxels - 1, -1, -1):
            for a in range(num_actions):
                w = nxt[v, a]
                if steps[w] + 1 < steps[v]:
                    steps[v] = steps[w] + 1
                    changed = True
                if collisions[w] + hit[v, a] < collisions[v]:
                    collisions[v] = collisions[w] + hit[v, a]
                    changed = True
    return steps, collisions


def distance_fields(nxt: np.ndarray, hit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V,) int32 fewest steps and (V,) int32 fewest collisions of one particle from each voxel to t.

    Each is minimised on its own (they may need different paths); UNREACHABLE where t cannot be reached.
    """
    return _fields(nxt, hit)


@numba.njit(cache=True)
def _grow(a, size):
    out = np.empty((size,) + a.shape[1:], a.dtype)
    out[: a.shape[0]] = a
    return out


@numba.njit(cache=True)
def _hash(states, row, p, mask):
    h = np.uint64(14695981039346656037)  # FNV-1a over the voxels of a sorted state
    for i in range(p):
        h = (h ^ np.uint64(states[row, i])) * np.uint64(1099511628211)
    return np.int64(h & np.uint64(mask))


@numba.njit(cache=True)
def _same(states, a, b, p):
    for i in range(p):
        if states[a, i] != states[b, i]:
            return False
    return True


@numba.njit(cache=True)
def _search(nxt, hit, min_steps, min_collisions, start, horizon, budget):
    num_voxels, num_actions = nxt.shape
    target = num_voxels - 1
    p = start.shape[0]
    big = horizon + 1
    int_max = np.iinfo(np.int32).max

    state_cap = 1024
    states = np.empty((state_cap, p), np.int32)  # sorted voxels; row n_states is the scratch row
    settled = np.empty(state_cap, np.int32)  # fewest steps of an expanded label of the state
    best_c = np.empty(state_cap, np.int32)  # lexicographically best label generated for the state
    best_s = np.empty(state_cap, np.int32)
    table_size = 4096
    table = np.full(table_size, -1, np.int32)
    n_states = 0

    label_cap = 4096
    lab_state = np.empty(label_cap, np.int32)
    lab_parent = np.empty(label_cap, np.int32)
    lab_action = np.empty(label_cap, np.int8)
    lab_c = np.empty(label_cap, np.int32)
    lab_s = np.empty(label_cap, np.int32)
    n_labels = 0
    heap = np.empty(4096, np.int64)
    size = 0
    expanded = 0
    no_plan = np.empty(0, np.int64)

    # the root: the start set, sorted
    for i in range(p):
        states[0, i] = start[i]
    for i in range(1, p):
        j = i
        while j > 0 and states[0, j - 1] > states[0, j]:
            tmp = states[0, j]
            states[0, j] = states[0, j - 1]
            states[0, j - 1] = tmp
            j -= 1
    hs = 0
    hc = 0
    for i in range(p):
        hs = max(hs, min_steps[states[0, i]])
        hc += min_collisions[states[0, i]]
    if hs > horizon:
        return False, True, -1, -1, no_plan, 0
    table[_hash(states, 0, p, table_size - 1)] = 0
    settled[0] = int_max
    best_c[0] = 0
    best_s[0] = 0
    n_states = 1
    lab_state[0] = 0
    lab_parent[0] = -1
    lab_action[0] = -1
    lab_c[0] = 0
    lab_s[0] = 0
    n_labels = 1
    size = heap_push(heap, size, (np.int64(hc * big + hs) << (_LABEL_BITS + _H_BITS))
                     | (np.int64(min(hs, 255)) << _LABEL_BITS))

    goal = -1
    exhausted = False
    while size > 0:
        key, size = heap_pop(heap, size)
        lab = key & _LABEL_MASK
        sid = lab_state[lab]
        c = lab_c[lab]
        s = lab_s[lab]
        if s >= settled[sid]:
            continue  # an expanded label of this state had no more collisions and no more steps
        settled[sid] = s
        if states[sid, 0] == target:
            goal = lab
            break
        if expanded >= budget or n_labels + num_actions >= (1 << _LABEL_BITS):
            exhausted = True
            break
        expanded += 1
        for a in range(num_actions):
            if n_states + 1 >= state_cap:
                state_cap *= 2
                states = _grow(states, state_cap)
                settled = _grow(settled, state_cap)
                best_c = _grow(best_c, state_cap)
                best_s = _grow(best_s, state_cap)
            row = n_states  # build the successor in the scratch row
            dc = 0
            for i in range(p):
                v = states[sid, i]
                states[row, i] = nxt[v, a]
                dc += hit[v, a]
            for i in range(1, p):
                j = i
                while j > 0 and states[row, j - 1] > states[row, j]:
                    tmp = states[row, j]
                    states[row, j] = states[row, j - 1]
                    states[row, j - 1] = tmp
                    j -= 1
            nc = c + dc
            ns = s + 1
            hs = 0
            hc = 0
            for i in range(p):
                hs = max(hs, min_steps[states[row, i]])
                hc += min_collisions[states[row, i]]
            if ns + hs > horizon:
                continue  # cannot finish within the horizon (also drops states that cannot reach t)
            slot = _hash(states, row, p, table_size - 1)
            while table[slot] >= 0 and not _same(states, table[slot], row, p):
                slot = (slot + 1) & (table_size - 1)
            nid = table[slot]
            if nid < 0:
                nid = row
                table[slot] = nid
                settled[nid] = int_max
                best_c[nid] = int_max
                best_s[nid] = int_max
                n_states += 1
                if 2 * n_states > table_size:  # keep the open-addressing table at most half full
                    table_size *= 2
                    table = np.full(table_size, -1, np.int32)
                    for k in range(n_states):
                        q = _hash(states, k, p, table_size - 1)
                        while table[q] >= 0:
                            q = (q + 1) & (table_size - 1)
                        table[q] = k
            elif ns >= settled[nid] or (best_c[nid] <= nc and best_s[nid] <= ns):
                continue  # dominated by a label already expanded or queued
            if nc < best_c[nid] or (nc == best_c[nid] and ns < best_s[nid]):
                best_c[nid] = nc
                best_s[nid] = ns
            if n_labels == label_cap:
                label_cap *= 2
                lab_state = _grow(lab_state, label_cap)
                lab_parent = _grow(lab_parent, label_cap)
                lab_action = _grow(lab_action, label_cap)
                lab_c = _grow(lab_c, label_cap)
                lab_s = _grow(lab_s, label_cap)
            new = n_labels
            lab_state[new] = nid
            lab_parent[new] = lab
            lab_action[new] = a
            lab_c[new] = nc
            lab_s[new] = ns
            n_labels += 1
            if size == heap.shape[0]:
                heap = _grow(heap, 2 * size)
            size = heap_push(heap, size, (np.int64(nc * big + ns + hc * big + hs) << (_LABEL_BITS + _H_BITS))
                             | (np.int64(min(hs, 255)) << _LABEL_BITS) | new)
    if goal < 0:
        return False, not exhausted, -1, -1, no_plan, expanded
    actions = np.empty(lab_s[goal], np.int64)
    lab = goal
    for i in range(lab_s[goal] - 1, -1, -1):
        actions[i] = lab_action[lab]
        lab = lab_parent[lab]
    return True, not exhausted, int(lab_c[goal]), int(lab_s[goal]), actions, expanded


@dataclass(frozen=True)
class Tables:
    """One map and target, ready for `search`: the single-particle tables with the target's id swapped to the
    largest (delivered particles sort last), and the distance fields the heuristic reads. They do not depend on the
    start set, so plans from many start sets (a controller's eight corners, every state of a DAgger round) share
    one."""

    shape: tuple[int, int, int]
    objective: str
    nxt: np.ndarray  # (V, A) int32 next voxel, relabelled
    hit: np.ndarray  # (V, A) int8 collisions under the env's rule, relabelled
    searched: np.ndarray  # the collisions the search minimises: `hit`, or none for objective="steps"
    min_steps: np.ndarray  # (V,) int32
    min_collisions: np.ndarray  # (V,) int32
    label: np.ndarray  # (V,) int32: new id of voxel i and voxel of new id i (the swap is its own inverse)


def prepare(obstacles: np.ndarray, moves: np.ndarray, mode: str, target=None,
            objective: str = "collisions") -> Tables:
    """`Tables` of one map for plans to `target` (the voxel (x, y, z); default t); arguments as in `solve`."""
    obstacles = np.asarray(obstacles, dtype=bool)
    if obstacles.ndim != 3:
        raise ValueError(f"obstacles must be one (X, Y, Z) map, got shape {obstacles.shape}")
    if objective not in ORACLE_OBJECTIVES:
        raise ValueError(f"objective={objective!r} is not allowed; choose one of {', '.join(ORACLE_OBJECTIVES)}")
    voxels = obstacles.size
    goal = voxels - 1
    if target is not None:
        target = np.asarray(target, dtype=np.int64).reshape(3)
        if (target < 0).any() or (target >= np.array(obstacles.shape)).any():
            raise ValueError(f"target must lie inside the map {obstacles.shape}, got {target.tolist()}")
        goal = int(np.ravel_multi_index(tuple(target), obstacles.shape))
    nxt, hit = transitions(obstacles, np.asarray(moves, dtype=np.int64), mode, goal)
    # The search keeps the target at the largest voxel id (delivered particles sort last): swap the ids of the
    # target and t. The swap is its own inverse, so new id i is old voxel label[i] and label[old] its new id.
    label = np.arange(voxels, dtype=np.int32)
    label[[goal, voxels - 1]] = label[[voxels - 1, goal]]
    nxt, hit = label[nxt[label]], hit[label]
    searched = hit if objective == "collisions" else np.zeros_like(hit)  # steps: every move costs the same
    min_steps, min_collisions = distance_fields(nxt, searched)
    return Tables(obstacles.shape, objective, nxt, hit, searched, min_steps, min_collisions, label)


def _start_ids(tables: Tables, starts: np.ndarray, horizon: int, budget: int) -> np.ndarray:
    """(P,) int32 the search's voxel ids of the start set (P, 3), after checking it and the search's limits."""
    starts = np.asarray(starts, dtype=np.int64).reshape(-1, 3)
    if (starts < 0).any() or (starts >= np.array(tables.shape)).any():
        raise ValueError(f"starts must lie inside the map {tables.shape}, got {starts.tolist()}")
    if horizon < 0 or budget < 1:
        raise ValueError(f"horizon={horizon} must be >= 0 and budget={budget} >= 1")
    p = len(starts)
    if (2 * p * horizon + 1) * (horizon + 1) >= 1 << _F_BITS:
        raise ValueError(f"{p} particles with horizon={horizon} overflow the heap key; shorten the horizon")
    return tables.label[np.ravel_multi_index(tuple(starts.T), tables.shape).astype(np.int32)]


def search(tables: Tables, starts: np.ndarray, horizon: int, budget: int = 200_000) -> OracleResult:
    """`solve` on prepared tables: the plan for the start set `starts` (P, 3) within `horizon` actions."""
    start = _start_ids(tables, starts, horizon, budget)
    nxt, hit, goal = tables.nxt, tables.hit, len(tables.nxt) - 1
    found, optimal, collisions, steps, actions, expanded = _search(nxt, tables.searched, tables.min_steps,
                                                                   tables.min_collisions, start, horizon, budget)
    if found and tables.objective == "steps":
        at, collisions = start.copy(), 0
        for a in actions:  # the plan's collisions under the real table; delivered particles are static
            moving = at != goal
            collisions += int(hit[at[moving], a].sum())
            at = np.where(moving, nxt[at, a], at)
    return OracleResult(bool(found), bool(optimal), collisions, steps, actions, int(expanded))


def solve(obstacles: np.ndarray, starts: np.ndarray, moves: np.ndarray, mode: str, horizon: int,
          budget: int = 200_000, target=None, objective: str = "collisions") -> OracleResult:
    """Fewest collisions, then fewest steps, to deliver every particle within `horizon` actions; with
    objective="steps" fewest steps alone (Min-Gathering, Becker et al. 2020: in `block` mode a refused move can
    be what gathers the swarm), its collisions counted afterwards.

    obstacles: (X, Y, Z) bool map; starts: (P, 3) particle voxels; moves: (A, 3) the env's move set;
    mode: the env's obstacle mode; horizon: the env's max_steps; budget: labels expanded before giving up
    (then delivered=False and optimal=False: no plan was found, none was ruled out); target: the voxel
    (x, y, z) to deliver to, default t.
    """
    return search(prepare(obstacles, moves, mode, target, objective), starts, horizon, budget)


def optimal_first_actions(tables: Tables, starts: np.ndarray, horizon: int, budget: int = 200_000
                          ) -> np.ndarray | None:
    """(A,) bool: every action that begins an optimal plan from the start set `starts` (P, 3) within `horizon`
    actions (`search` returns one of them). By Bellman's equation on the search's own cost (collisions, then steps;
    steps alone for objective="steps"): action a is optimal iff its collisions plus those of the optimum from its
    successor within horizon - 1, and one step plus that optimum's steps, equal the optimum from the start.
    Each successor is searched within the optimum's steps - 1 only, which decides the same: no plan from it within
    horizon - 1 beats (optimum - its first move) (the start would then have a better one), and a plan that equals
    it fits in those steps. Successors whose heuristic bound exceeds the optimum are not searched. None where no
    plan delivers, where the start set is delivered already, or where a search does not finish within `budget`
    (the set would not be exact)."""
    start = _start_ids(tables, starts, horizon, budget)
    nxt, searched, min_steps, min_collisions = tables.nxt, tables.searched, tables.min_steps, tables.min_collisions

    def optimum(at: np.ndarray, steps: int) -> tuple[int, int] | None | bool:  # False: the search did not finish
        found, finished, c, s, _, _ = _search(nxt, searched, min_steps, min_collisions, at, steps, budget)
        return False if not finished else ((c, s) if found else None)

    best = optimum(start, horizon)
    if not best or best[1] == 0:
        return None
    allowed = np.zeros(nxt.shape[1], dtype=bool)
    seen: dict[tuple[int, ...], tuple[int, int] | None | bool] = {}
    for a in range(nxt.shape[1]):
        after = np.sort(nxt[start, a])  # delivered particles stay on the target, which is absorbing
        first = int(searched[start, a].sum())  # the target's row of `searched` is zero
        if (first + int(min_collisions[after].sum()), 1 + int(min_steps[after].max())) > best:
            continue  # even the heuristic's bound from the successor is worse than the optimum
        key = tuple(after.tolist())
        if key not in seen:
            seen[key] = optimum(after, best[1] - 1)
        rest = seen[key]
        if rest is False:
            return None
        allowed[a] = rest is not None and (first + rest[0], 1 + rest[1]) == best
    return allowed
