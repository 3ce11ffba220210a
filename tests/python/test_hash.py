"""A scene stepped from Python reaches the state_hash `meltburn run` prints for the same frames."""
import json
import os
import subprocess

import pytest

import meltburn


def stats_hashes(out_dir):
    lines = (out_dir / "stats.jsonl").read_text().splitlines()
    return [json.loads(line)["state_hash"] for line in lines]


def test_stepping_from_python_reaches_the_hashes_of_meltburn_run(plume, tmp_path):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    reports = [sim.step_frame() for _ in range(plume["frames"])]
    assert [r["frame"] for r in reports] == [1, 2, 3]
    assert int(reports[-1]["state_hash"], 16) == sim.state_hash()

    scene_file = tmp_path / "plume.json"
    scene_file.write_text(json.dumps(plume))
    cli = os.environ.get("MELTBURN_CLI")
    if not cli:
        pytest.skip("MELTBURN_CLI is not set (ctest sets it)")
    subprocess.run([cli, "run", str(scene_file), "--out", str(tmp_path / "cli"), "--quiet"], check=True)
    assert [r["state_hash"] for r in reports] == stats_hashes(tmp_path / "cli")


def test_run_bakes_as_the_command_does(plume, tmp_path):
    scene = meltburn.Scene.from_dict(plume)
    result = meltburn.run(scene, out=str(tmp_path / "bake"), frames=2, threads=1, quiet=True)
    assert result["first_frame"] == 1 and result["last_frame"] == 2
    hashes = stats_hashes(tmp_path / "bake")
    assert len(hashes) == 2 and int(hashes[-1], 16) == result["state_hash"]
    assert (tmp_path / "bake" / "last_frame").read_text().strip() == "2"
    # Resumed and extended to the scene's 3 frames: the same hash as stepping 3 frames.
    resumed = meltburn.run(scene, out=str(tmp_path / "bake"), resume=True, quiet=True)
    assert resumed["first_frame"] == 3 and resumed["last_frame"] == 3
    sim = meltburn.Simulation(scene)
    for _ in range(3):
        sim.step_frame()
    assert resumed["state_hash"] == sim.state_hash()


def test_one_and_two_threads_give_the_same_hash(plume):
    scene = meltburn.Scene.from_dict(plume)
    hashes = []
    for threads in (1, 2):
        sim = meltburn.Simulation(scene, threads=threads)
        assert sim.threads == threads
        sim.step_frame()
        hashes.append(sim.state_hash())
    assert hashes[0] == hashes[1]
