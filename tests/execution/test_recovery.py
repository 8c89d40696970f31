"""The closed loop's recovery, each from a situation the test builds itself.

Every test here sets up the state it is about — a block already off its goal, one that no
route reaches with the usual margins, one under an overhang, one wedged where it must be cleared
— as a hand-made scene (the blocks that are not in the plan are obstacles the plan lists, as
perception would have seen them), so that the recovery under test is the first thing the
episode does. What is asserted is the decision the executor takes there and the outcome of the
short episode after it; both follow from the geometry with millimetres to spare (each set-up
says by how much), not from the exact course of a long chaotic simulation, so they hold on any
CPU.
"""

from __future__ import annotations

import math

import pybullet as p

from helpers import obj
from scl.core.geometry import Pose, quat_from_axis_angle, quat_multiply, yaw_quat
from scl.core.scene import SceneSpec
from scl.execution.executor import Episode, ExecutorConfig
from scl.execution.result import IN_PLACE_POSITION_M
from scl.planning.plan import Plan, PlanStep, obstacle_entries
from scl.sim.episode import run_set_up, sim_episode
from scl.sim.oracle import OracleObserver

ALONG_X = tuple(float(v) for v in quat_from_axis_angle([0.0, 1.0, 0.0], math.pi / 2))
"""A lying block: its long z axis along world x (a cuboid 30 mm high, a tcuboid 30 mm high and
15 mm wide)."""
ALONG_Y = tuple(float(v) for v in quat_from_axis_angle([1.0, 0.0, 0.0], math.pi / 2))
"""A lying block: its long z axis along world y."""
TCUBOID_ALONG_Y = tuple(float(v) for v in quat_multiply(yaw_quat(math.pi / 2), ALONG_X))
"""A tcuboid lying on its narrow side, 60 mm along y, 15 mm along x, 30 mm high."""


def _set_up(initial: SceneSpec, goals: dict[int, Pose], **config) -> Episode:
    """A closed-loop episode of ``initial`` whose plan moves the objects of ``goals`` (in that
    order, picked where they stand) and nothing else, set up and not yet run."""
    steps = tuple(
        PlanStep(k, 0, oid, oid, initial.object(oid).pose, goal, shape=initial.object(oid).shape)
        for k, (oid, goal) in enumerate(goals.items())
    )
    seen = {o.id: (o.shape, o.pose) for o in initial.objects if o.id not in goals}
    plan = Plan("test", steps, extra={"obstacles": obstacle_entries(seen)})
    config = ExecutorConfig(closed_loop=True, **config)
    episode = sim_episode(plan, initial, config, observer=OracleObserver())
    episode._setup()
    return episode


def _run(
    initial: SceneSpec,
    goals: dict[int, Pose],
    placed: tuple[int, ...] = (),
    supports: dict[int, tuple[int, ...]] | None = None,
    **config,
):
    """Set up as :func:`_set_up`, with the objects ``placed`` already placed (where the
    initial scene has them) and ``supports`` (object → its supports), then run: (episode,
    result)."""
    episode = _set_up(initial, goals, **config)
    episode.supports.update(supports or {})
    for oid in placed:
        episode.status[oid] = "placed"
    return episode, run_set_up(episode)


def _at(x: float, y: float, z: float) -> Pose:
    """A pose at (x, y, z) m in the catalog's canonical orientation."""
    return Pose.from_arrays((x, y, z), (0.0, 0.0, 0.0, 1.0))


def _events(result, oid: int, text: str) -> list[str]:
    return [e for e in result.events if f"object {oid}: {text}" in e]


def test_a_block_in_place_whose_correction_has_no_route_is_left_as_it_is() -> None:
    """A scuboid placed 9 mm off its goal — inside the contract's 10 mm, past the 8 mm at which
    the closed loop corrects — in a tunnel: two cubes with a cuboid lying across them 15 mm
    above its top. No grasp of it reaches (no push either), so the correction has no route;
    the block is left as it stands, in place, and the episode ends a success. A block out of
    place is not left so, and one left so that drifts out of place is corrected again."""
    goal = _at(0.0, 0.0, 0.0075)
    initial = SceneSpec(
        (
            obj(0, "scuboid", (0.009, 0.0, 0.0075)),
            obj(1, "cube", (0.0, 0.035, 0.015)),
            obj(2, "cube", (0.0, -0.035, 0.015)),
            obj(3, "cuboid", (0.0, 0.0, 0.045), ALONG_Y),
        )
    )
    episode = _set_up(initial, {0: goal})
    episode.status[0] = "placed"
    episode._verify()
    assert (episode.status[0], episode.kind[0]) == ("todo", "correction")
    result = run_set_up(episode)
    assert _events(result, 0, "no route")
    assert _events(result, 0, "in place, left as it is"), result.events
    assert not [a for a in result.actions if a.kind != "push"]
    assert result.success, (result.failure, result.events)
    assert 0.008 < result.objects[0].position_error <= IN_PLACE_POSITION_M

    # The decision alone, on the same set-up state: out of place, the correction waits instead.
    episode = _set_up(initial, {0: goal})
    try:
        episode.status[0], episode.kind[0] = "active", "correction"
        far = _at(0.012, 0.0, 0.0075)
        episode.belief[0] = far
        episode._defer(0, "no route: (test)")
        assert episode.status[0] == "todo" and 0 not in episode.left_as_is
        episode.belief[0] = initial.object(0).pose
        episode._defer(0, "no route: (test)")
        assert episode.status[0] == "placed" and 0 in episode.left_as_is
        world = episode.cell.world
        with world.truth("test: the block drifts off, as the next look sees"):
            body = world.objects[0].body_id
            p.resetBasePositionAndOrientation(
                body, far.position, far.orientation, physicsClientId=world.client_id
            )
        episode._verify()
        assert (episode.status[0], episode.kind[0]) == ("todo", "correction")
        assert 0 not in episode.left_as_is
    finally:
        episode._close()
        episode.cell.close()


