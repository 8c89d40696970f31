"""Micro-benchmark of the point-cloud operators: ``python -m scl.models.bench``.

Times FPS (16 clouds x 1024 points -> 512 each), the first PointNet++ ball query on the result
(r = 0.2, <= 64 neighbours, points uniform in the unit cube) and the 3-NN search of feature
propagation, on whatever device is given.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from scl.models.ops import ball_query, farthest_point_sample, fpsample_available, knn


def _time_ms(fn: Callable[[], object], repeats: int, device: torch.device) -> float:
    fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / repeats * 1e3


def run(
    graphs: int = 16, points: int = 1024, repeats: int = 5, device: str = "cpu"
) -> dict[str, float]:
    """Mean wall time in milliseconds of each operation, keyed by name."""
    dev = torch.device(device)
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(graphs * points, 3, generator=gen).to(dev)
    batch = torch.arange(graphs, device=dev).repeat_interleave(points)
    idx = farthest_point_sample(pos, batch, 0.5, random_start=False)
    out = {
        "fps_torch": _time_ms(
            lambda: farthest_point_sample(pos, batch, 0.5, random_start=False), repeats, dev
        ),
        "ball_query_r0.2_k64": _time_ms(
            lambda: ball_query(pos, pos[idx], batch, batch[idx], 0.2, 64), repeats, dev
        ),
        "knn_k3": _time_ms(lambda: knn(pos[idx], pos, batch[idx], batch, 3), repeats, dev),
    }
    if dev.type == "cpu" and fpsample_available():
        out["fps_fpsample"] = _time_ms(
            lambda: farthest_point_sample(pos, batch, 0.5, False, backend="fpsample"), repeats, dev
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--graphs", type=int, default=16)
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    results = run(args.graphs, args.points, args.repeats, args.device)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, device {args.device}")
    for name, ms in results.items():
        print(f"{name:>22s}: {ms:8.1f} ms")


if __name__ == "__main__":
    main()
