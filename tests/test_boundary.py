"""The boundary between the robot side and the world side (issue 19): the import contract and
the runtime guard, each shown catching a deliberate violation.

The contract lives in ``pyproject.toml`` (``[tool.importlinter]``): perception, planning,
execution, the models and the pipeline may not import ``scl.sim``, ``scl.scenes`` or
``scl.data``, with no exceptions; the shared base (``scl.core``, ``scl.objects``, the robot's
own model ``scl.robot``) imports neither side. The guard
is the sealed world (:meth:`scl.sim.world.World.seal`): during an episode its truth accessors
raise unless the world side opens :meth:`~scl.sim.world.World.truth`.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _lint_imports(config: Path, source_root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(source_root)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(config), "--no-cache"],
        capture_output=True,
        text=True,
        env=env,
        cwd=source_root,
    )


def test_the_project_keeps_its_import_contracts() -> None:
    result = _lint_imports(ROOT / "pyproject.toml", ROOT / "src")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 kept, 0 broken" in result.stdout


def test_the_contracts_list_no_exceptions() -> None:
    """Issue 19's leaks are all removed: no contract ignores an import."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contracts = config["contracts"]
    assert {c["name"] for c in contracts} == {
        "the robot side never imports the world side",
        "the shared base imports neither side",
    }
    assert all(not c.get("ignore_imports") for c in contracts)


def _leaky_copy(tmp_path: Path, module: str, line: str) -> Path:
    """A copy of the package with ``line`` appended to ``module`` (a path under ``scl/``)."""
    source = tmp_path / "src"
    shutil.copytree(
        ROOT / "src" / "scl",
        source / "scl",
        ignore=lambda _, names: [n for n in names if n.endswith((".safetensors", ".obj"))],
    )
    target = source / "scl" / module
    target.write_text(target.read_text() + f"\n{line}  # a deliberate leak\n")
    return source


def test_a_new_import_of_the_world_side_breaks_the_contract(tmp_path) -> None:
    """A copy of the package whose planner imports the simulator's world: the contract no
    longer holds, and the report names the import."""
    source = _leaky_copy(tmp_path, "planning/planner.py", "import scl.sim.world")
    result = _lint_imports(ROOT / "pyproject.toml", source)  # the contract, on the copy
    assert result.returncode != 0, result.stdout
    assert "1 kept, 1 broken" in result.stdout
    assert "the robot side never imports the world side BROKEN" in result.stdout
    assert "scl.planning.planner -> scl.sim.world" in result.stdout


def test_a_shared_base_that_imports_the_simulator_breaks_both_contracts(tmp_path) -> None:
    """The robot's model importing the simulated arm would hand the world side to every
    robot-side module that plans with it: both contracts report it."""
    source = _leaky_copy(tmp_path, "robot/kinematics.py", "import scl.sim.robot.arm")
    result = _lint_imports(ROOT / "pyproject.toml", source)
    assert result.returncode != 0, result.stdout
    assert "0 kept, 2 broken" in result.stdout
    assert "scl.robot.kinematics -> scl.sim.robot.arm" in result.stdout


def _one_cube_plan():
    """A cube on the staging side of the table, to be put in the build area."""
    from helpers import obj
    from scl.core.geometry import Pose
    from scl.core.scene import SceneSpec
    from scl.planning.plan import Plan, PlanStep

    initial = SceneSpec((obj(0, "cube", (0.05, -0.25, 0.015)),))
    goal = Pose.from_arrays((0.1, 0.0, 0.015), (0.0, 0.0, 0.0, 1.0))
    step = PlanStep(0, 0, 0, 0, initial.object(0).pose, goal, shape="cube")
    return Plan("test", (step,)), initial


def test_the_runtime_guard_stops_an_episode_that_reads_the_world(monkeypatch) -> None:
    """A robot-side method that reads the simulator's poses during an episode (a deliberate
    leak) raises BoundaryError; the same read through World.truth by the world side (the
    scorer, an oracle) is allowed and counted by purpose."""
    import pytest

    from scl.execution.executor import Episode
    from scl.sim.episode import execute_plan
    from scl.sim.world import BoundaryError

    plan, initial = _one_cube_plan()
    honest = execute_plan(plan, initial)  # the scorer reads the truth after the episode
    assert honest.success, honest.events

    def peek(self) -> None:  # after its place, the robot side helps itself to the truth
        self.cell.world.poses()

    monkeypatch.setattr(Episode, "_maybe_nudge", peek)
    with pytest.raises(BoundaryError, match=r"world\.poses read during an episode"):
        execute_plan(plan, initial)


def test_a_sealed_world_opens_only_through_truth() -> None:
    import pytest

    from helpers import obj
    from scl.sim.world import BoundaryError, World

    with World() as world:
        world.spawn_object(obj(0, "cube", (0.0, 0.0, 0.015)))
        assert world.pose(0).position[2] > 0  # not sealed: the data engine reads freely
        world.seal()
        for read in (world.poses, world.speeds, world.body_to_object, lambda: world.objects):
            with pytest.raises(BoundaryError):
                read()
        with world.truth("scorer"):
            assert set(world.poses()) == {0}
        with world.truth("scorer"):
            world.speeds()
        assert world.truth_reads == {"scorer": 2}
        with pytest.raises(BoundaryError):
            world.pose(0)  # closed again
