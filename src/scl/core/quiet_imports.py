"""Quiet imports of dependencies that print on import.

PyBullet's C extension prints its build time on stderr when it is first imported; that line
would otherwise be the first a user sees from every command, before its progress, warnings or
one-line error. ``scl``'s package init imports it through :func:`import_pybullet_quietly`
before any module imports it by name.
"""

from __future__ import annotations

import ctypes
import os
import sys


def import_pybullet_quietly() -> None:
    """Import PyBullet (once) with stderr silenced while its C extension starts."""
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no usable stderr: nothing to keep clean
        import pybullet

        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            import pybullet  # noqa: F401

            ctypes.CDLL(None).fflush(None)  # C's buffers, before fd 2 is given back
    finally:
        os.dup2(saved, 2)
        os.close(saved)
