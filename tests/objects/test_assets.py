import pybullet as p

from scl.core.scene import SHAPE_NAMES
from scl.objects.assets import ASSET_DIR, asset_files, urdf_path


def test_committed_assets_match_the_geometry_in_code():
    expected = asset_files()
    on_disk = {f.name for f in ASSET_DIR.iterdir() if f.suffix in {".obj", ".urdf"}}
    assert on_disk == set(expected), "run `python -m scl.objects.assets`"
    for name, text in expected.items():
        assert (ASSET_DIR / name).read_text() == text, f"{name} is stale"


def test_every_urdf_loads_with_the_catalog_mass():
    from scl.objects import get_class

    cid = p.connect(p.DIRECT)
    try:
        for name in SHAPE_NAMES:
            body = p.loadURDF(str(urdf_path(name)), physicsClientId=cid)
            mass = p.getDynamicsInfo(body, -1, physicsClientId=cid)[0]
            assert abs(mass - get_class(name).mass_kg()) < 1e-9
    finally:
        p.disconnect(cid)
