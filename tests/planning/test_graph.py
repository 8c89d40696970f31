"""Threshold, cycle repair, levels and components of dependency graphs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from scl.planning import (
    CircularDependencyError,
    break_cycles,
    build_dependency_graph,
    find_cycle,
    graph_from_edges,
    threshold_edges,
    topological_levels,
    weak_components,
)


def _prob(n: int, edges: dict[tuple[int, int], float], background: float = 0.01) -> np.ndarray:
    p = np.full((n, n), background)
    for (i, j), v in edges.items():
        p[i, j] = v
    np.fill_diagonal(p, 0.99)  # the diagonal must be ignored
    return p


def test_threshold_is_strict_and_ignores_diagonal():
    p = _prob(3, {(1, 0): 0.5, (2, 1): 0.51})
    assert threshold_edges(p, 0.5) == [(2, 1, 0.51)]
    with pytest.raises(ValueError):
        threshold_edges(np.zeros((2, 3)), 0.5)


def test_levels_are_longest_path_layers():
    # 0, 1 on the table; 2 bridges 0 and 1; 3 on 2; 4 on 0 and 3 (level from the highest support)
    edges = [(2, 0), (2, 1), (3, 2), (4, 0), (4, 3)]
    assert topological_levels(5, edges) == [0, 0, 1, 2, 3]
    with pytest.raises(CircularDependencyError):
        topological_levels(3, [(0, 1), (1, 2), (2, 0)])


def test_components():
    assert weak_components(6, [(1, 0), (3, 2), (4, 3)]) == [[0, 1], [2, 3, 4], [5]]
    assert weak_components(0, []) == []


def test_find_cycle_returns_cycle_edges():
    assert find_cycle(3, [(0, 1), (1, 2)]) is None
    cycle = find_cycle(4, [(0, 1), (1, 2), (2, 3), (3, 1)])
    assert cycle is not None
    assert sorted(cycle) == [(1, 2), (2, 3), (3, 1)]
    for (_a, b), (c, _) in zip(cycle, cycle[1:] + cycle[:1], strict=True):
        assert b == c


def test_repair_drops_the_least_confident_cycle_edge_only():
    # 1 on 0 (sure), 2 on 1 (sure), but also 0 on 2 (weak): a 3-cycle; plus an unrelated edge.
    p = _prob(5, {(1, 0): 0.99, (2, 1): 0.95, (0, 2): 0.6, (4, 3): 0.52})
    g = build_dependency_graph(p, ids=[10, 11, 12, 13, 14], threshold=0.5)
    assert g.repair.repaired
    assert g.repair.dropped == ((10, 12, 0.6),)
    assert set(g.edges) == {(11, 10), (12, 11), (14, 13)}
    assert g.level_of == {10: 0, 11: 1, 12: 2, 13: 0, 14: 1}
    assert g.components == ((10, 11, 12), (13, 14))
    with pytest.raises(CircularDependencyError, match="circular dependency"):
        build_dependency_graph(p, threshold=0.5, repair=False)


def test_repair_two_cycle_keeps_stronger_direction():
    p = _prob(2, {(0, 1): 0.7, (1, 0): 0.9})
    g = build_dependency_graph(p, threshold=0.5)
    assert g.edges == ((1, 0),)
    assert [d[:2] for d in g.repair.dropped] == [(0, 1)]


def test_repair_readds_edges_that_no_longer_close_a_cycle():
    # Cycle 0->1->2->0 is found first and loses e=(2,0); cycle 1->2->3->1 then loses f=(1,2),
    # which also breaks the first cycle, so e comes back: only f is dropped (the optimum).
    edges = [(0, 1, 0.9), (1, 2, 0.5), (2, 0, 0.4), (2, 3, 0.9), (3, 1, 0.9)]
    kept, dropped, cycles = break_cycles(4, edges)
    assert cycles == 2
    assert dropped == [(1, 2, 0.5)]
    assert {(a, b) for a, b, _ in kept} == {(0, 1), (2, 0), (2, 3), (3, 1)}


def test_repair_never_drops_edges_off_cycles_random():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 9))
        p = rng.random((n, n))
        g = build_dependency_graph(p, threshold=0.6)
        above = {(a, b) for a, b, _ in threshold_edges(p, 0.6)}
        kept = set(g.edges)
        dropped = {(a, b) for a, b, _ in g.repair.dropped}
        assert kept | dropped == above and not (kept & dropped)
        assert find_cycle(n, list(kept)) is None
        for a, b in dropped:  # every dropped edge would close a cycle in the kept graph
            assert find_cycle(n, [*kept, (a, b)]) is not None
        for a, b in kept:  # levels respect every edge
            assert g.level_of[a] > g.level_of[b]


def test_acyclic_graph_is_unchanged():
    p = _prob(4, {(1, 0): 0.8, (2, 0): 0.7, (2, 1): 0.6, (3, 2): 0.9})
    g = build_dependency_graph(p, threshold=0.5)
    assert not g.repair.repaired
    assert g.repair.cycles_found == 0
    assert set(g.edges) == {(1, 0), (2, 0), (2, 1), (3, 2)}
    assert g.levels == (0, 1, 2, 3)
    np.testing.assert_array_equal(g.adjacency(), (p > 0.5) & ~np.eye(4, dtype=bool))


def test_graph_from_edges_and_bad_input():
    g = graph_from_edges([5, 7, 9], [(7, 5), (9, 7)])
    assert g.level_of == {5: 0, 7: 1, 9: 2}
    assert len(g.components) == 1
    with pytest.raises(ValueError):
        graph_from_edges([1], [(1, 2)])
    with pytest.raises(ValueError):
        build_dependency_graph(np.zeros((3, 3)), ids=[1, 1, 2])
    with pytest.raises(ValueError):
        break_cycles(2, [(0, 1, 0.6), (0, 1, 0.7)])


def test_all_permutations_of_a_chain_give_the_same_levels():
    edges = {(1, 0): 0.9, (2, 1): 0.9, (3, 1): 0.8}
    for perm in itertools.permutations(range(4)):
        inv = {old: new for new, old in enumerate(perm)}
        p = _prob(4, {(inv[a], inv[b]): v for (a, b), v in edges.items()})
        g = build_dependency_graph(p, ids=list(perm), threshold=0.5)
        assert g.level_of == {0: 0, 1: 1, 2: 2, 3: 2}
