from scl.data.seeds import HELD_OUT_SPLIT, SPLITS, scene_seed

TEST_7_0 = 210627807738675028
"""``scene_seed(7, "test", 0)`` before the held-out split was added."""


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


def test_the_held_out_stream_shares_no_seed_and_leaves_the_others_as_they_were():
    """Appending the held-out split changed no existing seed (the value below is the test
    stream's scene 0 of seed 7, as the benchmark suites have always drawn it), and no
    held-out seed is one of the development or training streams'."""
    assert HELD_OUT_SPLIT == "heldout" and SPLITS[HELD_OUT_SPLIT] == max(SPLITS.values())
    assert scene_seed(7, "test", 0) == TEST_7_0
    others = {scene_seed(7, split, i, p) for split in ("train", "val", "test")
              for i in range(100) for p in ("structure", "layout")}  # fmt: skip
    held_out = {scene_seed(7, HELD_OUT_SPLIT, i, p) for i in range(100)
                for p in ("structure", "layout")}  # fmt: skip
    assert len(held_out) == 200 and not held_out & others
