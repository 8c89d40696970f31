"""Does a block dropped flat onto the table stay standing? (issue 5, the faults suite)

A grip lost in transport drops the held block from the transport height. This drops one
catalog shape, standing on its canonical bottom face, from a grid of heights (its bottom above
the table) and horizontal speeds, in the executor's world (CONTRACT §1 physics, friction
anchors, sleeping), and prints whether it ends standing (``U``) or on its side (``S``) after
``--seconds``, with how far it went.

Usage::

    .venv/bin/python benchmarks/drop_topple.py --shape cylinder
"""

from __future__ import annotations

import argparse

import numpy as np
import pybullet as p

HEIGHTS_M = (0.01, 0.03, 0.06, 0.1, 0.15, 0.2)
SPEEDS_M_S = (0.0, 0.1, 0.3, 0.5)


def drop(shape: str, height_m: float, speed_m_s: float, seconds: float) -> tuple[bool, float]:
    """(still standing, horizontal distance travelled in m) of one drop."""
    from scl.core.geometry import Pose
    from scl.core.scene import ObjectSpec
    from scl.execution.executor import ExecutorConfig
    from scl.objects.catalog import get_class
    from scl.sim.episode import executor_world

    half_height = float(np.ptp(get_class(shape).mesh.vertices[:, 2])) / 2
    with executor_world(ExecutorConfig()) as world:
        spec = ObjectSpec(
            0, shape, Pose.from_arrays([0.0, 0.0, height_m + half_height], [0, 0, 0, 1])
        )
        body = world.spawn_object(spec).body_id
        p.resetBaseVelocity(body, [speed_m_s, 0, 0], [0, 0, 0], physicsClientId=world.client_id)
        world.step(round(seconds * 240))
        pose = world.pose(0)
    up = pose.rotation_matrix[:, 2]
    return abs(float(up[2])) > 0.9, float(np.linalg.norm(pose.position_array[:2]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="cylinder")
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args(argv)
    print(f"{args.shape}: bottom height (m) × horizontal speed (m/s) {SPEEDS_M_S}")
    for h in HEIGHTS_M:
        cells = []
        for v in SPEEDS_M_S:
            standing, distance = drop(args.shape, h, v, args.seconds)
            cells.append(f"{'U' if standing else 'S'} {distance:5.2f} m")
        print(f"{h:5.2f}  " + "  ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
