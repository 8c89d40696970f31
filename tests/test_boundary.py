"""The boundary between the robot side and the world side (issue 19), as import-linter checks it.

The contract lives in ``pyproject.toml`` (``[tool.importlinter]``): perception, planning,
execution, the models and the pipeline may not import ``scl.sim``, ``scl.scenes`` or
``scl.data``, except through the imports it lists as the leaks still to be removed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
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


def test_the_project_keeps_its_import_contract() -> None:
    result = _lint_imports(ROOT / "pyproject.toml", ROOT / "src")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 kept, 0 broken" in result.stdout


def test_a_new_import_of_the_world_side_breaks_the_contract(tmp_path) -> None:
    """A copy of the package whose planner imports the simulator's world: the contract no
    longer holds, and the report names the import."""
    source = tmp_path / "src"
    shutil.copytree(
        ROOT / "src" / "scl",
        source / "scl",
        ignore=lambda _, names: [n for n in names if n.endswith((".safetensors", ".obj"))],
    )
    planner = source / "scl" / "planning" / "planner.py"
    planner.write_text(planner.read_text() + "\nimport scl.sim.world  # a deliberate leak\n")
    result = _lint_imports(ROOT / "pyproject.toml", source)  # the contract, on the copy
    assert result.returncode != 0, result.stdout
    assert "0 kept, 1 broken" in result.stdout
    assert "scl.planning.planner -> scl.sim.world" in result.stdout
