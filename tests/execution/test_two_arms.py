"""Two arms that stand in each other's way, from a situation the test builds itself.

Arm 0 (base at x = −0.5 m) reaches low over the build area; arm 1 (base at x = +0.5 m) holds
still with its cup at (−0.25, 0.25, 0.10) m: arm 0's joint move home comes within 6 mm of it,
far inside the 3 cm the arms keep, and arm 0's straight escape moves back towards its base keep
36 mm, 6 mm more than that (both measured in the planning scene). The arms are put there
directly (the robot's own joints: no object is moved), arm 1's commitment is to hold, and then
arm 0's program runs in the world.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import obj
from scl.core.geometry import Pose
from scl.core.scene import SceneSpec
from scl.execution.executor import HANDED_OVER, Episode, ExecutorConfig
from scl.execution.legs import upright
from scl.execution.motion import joint_trajectory
from scl.planning.plan import Plan, PlanStep
from scl.sim.episode import sim_episode

CUP_DOWN = (1.0, 0.0, 0.0, 0.0)
ARM_0_CUP_M = (0.1, 0.0, 0.05)
ARM_1_CUP_M = (-0.25, 0.25, 0.10)


@pytest.fixture
def blocked_episode():
    """A two-arm episode with nothing left to do, arm 0 low over the build area and arm 1 in
    the way of its move home (module docstring)."""
    initial = SceneSpec((obj(0, "cube", (-0.1, 0.3, 0.015)), obj(1, "cube", (0.1, 0.3, 0.015))))
    steps = tuple(
        PlanStep(k, 0, oid, oid, o.pose, o.pose, shape=o.shape)
        for k, (oid, o) in enumerate((o.id, o) for o in initial.objects)
    )
    episode = sim_episode(Plan("test", steps), initial, ExecutorConfig(arms=2))
    episode._setup()
    for oid in initial.ids:
        episode.status[oid] = "placed"
    for i, cup in enumerate((ARM_0_CUP_M, ARM_1_CUP_M)):
        arm = episode.arms[i]
        q = arm.solve_ik(Pose.from_arrays(cup, CUP_DOWN), episode.ready_qs[i], accept=upright(arm))
        assert q is not None
        arm.set_joint_positions(q)
        episode.scene.set_arm(i, q)
        episode._hold_commit(i)
    yield episode
    episode._close()
    episode.cell.close()


def _home(episode: Episode):
    arm = episode.arms[0]
    return joint_trajectory(
        arm, arm.joint_positions(), episode.ready_qs[0], episode.cfg.leg.joint_speed_rad_s
    )


def test_an_arm_whose_way_home_the_other_blocks_moves_out_of_it_first(blocked_episode) -> None:
    """Arm 0's move home cannot be reserved while arm 1 holds still; after
    ``give_way_after_s`` of waiting it makes a straight escape move instead (here back towards
    its base), which can. Then both arms go home. Without the escape it would wait
    ``max_wait_s`` (40 s) and give up."""
    episode = blocked_episode
    assert not episode._reserve(0, _home(episode))
    episode._schedule({0: episode._go_ready(0)})
    detours = [e for e in episode.events if "arm 0 took a detour" in e]
    assert detours, episode.events
    waited_s = float(detours[0].split("after ")[1].split(" s")[0])
    assert waited_s == pytest.approx(episode.cfg.give_way_after_s, abs=0.1)
    assert not any("waited too long" in e for e in episode.events)
    tool_x = episode.arms[0].tool_pose().position[0]
    assert tool_x < ARM_0_CUP_M[0] - 0.05  # moved back towards its base
    for _ in range(3):  # then both go home, each making way for the other where it must
        episode._schedule({i: episode._go_ready(i) for i in (0, 1)})
    for i in (0, 1):
        assert np.abs(episode.arms[i].joint_positions() - episode.ready_qs[i]).max() < 0.01, (
            i,
            episode.events,
        )


def test_a_blocked_transport_hands_its_place_claim_to_the_arm_waiting_for_it(
    blocked_episode,
) -> None:
    """Arm 0 has claimed a place and its transport is blocked by arm 1, which waits for that
    claim (its own place lies within ``task_spacing_m``). After ``give_way_after_s`` the
    transport gives up (``HANDED_OVER``) and the claim goes to arm 1; without a waiting arm it
    waits on (here until ``max_wait_s``, shortened to 3 s)."""
    episode = blocked_episode
    episode.placing[0] = np.array([0.0, 0.0])
    episode.claim_wanted[1] = np.array([0.04, 0.0])
    outcome = {}

    def transport():
        outcome["out"] = yield from episode._move(0, _home(episode), hand_over=True)

    episode._schedule({0: transport()})
    assert outcome["out"].reason == HANDED_OVER
    assert episode.tick / 240 == pytest.approx(episode.cfg.give_way_after_s, abs=0.2)
    episode._hand_over_claim(0)
    assert 0 not in episode.placing and np.allclose(episode.placing[1], [0.04, 0.0])
    assert any("arm 0 handed its place claim to arm 1" in e for e in episode.events)

    episode.claim_wanted.clear()  # nobody waits for a claim: the transport waits on
    episode.cfg = ExecutorConfig(arms=2, max_wait_s=3.0)
    start = episode.tick
    episode._schedule({0: transport()})
    assert outcome["out"].reason == "waited too long for the other arm"
    assert (episode.tick - start) / 240 == pytest.approx(3.0, abs=0.2)
