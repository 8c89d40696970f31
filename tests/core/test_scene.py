import contextlib
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scl.core.errors import SceneFormatError
from scl.core.scene import (
    BELOW_TABLE_TOLERANCE_M,
    SCENE_FORMAT,
    WORKSPACE_LIMIT_M,
    read_scene,
    scene_from_dict,
    scene_to_json,
    write_scene,
)


def doc(**overrides):
    base = {
        "format": SCENE_FORMAT,
        "objects": [
            {
                "id": 0,
                "shape": "cuboid",
                "position": [0.01, -0.02, 0.03],
                "orientation": [0, 0, 0, 1],
            },
            {
                "id": 5,
                "shape": "scuboid",
                "position": [0.01, -0.02, 0.0675],
                "orientation": [0, 0, 0, 1],
            },
        ],
        "dependencies": [[5, 0]],
    }
    base.update(overrides)
    return base


def test_contract_example_round_trips(tmp_path):
    scene = scene_from_dict(doc())
    assert scene.ids == [0, 5]
    assert scene.dependencies == ((5, 0),)
    assert scene.adjacency()[1, 0] and not scene.adjacency()[0, 1]
    path = tmp_path / "s.json"
    write_scene(scene, path)
    assert read_scene(path) == scene
    assert scene_to_json(read_scene(path)) == path.read_text()


def bad(mutator):
    d = doc()
    mutator(d)
    return d


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.update(format="scl.scene/9"), "format"),
        (lambda d: d["objects"][0].update(shape="sphere"), "objects[0].shape"),
        (lambda d: d["objects"][1].update(id=0), "objects[1].id"),
        (lambda d: d["objects"][0].update(position=[0, math.nan, 0.03]), "objects[0].position"),
        (lambda d: d["objects"][0].update(orientation=[0, 0, 0, 2]), "objects[0].orientation"),
        (lambda d: d["objects"][0].update(position=[0, 0, -0.05]), "below the table"),
        (lambda d: d.update(dependencies=[[5, 7]]), "unknown object id 7"),
        (lambda d: d.update(dependencies=[[5, 0], [0, 5]]), "cycle"),
        (lambda d: d["objects"][0].update(mass=-1), "objects[0].mass"),
        (lambda d: d["objects"][0].update(id=True), "objects[0].id"),
        (lambda d: d["objects"][1].update(position=[1e300, 0, 0.03]), "objects[1].position"),
        (lambda d: d["objects"][0].update(position=[0, -10.5, 0.03]), "outside the workspace"),
        (lambda d: d["objects"][0].update(position=[0, 0, 11.0]), "outside the workspace"),
    ],
)
def test_reader_rejects_with_field_named(tmp_path, mutate, field):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad(mutate)))
    with pytest.raises(SceneFormatError) as info:
        read_scene(path)
    message = str(info.value)
    assert str(path) in message and field in message and "\n" not in message


def test_reader_rejects_non_json_and_missing(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(SceneFormatError, match="not valid JSON"):
        read_scene(path)
    with pytest.raises(SceneFormatError, match="no such file"):
        read_scene(tmp_path / "missing.json")


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=20,
)


def object_like():
    return st.fixed_dictionaries(
        {},
        optional={
            "id": st.one_of(st.integers(-2, 5), json_values),
            "shape": st.sampled_from(["cube", "roof", "sphere", ""]) | json_values,
            "position": st.lists(st.floats(allow_nan=True) | json_values, max_size=4),
            "orientation": st.lists(st.floats(-1, 1) | json_values, max_size=5),
            "mass": st.floats() | json_values,
        },
    )


scene_like = st.fixed_dictionaries(
    {},
    optional={
        "format": st.just(SCENE_FORMAT) | json_values,
        "objects": st.lists(object_like(), max_size=4) | json_values,
        "dependencies": st.lists(st.lists(st.integers(-1, 5) | json_values, max_size=3), max_size=4)
        | json_values,
        "meta": json_values,
    },
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=scene_like | json_values)
def test_reader_never_crashes_with_anything_but_its_error(data):
    try:
        scene_from_dict(data, "fuzz.json")
    except SceneFormatError as exc:
        assert str(exc).startswith("fuzz.json: ") and "\n" not in str(exc)


@settings(max_examples=100, deadline=None)
@given(text=st.text(max_size=200) | st.binary(max_size=200).map(lambda b: b.decode("latin-1")))
def test_reader_on_arbitrary_file_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "s.json"
    path.write_text(text, encoding="utf-8")
    with contextlib.suppress(SceneFormatError):
        read_scene(path)


coordinate = st.floats(allow_nan=False, allow_infinity=False) | st.floats(-12.0, 12.0)


@settings(max_examples=200, deadline=None)
@given(x=coordinate, y=coordinate, z=coordinate)
def test_positions_outside_the_workspace_are_rejected_naming_the_field(x, y, z):
    """Any finite position: accepted inside the workspace and above the table, otherwise one
    line naming the file and the field (far-away numbers such as 1e300 never reach a
    renderer)."""
    d = doc()
    d["objects"][1]["position"] = [x, y, z]
    inside = abs(x) <= WORKSPACE_LIMIT_M and abs(y) <= WORKSPACE_LIMIT_M
    inside = inside and -BELOW_TABLE_TOLERANCE_M <= z <= WORKSPACE_LIMIT_M
    try:
        scene = scene_from_dict(d, "ws.json")
    except SceneFormatError as exc:
        message = str(exc)
        assert not inside, message
        assert message.startswith("ws.json: objects[1].position: ") and "\n" not in message
        assert "outside the workspace" in message or "below the table" in message
    else:
        assert inside
        assert scene.object(5).pose.position == pytest.approx((x, y, z))
