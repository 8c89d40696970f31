"""The 8-class block catalog (CONTRACT.md §2): exact geometry, collision pieces, mass, symmetry,
resting orientations by role, and the URDF/OBJ assets PyBullet loads."""

from scl.objects.catalog import CATALOG, ObjectClass, get_class

__all__ = ["CATALOG", "ObjectClass", "get_class"]
