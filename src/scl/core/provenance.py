"""Where a result came from: the commit of the code that measured it."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Sequence
from pathlib import Path


def git_commit() -> str | None:
    """The checkout's ``HEAD`` (``SCL_COMMIT`` overrides it, e.g. in a frozen copy); ``None``
    outside a git checkout."""
    if os.environ.get("SCL_COMMIT"):
        return os.environ["SCL_COMMIT"]
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def portable_command(script: str, argv: Sequence[str]) -> str:
    """``script argv…`` as a result file records it: arguments that are absolute paths inside
    the current folder are written relative to it, so the file names no machine's layout."""
    here = Path.cwd().resolve()
    parts = []
    for arg in argv:
        path = Path(arg)
        if path.is_absolute() and path.resolve().is_relative_to(here):
            arg = str(path.resolve().relative_to(here))
        parts.append(arg)
    return " ".join([script, *parts])
