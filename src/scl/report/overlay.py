"""Perception's segmentation drawn on the camera images: every detected block's points,
projected into each camera, in one colour per detection, labelled with its number and class."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from scl.core.observation import CameraFrame, CameraView

#: distinct, readable colours for detections (cycled)
PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
    (145, 30, 180), (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212),
    (0, 128, 128), (220, 190, 255), (170, 110, 40), (255, 250, 200), (128, 0, 0),
    (170, 255, 195), (128, 128, 0), (255, 215, 180), (0, 0, 128), (128, 128, 128),
)  # fmt: skip


def detection_colour(k: int) -> tuple[int, int, int]:
    return PALETTE[k % len(PALETTE)]


def project_points(
    view: CameraView, points_world: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Pixel coordinates ``(N, 2)`` of world points in ``view`` and which lie in front of the
    camera and inside the image (camera frame: x right, y down, z forward)."""
    T_camera_world = np.linalg.inv(view.T_world_camera)
    p = points_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    z = p[:, 2]
    in_front = z > 1e-6
    uv = np.full((len(p), 2), -1.0)
    uv[in_front] = (p[in_front, :2] / z[in_front, None]) @ view.K[:2, :2].T + view.K[:2, 2]
    inside = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < view.width)
    inside &= (uv[:, 1] >= 0) & (uv[:, 1] < view.height)
    return uv, inside


def segmentation_overlay(
    frame: CameraFrame,
    segments_world: Sequence[NDArray[np.float64]],
    labels: Sequence[str],
    dot_px: int = 2,
    margin_px: int = 40,
    height_px: int = 420,
) -> NDArray[np.uint8]:
    """``frame``'s colour image, dimmed, with each segment's points drawn in its colour and its
    label at the points' median pixel; cropped to the segments (plus ``margin_px``) and scaled
    to ``height_px``, labels drawn after scaling so that they stay readable."""
    image = Image.fromarray((frame.rgb.astype(np.float32) * 0.6).astype(np.uint8))
    draw = ImageDraw.Draw(image)
    projected = []
    for k, points in enumerate(segments_world):
        uv, inside = project_points(frame.view, np.asarray(points, dtype=np.float64))
        uv = uv[inside]
        projected.append(uv)
        colour = detection_colour(k)
        for u, v in uv:
            draw.rectangle((u - dot_px / 2, v - dot_px / 2, u + dot_px / 2, v + dot_px / 2), colour)
    seen = [uv for uv in projected if len(uv)]
    box = (0, 0, frame.view.width, frame.view.height)
    if seen:
        lo, hi = np.concatenate(seen).min(axis=0), np.concatenate(seen).max(axis=0)
        box = (
            int(max(0, lo[0] - margin_px)),
            int(max(0, lo[1] - margin_px)),
            int(min(frame.view.width, hi[0] + margin_px)),
            int(min(frame.view.height, hi[1] + margin_px)),
        )
    scale = height_px / max(1, box[3] - box[1])
    image = image.crop(box).resize(
        (max(1, round((box[2] - box[0]) * scale)), height_px), Image.Resampling.LANCZOS
    )
    draw = ImageDraw.Draw(image)
    for k, (uv, label) in enumerate(zip(projected, labels, strict=True)):
        if not len(uv):
            continue
        u, v = (np.median(uv, axis=0) - box[:2]) * scale
        text = draw.textbbox((u, v), label)
        draw.rectangle((text[0] - 2, text[1] - 1, text[2] + 2, text[3] + 1), fill=(0, 0, 0))
        draw.text((u, v), label, fill=detection_colour(k))
    return np.asarray(image)
