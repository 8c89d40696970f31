from scl.data.seeds import scene_seed


def test_streams_are_distinct_and_reproducible():
    seeds = {
        scene_seed(7, split, i, purpose)
        for split in ("train", "val", "test")
        for i in range(200)
        for purpose in ("structure", "layout", "noise")
    }
    assert len(seeds) == 3 * 200 * 3
    assert scene_seed(7, "val", 3) == scene_seed(7, "val", 3)
    assert scene_seed(7, "val", 3) != scene_seed(8, "val", 3)
