"""Where a result came from: the commit of the code that measured it."""

from __future__ import annotations

import os
import subprocess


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
