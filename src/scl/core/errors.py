"""Errors the project raises for bad input; each carries a one-line message for the user."""


class SclError(Exception):
    """Base class: the CLI prints ``error: <message>`` and exits non-zero for these."""


class SceneFormatError(SclError):
    """A scene file (or in-memory scene) breaks the contract (CONTRACT.md §3)."""


class DatasetError(SclError):
    """A dataset folder is missing, corrupt, partial or inconsistent."""


class CaptureError(SclError):
    """A capture folder (CONTRACT.md §4) is missing files or holds inconsistent data."""
