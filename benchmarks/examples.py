"""The shipped examples, planned and built: each hand-made structure of ``examples/structures/``
with the oracle planner and with the learned method (open and closed loop), and the two example
capture folders planned with ``scl plan``. Writes ``docs/results/examples.json``.

These are hand-made development examples, not held-out figures.

Usage::

    .venv/bin/python benchmarks/examples.py --out docs/results/examples.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scl.core.provenance import git_commit, portable_command

ROOT = Path(__file__).resolve().parents[1]
RUNS = (
    ("oracle", ["--planner", "oracle"]),
    ("scl open loop", []),
    ("scl closed loop", ["--closed-loop"]),
)


def _scl(args: list[str]) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    done = subprocess.run(
        [str(Path(sys.executable).with_name("scl")), *args],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    err = [ln for ln in done.stderr.splitlines() if ln and not ln.startswith("... ")]
    return done.returncode, (err[-1] if err else ""), time.perf_counter() - t0


def build_structures(tmp: Path) -> list[dict]:
    rows = []
    for scene in sorted((ROOT / "examples" / "structures").glob("*.json")):
        for name, extra in RUNS:
            out = tmp / f"{scene.stem}-{name.replace(' ', '-')}.json"
            rc, last, wall = _scl(["run", "--target", str(scene), *extra, "--out", str(out)])
            row = {"structure": scene.stem, "run": name, "exit_code": rc, "wall_s": round(wall)}
            if rc == 0:
                result = json.loads(out.read_text())
                row.update(
                    success=result["success"],
                    completion=result["completion"],
                    plan_steps=len(result["plan"]["steps"]),
                    objects=len(result["objects"]),
                    failure=result.get("failure"),
                )
            else:
                row["error"] = last
            print(row, flush=True)
            rows.append(row)
    return rows


def plan_captures(tmp: Path) -> dict:
    captures = ROOT / "examples" / "captures"
    out = tmp / "plan.json"
    rc, last, wall = _scl(
        [
            "plan",
            "--target",
            str(captures / "target"),
            "--initial",
            str(captures / "initial"),
            "--out",
            str(out),
        ]
    )
    row: dict = {"exit_code": rc, "wall_s": round(wall)}
    if rc == 0:
        plan = json.loads(out.read_text())
        row["steps"] = [
            {"step": s["step"], "level": s["level"], "shape": s.get("shape")} for s in plan["steps"]
        ]
        truth = json.loads((captures / "target.ground-truth.json").read_text())
        row["ground_truth"] = {
            "shapes": sorted(o["shape"] for o in truth["objects"]),
            "levels": 1 + max(truth["meta"]["levels"]),
        }
    else:
        row["error"] = last
    print(row, flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "examples.json")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        report = {
            "command": portable_command("benchmarks/examples.py", argv or sys.argv[1:]),
            "commit": git_commit(),
            "captures": plan_captures(Path(tmp)),
            "structures": build_structures(Path(tmp)),
        }
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
