"""Scenes from dicts go through the JSON loader: same defaults, same validation, errors name the JSON path."""
import json

import numpy as np
import pytest

import meltburn
from conftest import SOURCE_DIR


def test_a_dict_builds_the_scene_its_json_file_does():
    path = SOURCE_DIR / "scenes" / "melting_torus.json"
    from_file = meltburn.Scene.load(str(path))
    from_dict = meltburn.Scene.from_dict(json.loads(path.read_text()))
    assert from_dict.to_dict() == from_file.to_dict()
    assert from_dict.name == "melting_torus" and from_dict.frames == 48
    assert repr(from_dict) == "<meltburn.Scene 'melting_torus'>" and meltburn.__version__


def test_defaults_are_the_loaders():
    resolved = meltburn.Scene.from_dict({}).to_dict()
    assert resolved["fps"] == 24 and resolved["fluid"]["resolution"] == 32
    assert resolved["fluid"]["size"] == [1.0, 2.0, 1.0]


def test_numpy_values_are_json_numbers():
    scene = meltburn.Scene.from_dict({"fluid": {"size": np.array([1.0, 1.0, 1.0]), "resolution": np.int64(8)}})
    assert scene.to_dict()["fluid"]["resolution"] == 8


@pytest.mark.parametrize(
    "change, path",
    [
        (lambda s: s["fluid"].update(resolution="fine"), "/fluid/resolution"),
        (lambda s: s["fluid"].update(resolutoin=16), "/fluid/resolutoin"),
        (lambda s: s["sources"][0]["shape"].update(radius=-0.1), "/sources/0/shape/radius"),
        (lambda s: s.update(fps=float("nan")), "/fps"),
        (lambda s: s["obstacles"][0].update(shape={1, 2}), "/obstacles/0/shape"),
    ],
)
def test_a_bad_dict_raises_scene_error_naming_the_json_path(plume, change, path):
    change(plume)
    with pytest.raises(meltburn.SceneError) as err:
        meltburn.Scene.from_dict(plume)
    assert isinstance(err.value, ValueError)
    assert err.value.path == path
    assert str(err.value).startswith(path + ": ")


def test_a_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(meltburn.SceneError, match="cannot read"):
        meltburn.Scene.load(str(tmp_path / "nothing.json"))
