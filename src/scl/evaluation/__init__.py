"""Scorers: measurements of the robot side against the world's truth (datasets, scene files).

They sit on the world side of the boundary (docs/architecture.md): they read stored ground truth,
which the robot side never may.
"""
