"""sim stage of the scl pipeline: the PyBullet world, cameras, sensors and the robot cell.

Importing this package imports PyBullet without its banner: the C extension prints its build
time on stderr when it is first imported, which would otherwise be the first line a user sees
from every command, before its progress, warnings or one-line error.
"""

from __future__ import annotations

import ctypes
import os
import sys


def _import_pybullet_quietly() -> None:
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


_import_pybullet_quietly()
