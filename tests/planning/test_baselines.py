"""The baselines' choice rules on small hand-built cases: classical (iterative, random, the 2N
budget), geometric, MLP; and the planner registry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from planning.test_support import bridge
from scl.core.geometry import Pose
from scl.models.mlp_baseline import MLPSelectionBaseline, MLPSelectionBaselineConfig
from scl.planning.baselines import MLPSelector, classical_order, classical_plan, mlp_plan
from scl.planning.geometric import geometric_graph
from scl.planning.plan import PlanFormatError
from scl.planning.registry import PERCEIVING_PLANNERS, PlannerUnavailableError, plan_perceived
from scl.planning.support import BlockBelief

# a tower: 2 rests on 1, 1 on 0
TOWER = {0: set(), 1: {0}, 2: {1}}


def tower_check(oid: int, placed: frozenset[int]) -> bool:
    return TOWER[oid] <= placed


def test_iterative_restarts_from_the_first_unplaced_object_and_counts_every_check():
    out = classical_order([2, 1, 0], tower_check, "iterative", budget=6)
    assert out.order == (0, 1, 2)
    # 2 ✗ 1 ✗ 0 ✓ | 2 ✗ 1 ✓ | 2 ✓
    assert [(a.target_object, a.stands) for a in out.attempts] == [
        (2, False), (1, False), (0, True), (2, False), (1, True), (2, True),
    ]  # fmt: skip
    assert out.stopped == "done"


def test_the_2n_budget_stops_a_planner():
    out = classical_order([2, 1, 0], tower_check, "iterative", budget=5)
    assert out.order == (0, 1) and len(out.attempts) == 5 and out.stopped == "budget"
    out = classical_order([2, 1, 0], tower_check, "random", 2, np.random.default_rng(0))
    assert len(out.attempts) <= 2 and out.stopped in ("budget", "done")


def test_random_never_places_an_unsupported_object_and_rechecks_only_after_a_place():
    for seed in range(20):
        out = classical_order([0, 1, 2], tower_check, "random", 100, np.random.default_rng(seed))
        assert out.order == (0, 1, 2) and out.stopped == "done"
        placed: set[int] = set()
        failed_since_place: set[int] = set()
        for a in out.attempts:
            assert a.target_object not in placed
            assert a.target_object not in failed_since_place  # taken out of the pool
            if a.stands:
                placed.add(a.target_object)
                failed_since_place.clear()
            else:
                failed_since_place.add(a.target_object)
    again = classical_order([0, 1, 2], tower_check, "random", 100, np.random.default_rng(3))
    first = classical_order([0, 1, 2], tower_check, "random", 100, np.random.default_rng(3))
    assert again == first  # seeded


def test_a_block_that_can_never_stand_leaves_the_planner_stuck():
    out = classical_order([0, 1], lambda o, placed: o == 0, "iterative", budget=4)
    assert out.order == (0,) and out.stopped == "stuck"
    with pytest.raises(ValueError):
        classical_order([0], tower_check, "random", 2)  # no generator


def _identity_request(blocks):
    poses = {k: b.pose for k, b in blocks.items()}
    initial = {k: Pose.from_arrays([0.1 * k, 0.34, 0.03], [0, 0, 0, 1]) for k in blocks}
    shapes = {k: "cuboid" if b.class_index == 7 else "cube" for k, b in blocks.items()}
    return poses, initial, {k: k for k in blocks}, shapes


def test_classical_plans_of_a_bridge_place_the_supports_first_with_ray_supports():
    blocks = bridge()
    _poses, initial, corr, shapes = _identity_request(blocks)
    for mode in ("iterative", "random"):
        plan = classical_plan(mode, blocks, initial, corr, shapes, seed=1)
        order = [s.target_object for s in plan.steps]
        assert sorted(order) == [0, 1, 2, 3]
        assert order.index(2) > max(order.index(0), order.index(1))
        assert set(plan.dependencies) == {(2, 0), (2, 1)}
        assert [s.level for s in plan.steps] == [0, 1, 2, 3]
        assert plan.extra["planning_steps"] == len(plan.extra["attempts"]) <= 8
        assert plan.planner == f"classical-{mode}"
    # initial ids order the iteration: the bridge first, then its supports
    plan = classical_plan("iterative", blocks, initial, {0: 3, 1: 2, 2: 0, 3: 1}, shapes, seed=0)
    assert plan.extra["attempts"][0] == [2, False]


def test_the_geometric_graph_of_a_two_block_stack():
    blocks = {
        0: BlockBelief(7, Pose.from_arrays([0.0, 0.0, 0.03], [0, 0, 0, 1])),
        1: BlockBelief(3, Pose.from_arrays([0.0, 0.0, 0.0675], [0, 0, 0, 1])),  # scuboid on top
    }
    graph = geometric_graph(blocks)
    assert graph.edges == ((1, 0),)
    assert graph.level_of == {0: 0, 1: 1}
    assert geometric_graph(bridge()).level_of == {0: 0, 1: 0, 2: 1, 3: 0}


def _bottom_first_selector() -> MLPSelector:
    """A one-layer selection network whose logit of slot s is −1000 × the raw target z of
    slot s (the first block of the positional encoding is the scaled raw xyz)."""
    config = MLPSelectionBaselineConfig(hidden_channels=(), dropout=0.0)
    model = MLPSelectionBaseline(config)
    layer = model.mlp[0]
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()
        target_block = config.max_objects * config.node_dim  # after the current slots
        for s in range(config.max_objects):
            layer.weight[s, target_block + s * config.node_dim + 2] = -1000.0
    return MLPSelector(model.eval())


def test_the_mlp_orders_from_features_alone():
    blocks = bridge()
    _poses, initial, corr, shapes = _identity_request(blocks)
    initial_blocks = {k: BlockBelief(blocks[k].class_index, initial[k]) for k in blocks}
    embeddings = {k: np.zeros(256, np.float32) for k in blocks}
    plan = mlp_plan(_bottom_first_selector(), blocks, embeddings, initial_blocks, corr, shapes)
    order = [s.target_object for s in plan.steps]
    assert order[-1] == 2 and sorted(order) == [0, 1, 2, 3]
    assert plan.dependencies == () and plan.planner == "mlp"
    # the same features in other ids give the same choices: nothing but features is read
    perm = {0: 3, 1: 0, 2: 1, 3: 2}
    moved = {perm[k]: b for k, b in blocks.items()}
    moved_initial = {perm[k]: b for k, b in initial_blocks.items()}
    plan2 = mlp_plan(
        _bottom_first_selector(),
        moved,
        {perm[k]: v for k, v in embeddings.items()},
        moved_initial,
        {perm[k]: perm[k] for k in blocks},
        {perm[k]: v for k, v in shapes.items()},
    )
    assert [s.target_object for s in plan2.steps][-1] == perm[2]


def test_the_mlp_refuses_more_objects_than_its_slots():
    selector = _bottom_first_selector()
    with pytest.raises(PlanFormatError, match="10 object slots"):
        selector.order(np.zeros((11, 3)), np.zeros((11, 3)), np.zeros((11, 256), np.float32))


class _Target:
    def __init__(self, block: BlockBelief):
        self.class_index = block.class_index
        self.T_world_object = block.pose.as_matrix()
        self.embedding = np.zeros(256, np.float32)


def test_the_registry_dispatches_and_refuses_what_it_cannot_plan():
    from scl.planning.registry import PlanRequest

    blocks = bridge()
    poses, initial, _corr, shapes = _identity_request(blocks)
    request = PlanRequest(
        [_Target(blocks[k]) for k in range(4)],
        {k: b.class_index for k, b in blocks.items()},
        poses,
        initial,
        {0: 0, 1: 1, 2: 2},  # target 3 has no partner
        shapes,
    )
    plan = plan_perceived("geometric", request)
    assert [s.target_object for s in plan.steps][-1] == 2
    assert plan.extra["unmatched_targets"] == [3]
    plan = plan_perceived("classical-random", request, seed=4)
    assert plan.extra["unmatched_targets"] == [3] and len(plan.steps) == 3
    with pytest.raises(PlannerUnavailableError, match="needs its weights"):
        plan_perceived("mlp", request)
    with pytest.raises(PlannerUnavailableError, match="dependency model"):
        plan_perceived("scl", request)
    with pytest.raises(PlannerUnavailableError, match="unknown planner"):
        plan_perceived("oracle", request)
    assert "oracle" not in PERCEIVING_PLANNERS


def test_the_command_lines_planner_names_are_the_registrys():
    from scl.planning.registry import PLANNERS
    from scl.run import PLANNERS as RUN_PLANNERS

    assert RUN_PLANNERS == PLANNERS
