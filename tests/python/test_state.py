"""Callbacks, cancelling, and states saved and loaded in memory and as checkpoints."""
import pytest

import meltburn


def hash_after(scene, frames):
    sim = meltburn.Simulation(scene)
    for _ in range(frames):
        sim.step_frame()
    return sim.state_hash()


def test_callbacks_see_every_substep_and_frame(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    substeps, frames = [], []
    sim.on_substep(substeps.append)  # returns None: carry on
    sim.on_frame(frames.append)
    report = sim.step_frame()
    assert len(substeps) == report["substeps"] >= 2
    assert substeps[-1]["frame_fraction"] == pytest.approx(1.0)
    assert [s["substep"] for s in substeps] == list(range(1, len(substeps) + 1))
    assert frames == [report]


def test_a_cancel_stops_cleanly_and_a_saved_state_resumes_to_the_same_hash(plume):
    scene = meltburn.Scene.from_dict(plume)
    sim = meltburn.Simulation(scene)
    sim.step_frame()
    saved = sim.save_state()
    seen = []
    sim.on_substep(lambda info: seen.append(info) or len(seen) < 2)  # False at the second substep
    with pytest.raises(meltburn.Cancelled):
        sim.step_frame()
    assert len(seen) == 2 and sim.frame == 1
    sim.on_substep(None)
    sim.load_state(saved)
    assert sim.frame == 1 and sim.state_hash() == saved.hash()
    sim.step_frame()
    sim.step_frame()
    assert sim.state_hash() == hash_after(scene, 3)


def test_a_callbacks_exception_cancels_and_is_raised(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    saved = sim.save_state()
    sim.on_frame(lambda report: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        sim.step_frame()
    sim.on_frame(None)
    sim.load_state(saved)
    assert sim.frame == 0
    sim.step_frame()
    assert sim.frame == 1


def test_stepping_from_a_callback_is_refused(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    errors = []

    def again(info):
        try:
            sim.step_frame()
        except RuntimeError as e:
            errors.append(str(e))

    sim.on_substep(again)
    sim.step_frame()
    assert errors and "while the simulation is stepping" in errors[0]


def test_checkpoints_round_trip_and_read_a_bakes(plume, tmp_path):
    scene = meltburn.Scene.from_dict(plume)
    sim = meltburn.Simulation(scene)
    sim.step_frame()
    sim.save_checkpoint(str(tmp_path / "one.h5"))
    other = meltburn.Simulation(scene)
    other.load_checkpoint(str(tmp_path / "one.h5"))
    assert other.frame == 1 and other.state_hash() == sim.state_hash()
    # A bake's checkpoint, frame 2, continued here to frame 3.
    meltburn.run(scene, out=str(tmp_path / "bake"), frames=2, quiet=True)
    other.load_checkpoint(str(tmp_path / "bake" / "checkpoints" / "state.0002.h5"))
    other.step_frame()
    assert other.state_hash() == hash_after(scene, 3)
    with pytest.raises(meltburn.IoError):
        other.load_checkpoint(str(tmp_path / "missing.h5"))



def test_the_gil_is_released_while_the_engine_steps(plume):
    # Another Python thread can run while the engine steps: it finds the simulation busy. Were the GIL held
    # through the step (no callbacks, so no bytecode runs in it), that thread could never see it so.
    import threading
    import time

    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume), threads=1)
    seen, done = threading.Event(), threading.Event()

    def poll():
        while not done.is_set():
            try:
                sim.state_hash()
            except RuntimeError as e:
                assert "stepping in another thread" in str(e)
                seen.set()
                return

    thread = threading.Thread(target=poll)
    thread.start()
    try:
        deadline = time.monotonic() + 10
        while not seen.is_set() and time.monotonic() < deadline:
            sim.step_frame()
    finally:
        done.set()
        thread.join()
    assert seen.is_set()
