"""Shared helpers of the Python module's tests: the shipped scenes, shrunk so that each test takes seconds."""
import json
import os
import pathlib

import pytest

SOURCE_DIR = pathlib.Path(os.environ.get("MELTBURN_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))


def shipped(name, resolution, frames):
    """scenes/NAME.json as a dict, at a smaller grid and frame count, without VDB frames."""
    scene = json.loads((SOURCE_DIR / "scenes" / (name + ".json")).read_text())
    scene["fluid"]["resolution"] = resolution
    scene["frames"] = frames
    scene["output"] = {"vdb": False}
    return scene


@pytest.fixture
def plume():
    """The smoke plume (the default scene) at 16 cells across, 3 frames: two or more substeps a frame."""
    return shipped("smoke_plume", 16, 3)