def _walled_in_tcuboid(gap_m: float) -> SceneSpec:
    """A tcuboid lying on its narrow side (15 mm wide, 30 mm high, 60 mm long along x) between
    two walls of three upright cuboids each, ``gap_m`` from it on both sides."""
    y = 0.0075 + gap_m + 0.015
    walls = [(x, side * y) for x in (-0.03, 0.0, 0.03) for side in (1, -1)]
    return SceneSpec(
        (
            obj(0, "tcuboid", (0.0, 0.0, 0.015), ALONG_X),
            *(obj(k, "cuboid", (x, wy, 0.03)) for k, (x, wy) in enumerate(walls, start=1)),
        )
    )


def test_an_object_without_a_route_when_nothing_else_is_left_gets_the_last_resort_margins():
    """A tcuboid between walls 1.5 mm from its sides: the cup, wider than its 15 mm top, comes
    ~3 mm from the walls at every grasp (the usual margin is 4 mm, the last resort's 2 mm; a
    gap of 2 mm still has no route, one of 3.5 mm has one with the usual margins, so 1.5 mm is
    0.5 mm or more from either threshold). Nothing else is left to do: after its first
    deferral it gets the last-resort search at once (not after all ``max_no_route_retries``),
    which finds a route with half the margins (no sliding lift: they are switched off here),
    and the block is placed."""
    goal = Pose.from_arrays((0.05, -0.25, 0.015), ALONG_X)
    episode, result = _run(_walled_in_tcuboid(0.0015), {0: goal}, last_resort_lift_slides_m=())
    no_route = [e for e in _events(result, 0, "no route") if "last-resort" not in e]
    assert len(no_route) == 1 and "no cup site" in no_route[0], result.events
    assert episode.cfg.max_no_route_retries > 1
    assert _events(result, 0, "no route: last-resort margins"), result.events
    assert [(a.kind, a.success) for a in result.actions if a.kind != "push"] == [("place", True)]
    assert result.success, (result.failure, result.events)
    assert result.objects[0].in_place


def _overhang(x_m: float) -> SceneSpec:
    """A cube on the table partly (5 mm at ``x_m`` = 0.025) under a cuboid that lies across two
    upright cuboids 30 mm above the cube's top."""
    return SceneSpec(
        (
            obj(0, "cube", (x_m, 0.0, 0.015)),
            obj(1, "cuboid", (0.0, 0.035, 0.03)),
            obj(2, "cuboid", (0.0, -0.035, 0.03)),
            obj(3, "cuboid", (0.0, 0.0, 0.075), ALONG_Y),
        )
    )


def test_a_block_dropped_under_an_overhang_is_lifted_out_sideways() -> None:
    """A cube with 5 mm of its top under a lying cuboid 30 mm above it (as a block dropped
    under an overhang): every straight lift hits the cuboid, so no route; pushes are switched
    off here (they are the next tests' subject). The last resort slides it out first (up
    15 mm, 30 mm sideways, away from the overhang, then up: the slide needs 5 mm plus the
    2 mm margin, so 30 mm clears it by 23 mm), and it is placed."""
    goal = _at(0.15, -0.2, 0.015)
    _, result = _run(_overhang(0.025), {0: goal}, max_pushes_per_object=0)
    no_route = [e for e in _events(result, 0, "no route") if "last-resort" not in e]
    assert no_route and "lift: held object hits object 3" in no_route[0], result.events
    assert _events(result, 0, "no route: last-resort margins"), result.events
    assert _events(result, 0, "lift slides"), result.events
    assert [(a.kind, a.success) for a in result.actions] == [("place", True)]
    assert result.success, (result.failure, result.events)
    assert result.objects[0].in_place


