"""Pictures for people: colour maps for depth and instance masks, camera montages, figures."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from scl.core.observation import BACKGROUND_ID, CameraFrame


def depth_to_rgb(depth_m: NDArray[np.float32]) -> NDArray[np.uint8]:
    """Near = bright, far = dark, no reading = black (turbo-like ramp via matplotlib)."""
    from matplotlib import colormaps

    valid = depth_m > 0
    out = np.zeros((*depth_m.shape, 3), dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth_m[valid], [1, 99])
        t = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
        rgb = colormaps["turbo"](1.0 - t)[..., :3]
        out[valid] = (rgb[valid] * 255).astype(np.uint8)
    return out


def instances_to_rgb(instance_ids: NDArray[np.int32]) -> NDArray[np.uint8]:
    """A distinct colour per object id; background black."""
    from matplotlib import colormaps

    out = np.zeros((*instance_ids.shape, 3), dtype=np.uint8)
    palette = (np.asarray(colormaps["tab20"].colors) * 255).astype(np.uint8)
    fg = instance_ids != BACKGROUND_ID
    out[fg] = palette[instance_ids[fg] % len(palette)]
    return out


def frame_panels(frame: CameraFrame) -> list[NDArray[np.uint8]]:
    """RGB, depth and (when known) instance panels of one camera frame."""
    panels = [frame.rgb, depth_to_rgb(frame.depth_m)]
    if frame.instance_ids is not None:
        panels.append(instances_to_rgb(frame.instance_ids))
    return panels


def montage(rows: Sequence[Sequence[NDArray[np.uint8]]], gap_px: int = 4) -> NDArray[np.uint8]:
    """Tile equally sized RGB images into a grid with white gaps."""
    h, w = rows[0][0].shape[:2]
    ncols = max(len(r) for r in rows)
    out = np.full(
        (len(rows) * (h + gap_px) - gap_px, ncols * (w + gap_px) - gap_px, 3), 255, np.uint8
    )
    for i, row in enumerate(rows):
        for j, image in enumerate(row):
            y, x = i * (h + gap_px), j * (w + gap_px)
            out[y : y + h, x : x + w] = image
    return out


def side_by_side(images: Sequence[NDArray[np.uint8]], gap_px: int = 6) -> NDArray[np.uint8]:
    """RGB images of one height (and any widths) in a row, with white gaps."""
    h = images[0].shape[0]
    width = sum(im.shape[1] for im in images) + gap_px * (len(images) - 1)
    out = np.full((h, width, 3), 255, np.uint8)
    x = 0
    for image in images:
        out[:, x : x + image.shape[1]] = image
        x += image.shape[1] + gap_px
    return out


def save_png(image: NDArray[np.uint8], path) -> None:
    from PIL import Image

    Image.fromarray(image).save(path)
