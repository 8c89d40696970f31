r"""From edge probabilities to a usable structural dependency graph.

The edge decoder gives :math:`\rho_{ij} = P(\text{object } i \text{ rests on object } j)` for
every ordered pair. This module turns that matrix into the graph the planner needs:

1. **Threshold** (:func:`threshold_edges`): keep the pairs with :math:`\rho_{ij} > t^*`.
2. **Cycle repair** (:func:`break_cycles`): a thresholded graph may contain a cycle (a
   prediction error: every real structure is buildable). The paper stops with a "Circular
   Dependency Failure"; here, while a cycle remains, the least-confident edge *on that cycle* is
   dropped. Only edges that lie on a cycle can ever be dropped. Afterwards every dropped edge is
   offered back, most confident first, and re-inserted when it no longer closes a cycle, so no
   edge is dropped needlessly. The repair is reported (:class:`CycleRepair`).
3. **Levels** (:func:`topological_levels`): the hierarchy id
   :math:`k_i = 0` for objects with no support, else :math:`1 + \max_{j:\, i \to j} k_j`
   (longest-path layering of the topological order): every object is placed in the earliest
   round in which all its supports stand.
4. **Independent substructures** (:func:`weak_components`): weakly connected components; objects
   of different components never constrain each other, so two arms can work on them in parallel.

Node indices are positions in the probability matrix; :class:`DependencyGraph` carries the object
ids they stand for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from scl.core.errors import SclError

__all__ = [
    "CircularDependencyError",
    "CycleRepair",
    "DependencyGraph",
    "break_cycles",
    "build_dependency_graph",
    "find_cycle",
    "graph_from_edges",
    "threshold_edges",
    "topological_levels",
    "weak_components",
]

WeightedEdge = tuple[int, int, float]


class CircularDependencyError(SclError):
    """The dependency graph has a cycle and repair was not allowed (the paper's failure)."""


@dataclass(frozen=True)
class CycleRepair:
    """What the cycle repair did.

    Attributes:
        dropped: ``(a, b, confidence)`` of every edge removed to make the graph acyclic (object
            ids), least confident first.
        cycles_found: Number of cycles that had to be broken.
    """

    dropped: tuple[tuple[int, int, float], ...] = ()
    cycles_found: int = 0

    @property
    def repaired(self) -> bool:
        """Whether the thresholded graph had a cycle (and edges were dropped)."""
        return bool(self.dropped)

    def to_dict(self) -> dict[str, object]:
        return {
            "repaired": self.repaired,
            "cycles_found": self.cycles_found,
            "dropped_edges": [[a, b, round(c, 6)] for a, b, c in self.dropped],
        }


@dataclass(frozen=True)
class DependencyGraph:
    """An acyclic structural dependency graph over object ids.

    Attributes:
        ids: Object id of every node (node order of the probability matrix).
        edges: ``(a, b)`` object ids, *a rests on b*, sorted.
        confidence: Probability of each edge in ``edges`` (same order).
        threshold: The :math:`t^*` that produced it (``nan`` for a given graph).
        repair: Which edges the cycle repair dropped.
        levels: Hierarchy id of every node, in node order.
        components: Weakly connected components as tuples of object ids, ordered by their
            smallest node index.
    """

    ids: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    confidence: tuple[float, ...]
    threshold: float
    repair: CycleRepair
    levels: tuple[int, ...]
    components: tuple[tuple[int, ...], ...]

    @property
    def level_of(self) -> dict[int, int]:
        """Object id -> hierarchy id."""
        return dict(zip(self.ids, self.levels, strict=True))

    @property
    def component_of(self) -> dict[int, int]:
        """Object id -> component index."""
        return {oid: c for c, comp in enumerate(self.components) for oid in comp}

    @property
    def num_levels(self) -> int:
        return 1 + max(self.levels, default=-1)

    def adjacency(self) -> np.ndarray:
        """``(N, N)`` bool matrix in node order, ``A[i, j]``: node i rests on node j."""
        index = {oid: k for k, oid in enumerate(self.ids)}
        A = np.zeros((len(self.ids), len(self.ids)), dtype=bool)
        for a, b in self.edges:
            A[index[a], index[b]] = True
        return A


def threshold_edges(prob: ArrayLike, threshold: float) -> list[WeightedEdge]:
    """Pairs ``(i, j, rho_ij)`` with ``rho_ij > threshold``, ``i != j`` (node indices)."""
    p = np.asarray(prob, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] != p.shape[1]:
        raise ValueError(f"expected a square probability matrix, got shape {p.shape}")
    mask = p > threshold
    np.fill_diagonal(mask, False)
    i, j = np.nonzero(mask)
    return [(int(a), int(b), float(p[a, b])) for a, b in zip(i, j, strict=True)]


def _successors(n: int, edges: Sequence[tuple[int, int]]) -> list[list[int]]:
    succ: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        succ[a].append(b)
    for s in succ:
        s.sort()
    return succ


def find_cycle(n: int, edges: Sequence[tuple[int, int]]) -> list[tuple[int, int]] | None:
    """The edges of one directed cycle (in cycle order), or ``None`` when the graph is acyclic.

    Iterative depth-first search from the nodes in index order, so the result is deterministic.
    """
    succ = _successors(n, edges)
    state = [0] * n  # 0 new, 1 on stack, 2 done
    parent = [-1] * n
    for start in range(n):
        if state[start]:
            continue
        stack = [(start, iter(succ[start]))]
        state[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                state[node] = 2
                stack.pop()
            elif state[nxt] == 1:
                cycle = [(node, nxt)]
                cur = node
                while cur != nxt:
                    cycle.append((parent[cur], cur))
                    cur = parent[cur]
                cycle.reverse()
                return cycle
            elif state[nxt] == 0:
                parent[nxt] = node
                state[nxt] = 1
                stack.append((nxt, iter(succ[nxt])))
    return None


def _reaches(succ: list[list[int]], src: int, dst: int) -> bool:
    seen = {src}
    todo = [src]
    while todo:
        u = todo.pop()
        if u == dst:
            return True
        for v in succ[u]:
            if v not in seen:
                seen.add(v)
                todo.append(v)
    return False


def break_cycles(
    n: int, edges: Sequence[WeightedEdge]
) -> tuple[list[WeightedEdge], list[WeightedEdge], int]:
    """Make a weighted directed graph acyclic by dropping least-confident cycle edges.

    While a cycle exists, the edge of smallest confidence on it (ties: the later pair in
    ``(i, j)`` order) is removed. Then the removed edges are tried again, most confident first,
    and kept when they close no cycle.

    Args:
        n: Number of nodes.
        edges: ``(i, j, confidence)``; duplicate pairs are not allowed.

    Returns:
        ``(kept, dropped, cycles_found)``; ``kept`` is sorted by pair, ``dropped`` by
        ascending confidence.
    """
    conf = {}
    for i, j, c in edges:
        if not (0 <= i < n and 0 <= j < n) or i == j:
            raise ValueError(f"bad edge ({i}, {j}) for {n} nodes")
        if (i, j) in conf:
            raise ValueError(f"duplicate edge ({i}, {j})")
        conf[(i, j)] = float(c)
    live = dict(conf)
    removed: list[tuple[int, int]] = []
    cycles = 0
    while True:
        cycle = find_cycle(n, list(live))
        if cycle is None:
            break
        cycles += 1
        weakest = min(cycle, key=lambda e: (live[e], -e[0], -e[1]))
        del live[weakest]
        removed.append(weakest)
    dropped: list[tuple[int, int]] = []
    succ = _successors(n, list(live))
    for e in sorted(removed, key=lambda e: (-conf[e], e)):
        a, b = e
        if _reaches(succ, b, a):  # a -> b would close a cycle
            dropped.append(e)
        else:
            live[e] = conf[e]
            succ[a].append(b)
    kept = [(a, b, live[(a, b)]) for a, b in sorted(live)]
    dropped_w = sorted(((a, b, conf[(a, b)]) for a, b in dropped), key=lambda t: (t[2], t[:2]))
    return kept, dropped_w, cycles


def topological_levels(n: int, edges: Sequence[tuple[int, int]]) -> list[int]:
    """Hierarchy id of every node: 0 without supports, else 1 + the highest support's id.

    ``edges`` are ``(i, j)``: *i rests on j*. Raises :class:`CircularDependencyError` on a
    cycle.
    """
    indegree = [0] * n  # supports of a node not yet processed
    dependants: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        dependants[b].append(a)
        indegree[a] += 1
    level = [0] * n
    ready = [v for v in range(n) if indegree[v] == 0]
    done = 0
    while ready:
        v = ready.pop()
        done += 1
        for a in dependants[v]:
            level[a] = max(level[a], level[v] + 1)
            indegree[a] -= 1
            if indegree[a] == 0:
                ready.append(a)
    if done != n:
        cycle = find_cycle(n, edges)
        where = f" through node {cycle[0][0]}" if cycle else ""
        raise CircularDependencyError(f"circular dependency{where}")
    return level


def weak_components(n: int, edges: Sequence[tuple[int, int]]) -> list[list[int]]:
    """Weakly connected components (node index lists, each sorted), ordered by first node."""
    parent = list(range(n))

    def root(v: int) -> int:
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b in edges:
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, list[int]] = {}
    for v in range(n):
        groups.setdefault(root(v), []).append(v)
    return sorted(groups.values(), key=lambda g: g[0])


def build_dependency_graph(
    prob: ArrayLike,
    ids: Sequence[int] | None = None,
    threshold: float = 0.5,
    repair: bool = True,
) -> DependencyGraph:
    """Threshold an edge-probability matrix, repair cycles, compute levels and components.

    Args:
        prob: ``(N, N)`` probabilities, ``prob[i, j]`` = P(node i rests on node j); the
            diagonal is ignored.
        ids: Object id of every node (default ``0..N-1``).
        threshold: :math:`t^*`; an edge needs ``prob > threshold``.
        repair: Break cycles (see the module docstring); ``False`` raises
            :class:`CircularDependencyError` instead, as the paper's planner does.
    """
    p = np.asarray(prob, dtype=np.float64)
    n = p.shape[0] if p.ndim == 2 else -1
    ids = tuple(range(n)) if ids is None else tuple(int(v) for v in ids)
    if len(ids) != n or len(set(ids)) != n:
        raise ValueError(f"need {n} distinct ids for a {p.shape} matrix, got {len(ids)}")
    weighted = threshold_edges(p, threshold)
    kept, dropped, cycles = break_cycles(n, weighted)
    if dropped and not repair:
        raise CircularDependencyError(
            f"circular dependency among objects {sorted({ids[a] for a, _, _ in dropped})} "
            f"at threshold {threshold:g}"
        )
    pairs = [(a, b) for a, b, _ in kept]
    levels = topological_levels(n, pairs)
    comps = weak_components(n, pairs)
    return DependencyGraph(
        ids=ids,
        edges=tuple((ids[a], ids[b]) for a, b in pairs),
        confidence=tuple(c for _, _, c in kept),
        threshold=float(threshold),
        repair=CycleRepair(tuple((ids[a], ids[b], c) for a, b, c in dropped), cycles),
        levels=tuple(levels),
        components=tuple(tuple(ids[v] for v in comp) for comp in comps),
    )


def graph_from_edges(ids: Sequence[int], edges: Sequence[tuple[int, int]]) -> DependencyGraph:
    """A :class:`DependencyGraph` from known edges (object ids), e.g. the ground truth.

    Raises :class:`CircularDependencyError` when the edges form a cycle.
    """
    ids = tuple(int(v) for v in ids)
    index = {oid: k for k, oid in enumerate(ids)}
    try:
        pairs = sorted({(index[a], index[b]) for a, b in edges})
    except KeyError as exc:
        raise ValueError(f"edge names unknown object {exc.args[0]}") from None
    levels = topological_levels(len(ids), pairs)
    comps = weak_components(len(ids), pairs)
    return DependencyGraph(
        ids=ids,
        edges=tuple((ids[a], ids[b]) for a, b in pairs),
        confidence=tuple(1.0 for _ in pairs),
        threshold=float("nan"),
        repair=CycleRepair(),
        levels=tuple(levels),
        components=tuple(tuple(ids[v] for v in comp) for comp in comps),
    )