def test_a_block_wedged_where_it_lies_is_pushed_out_to_clear_it() -> None:
    """Cube 1 stands 7 mm beside a pillar (a cuboid with a cube on it) under the overhang of a
    tcuboid lying across the pillar's top, and 5 mm into the goal of cube 0. It must be cleared
    first, but every lift of it hits the tcuboid, so the clear has no route; it is pushed out
    instead (the pushed block keeps its 4 mm margin to the pillar: 7 mm), and looked at. Then
    0 is placed at its goal and 1 at its own."""
    initial = SceneSpec((obj(0, "cube", (0.0, 0.3, 0.015)), *_pillar_with_overhang(-0.037)))
    goals = {
        0: _at(0.0, -0.062, 0.015),
        1: _at(0.1, 0.2, 0.015),
    }
    _, result = _run(initial, goals)
    assert _events(result, 0, "first move [1] out of the way"), result.events
    assert _events(result, 1, "cannot clear it"), result.events
    done = [(a.object_id, a.kind) for a in result.actions if a.success]
    assert done[0] == (1, "push"), result.actions
    assert done.index((0, "place")) < done.index((1, "place"))
    assert result.success, (result.failure, result.events)
    assert all(o.in_place for o in result.objects)


def _pillar_with_overhang(block_y_m: float) -> list:
    """Cube 1 on the table ``block_y_m`` from a pillar (an upright cuboid with a cube on it,
    90 mm high) under whose top a tcuboid lies along y, 15 mm wide and 60 mm long: at
    ``block_y_m`` = −0.037 the cube stands 7 mm from the pillar with 8 mm of its top under the
    tcuboid, 60 mm above it."""
    return [
        obj(1, "cube", (0.0, block_y_m, 0.015)),
        obj(2, "cuboid", (0.0, 0.0, 0.03)),
        obj(3, "tcuboid", (0.0, 0.0, 0.105), TCUBOID_ALONG_Y),
        obj(4, "cube", (0.0, 0.0, 0.075)),
    ]


def test_a_block_no_grasp_reaches_where_it_lies_is_pushed_looked_at_and_placed() -> None:
    """Cube 1 under the overhang (every lift hits the tcuboid) is pushed towards the arm, out
    from under it, looked at again, and placed from where it then lies."""
    initial = SceneSpec(tuple(_pillar_with_overhang(-0.037)))
    _, result = _run(initial, {1: _at(0.1, 0.2, 0.015)})
    assert [(a.kind, a.success) for a in result.actions] == [("push", True), ("place", True)]
    assert _events(result, 1, "pushed by arm 0"), result.events
    assert result.success, (result.failure, result.events)
    assert result.objects[0].in_place


def test_a_block_without_a_route_waits_for_the_other_work_before_it_is_pushed() -> None:
    """Cube 1 under the overhang has no route while cube 0 is still to be placed: 1 is deferred
    (the work done since may give it a route, and a push is the riskier way), 0 is placed,
    and then 1, still without a route and the last work left, is pushed out and placed."""
    initial = SceneSpec((obj(0, "cube", (0.0, 0.3, 0.015)), *_pillar_with_overhang(-0.037)))
    _, result = _run(initial, {1: _at(0.1, 0.2, 0.015), 0: _at(0.15, -0.2, 0.015)})
    done = [(a.object_id, a.kind) for a in result.actions if a.success]
    assert done == [(0, "place"), (1, "push"), (1, "place")], result.actions
    assert result.success, (result.failure, result.events)


def test_an_object_without_a_route_is_tried_again_after_other_moves() -> None:
    """Cube 0 partly under a lying cuboid (3) that the plan moves after it: no route for 0 at
    first (every lift hits 3; pushes are switched off here), so 0 waits until another action
    has been done — 3 is moved to its own goal — and then gets a route and is placed."""
    goals = {
        0: _at(0.15, -0.2, 0.015),
        3: Pose.from_arrays((0.1, 0.2, 0.015), ALONG_Y),
    }
    _, result = _run(_overhang(0.025), goals, max_pushes_per_object=0)
    no_route = _events(result, 0, "no route")
    assert len(no_route) == 1 and "lift: held object hits object 3" in no_route[0], no_route
    assert not _events(result, 0, "last-resort")
    assert [(a.object_id, a.kind) for a in result.actions] == [(3, "place"), (0, "place")]
    assert result.success, (result.failure, result.events)
    assert all(o.in_place for o in result.objects)


