"""Perception: multi-view RGB-D observations → identified, posed objects (issue 3).

Stages, each a module with dataclasses between them:

- :mod:`scl.perception.fusion`: cameras → one filtered, voxelised world-frame cloud.
- :mod:`scl.perception.segmentation`: PointNet++ per-point class + centre offset → instances.
- :mod:`scl.perception.classify`: PointNet++ object classifier → class + 256-d embedding.
- :mod:`scl.perception.pose`: multi-hypothesis, visibility-aware ICP against the class mesh.
- :mod:`scl.perception.correspondence`: initial ↔ target one-to-one assignment per class.
- :mod:`scl.perception.pipeline`: ``perceive(observation, models)`` → ``list[DetectedObject]``.
"""
