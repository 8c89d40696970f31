"""Errors raised by the perception stages (one-line messages, shown by the CLI)."""

from scl.core.errors import SclError


class PerceptionError(SclError):
    """An observation (or a stage's input) cannot be perceived: bad shapes, no frames, ..."""