def test_closed_loop_takes_a_blocking_neighbour_off_and_puts_it_back() -> None:
    """A scuboid's goal lies 5 mm under the edge of a placed cuboid (3, lying across two cubes
    15 mm above the scuboid's top): every release brings the cup into 3, so no route (pushes
    switched off). Nothing else is left, so the closed loop takes 3 — which has a route back
    once the scuboid is in place — off the structure to the table, places the scuboid, then
    places 3 again."""
    initial = SceneSpec(
        (
            obj(0, "scuboid", (0.0, 0.3, 0.0075)),
            obj(1, "cube", (0.0, 0.035, 0.015)),
            obj(2, "cube", (0.0, -0.035, 0.015)),
            obj(3, "cuboid", (0.0, 0.0, 0.045), ALONG_Y),
        )
    )
    goals = {
        3: initial.object(3).pose,
        0: _at(0.025, 0.0, 0.0075),
    }
    _, result = _run(initial, goals, placed=(3,), max_pushes_per_object=0)
    taken = _events(result, 0, "no route")
    assert taken and "first take 3 off the structure" in taken[0], result.events
    done = [(a.object_id, a.kind) for a in result.actions if a.success]
    assert done == [(3, "clear"), (0, "place"), (3, "correction")], result.actions
    assert result.success, (result.failure, result.events)
    assert all(o.in_place for o in result.objects)


def test_without_a_route_to_the_goal_moved_with_its_supports_its_goal_is_used() -> None:
    """Cube 1 goes onto cube 0, placed 3 mm off towards x (in place: not corrected); moved
    with it, 1 would overlap cube 3 by 0.5 mm (3 rests on cube 2 and overhangs it by 5 mm,
    2.5 mm from 1's goal), so that goal has no route; the goal itself has one (2.5 mm keeps
    the release's 1.5 mm margin by 1 mm), and 1 is placed there."""
    initial = SceneSpec(
        (
            obj(0, "cube", (0.003, 0.0, 0.015)),
            obj(1, "cube", (0.0, 0.3, 0.015)),
            obj(2, "cube", (0.0375, 0.0, 0.015)),
            obj(3, "cube", (0.0325, 0.0, 0.045)),
        )
    )
    goals = {
        0: _at(0.0, 0.0, 0.015),
        1: _at(0.0, 0.0, 0.045),
    }
    _, result = _run(initial, goals, placed=(0,), supports={1: (0,)})
    moved = _events(result, 1, "no route moved with its supports")
    assert moved and moved[0].endswith("to its goal"), result.events
    assert [(a.object_id, a.kind, a.success) for a in result.actions] == [(1, "place", True)]
    assert result.success, (result.failure, result.events)
    assert all(o.in_place for o in result.objects)


def test_a_block_taken_off_a_dropped_one_waits_until_that_is_placed() -> None:
    """Cube 3 lies dropped between two cubes under the placed cuboid 0 that bridges them (0
    rests on it too; 3 is not one of 0's supports, nor 0 one of 3's). 0 is cleared off it to
    the table first, and — though it comes first in the plan — waits until 3 is placed at its
    own goal: put back at once it would land on 3 again. Then 0 goes back."""
    initial = SceneSpec(
        (
            obj(0, "cuboid", (0.0, 0.0, 0.045), ALONG_Y),
            obj(1, "cube", (0.0, 0.035, 0.015)),
            obj(2, "cube", (0.0, -0.035, 0.015)),
            obj(3, "cube", (0.0, 0.0, 0.015)),
        )
    )
    goals = {0: initial.object(0).pose, 3: _at(0.1, 0.2, 0.015)}
    _, result = _run(initial, goals, placed=(0,), max_pushes_per_object=0)
    assert _events(result, 3, "first move [0] out of the way"), result.events
    done = [(a.object_id, a.kind) for a in result.actions if a.success]
    assert done == [(0, "clear"), (3, "place"), (0, "correction")], result.actions
    assert result.success, (result.failure, result.events)
    assert all(o.in_place for o in result.objects)


def test_a_block_on_a_narrow_top_standing_off_is_placed_on_it() -> None:
    """A scuboid goes onto the 15 mm wide top of an upright tcuboid that stands 7 mm off its
    goal across that width (in place, not corrected). At its exact goal the scuboid's centre
    would be 0.5 mm from the top's edge; placed as the tcuboid stands (moved with it by
    ``follow_supports_max_m`` = 4 mm), 3.5 mm inside it, and it stays there at the first
    place."""
    initial = SceneSpec(
        (obj(0, "tcuboid", (0.0, 0.007, 0.03)), obj(1, "scuboid", (0.0, 0.3, 0.0075)))
    )
    goals = {
        0: _at(0.0, 0.0, 0.03),
        1: _at(0.0, 0.0, 0.0675),
    }
    episode, result = _run(initial, goals, placed=(0,), supports={1: (0,)})
    assert [(a.object_id, a.kind, a.success) for a in result.actions] == [(1, "place", True)]
    assert result.success, (result.failure, result.events)
    follow = episode.cfg.follow_supports_max_m
    assert abs(result.objects[1].position_error - follow) < 0.001
