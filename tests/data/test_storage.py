import h5py
import numpy as np
import pytest

from scl.core.errors import DatasetError
from scl.data.generate import DatasetSettings, produce_record
from scl.data.storage import DatasetPaths, is_complete, read_record, write_record
from scl.scenes.generator import GeneratorConfig, StructureGenerator


@pytest.fixture(scope="module")
def record():
    with StructureGenerator(GeneratorConfig()) as gen:
        return produce_record(gen, DatasetSettings(num_scenes=1, seed=3, resolution=64), 0)


def test_round_trip(tmp_path, record):
    paths = DatasetPaths(tmp_path)
    paths.make_dirs()
    write_record(paths, record)
    back = read_record(paths, 0)
    assert back.target == record.target and back.initial == record.initial
    for a, b in zip(back.target_observation.frames, record.target_observation.frames, strict=True):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_array_equal(a.instance_ids, b.instance_ids)
        np.testing.assert_array_equal(a.view.T_world_camera, b.view.T_world_camera)
    assert len(back.initial_observation.frames) == 3
    with h5py.File(paths.record(0)) as f:
        np.testing.assert_array_equal(f["ground_truth/adjacency"][()], record.target.adjacency())
        assert f["target/camera_0/depth_m"].compression == "gzip"


def test_corrupt_partial_and_edited_files_are_detected(tmp_path, record):
    paths = DatasetPaths(tmp_path)
    paths.make_dirs()
    write_record(paths, record)
    assert is_complete(paths, 0)
    # Edited scene file: no longer matches its record.
    text = paths.scene(0).read_text()
    edited = text.replace('"shape": "', '"shape": "', 1).replace("\n", "\n\n", 1)
    paths.scene(0).write_text(edited)
    with pytest.raises(DatasetError, match="does not match"):
        read_record(paths, 0)
    paths.scene(0).write_text(text)
    # Truncated record.
    data = paths.record(0).read_bytes()
    paths.record(0).write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="corrupt"):
        read_record(paths, 0)
    assert not is_complete(paths, 0)
    # Flipped bytes inside compressed image data: Fletcher-32 catches them on read.
    paths.record(0).write_bytes(data)
    with h5py.File(paths.record(0)) as f:
        offset = f["target/camera_0/rgb"].id.get_chunk_info(0).byte_offset
    corrupted = bytearray(data)
    for k in range(offset + 40, offset + 60):
        corrupted[k] ^= 0xFF
    paths.record(0).write_bytes(bytes(corrupted))
    with pytest.raises(DatasetError):
        read_record(paths, 0)
    # Missing scene file: incomplete.
    paths.record(0).write_bytes(data)
    paths.scene(0).unlink()
    with pytest.raises(DatasetError, match="missing"):
        read_record(paths, 0)
