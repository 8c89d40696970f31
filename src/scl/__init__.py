"""scl: multi-level rearrangement planning with structural concept learning.

The package is organised by pipeline stage (see docs/architecture.md): ``core`` holds the typed
values passed between stages, ``objects`` the block catalog, ``sim`` the PyBullet world and
cameras, ``scenes`` the structure generator, and ``data`` datasets on disk.
"""

__version__ = "0.1.0"

from scl.core.quiet_imports import import_pybullet_quietly

import_pybullet_quietly()  # before any module imports it by name (it prints a banner)
