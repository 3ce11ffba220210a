"""numpy views alias the engine's arrays: no copy, the engine's index order, writes seen by the next step."""
import numpy as np
import pytest

import meltburn
from conftest import shipped

DENSITY = "fluid/SmokeDensity/value"


def test_grids_are_nx_ny_nz_views_of_cell_i_j_k(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    names = sim.fields()
    assert DENSITY in names and "fluid/MacVelocity/u" in names
    sim.step_frame()
    rho = sim.field(DENSITY)
    # 16 x 32 x 16 cells (the domain is 1 x 2 x 1 m); u lives on the x-faces.
    assert rho.shape == (16, 32, 16) and rho.dtype == np.float32
    assert sim.field("fluid/MacVelocity/u").shape == (17, 32, 16)
    # The vent is at the bottom (y = 0.12 m, cells j = 0..4): after one frame the smoke is there.
    by_height = rho.sum(axis=(0, 2))
    assert by_height[:5].sum() > 0.9 * by_height.sum()
    # Symmetric about the vent's centre in x and z up to the ball's offset: the mass is centred.
    i, j, k = np.unravel_index(np.argmax(rho), rho.shape)
    assert 4 <= i <= 11 and 4 <= k <= 11


def test_a_view_follows_the_engine_across_steps_without_refetching(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    rho = sim.field(DENSITY)
    before = rho.copy()
    for _ in range(2):
        sim.step_frame()
    assert not np.array_equal(rho, before)
    assert np.array_equal(rho, sim.field(DENSITY))


@pytest.mark.parametrize(
    "name", ["smoke_plume", "fire_burner", "dam_break", "melting_torus", "paper/burning_pinned_sheet", "ball_pool"]
)
def test_every_grid_keeps_its_allocation(name):
    # The double-buffered advections copy back rather than swap, so a grid's view never goes stale.
    sim = meltburn.Simulation(meltburn.Scene.from_dict(shipped(name, 16, 2)))
    # (A grid still empty, sized by the first step, has nothing to alias yet.)
    grids = {n: sim.field(n) for n in sim.fields() if sim.field(n).ndim == 3 and sim.field(n).size}
    assert len(grids) >= 6
    for _ in range(2):
        sim.step_frame()
    for n, view in grids.items():
        assert view.ctypes.data == sim.field(n).ctypes.data, n
        assert np.array_equal(view, sim.field(n), equal_nan=True), n


def test_a_write_into_a_view_is_seen_by_the_next_step(plume):
    scene = meltburn.Scene.from_dict(plume)
    a, b = meltburn.Simulation(scene), meltburn.Simulation(scene)
    a.step_frame()
    b.step_frame()
    assert a.state_hash() == b.state_hash()
    a.field(DENSITY)[8, 5, 8] = 5.0  # a puff of smoke in the stream above the vent
    assert a.state_hash() != b.state_hash()
    a.step_frame()
    b.step_frame()
    moved = a.field(DENSITY) - b.field(DENSITY)
    # The next step advected it: it reached its neighbours, above it most (the stream rises slowly there,
    # about 0.05 m/s), and its centre of mass rose.
    assert np.count_nonzero(np.abs(moved) > 1e-3) >= 5
    assert moved[8, 6, 8] > moved[8, 4, 8] and moved[8, 6, 8] > 1e-3
    height = (moved.sum(axis=(0, 2)) * np.arange(moved.shape[1])).sum() / moved.sum()
    assert height > 5.0 and moved.sum() > 4.0


def test_derived_arrays_are_read_only(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    div = sim.field("fluid/DivergenceSource/value")
    assert not div.flags.writeable
    with pytest.raises(ValueError):
        div[0, 0, 0] = 1.0
    assert sim.field(DENSITY).flags.writeable
    with pytest.raises(KeyError):
        sim.field("fluid/Nothing/value")


def test_mesh_nodes_are_n_by_3_and_detach_when_the_mesh_changes():
    sim = meltburn.Simulation(meltburn.Scene.from_dict(shipped("melting_torus", 16, 2)))
    nodes = sim.field("torus/SolidMesh/node_positions")
    temperature = sim.field("torus/SolidMesh/temperature")
    assert nodes.ndim == 2 and nodes.shape[1] == 3 and nodes.shape[0] == temperature.shape[0] > 100
    assert not nodes.flags.writeable and temperature.flags.writeable
    # The torus (centre 0.5, radius 0.3 + 0.1) lies in the unit cube, around y = 0.5.
    assert nodes.min() > 0.0 and nodes.max() < 1.0 and abs(nodes[:, 1].mean() - 0.5) < 0.05
    kept = nodes.copy()
    report = sim.step_frame()
    # The melting remeshed the torus: the old view kept its values (its memory is its own now), a new
    # view shows the new mesh.
    assert np.array_equal(nodes, kept)
    now = sim.field("torus/SolidMesh/node_positions")
    assert now.shape[0] == report["solid_nodes"]["torus"]
    assert report["solid_volume"]["torus"] > 0


def test_a_nan_written_into_a_view_stops_the_step_naming_system_and_cell(plume):
    sim = meltburn.Simulation(meltburn.Scene.from_dict(plume))
    sim.field("fluid/Temperature/value")[3, 3, 3] = float("nan")
    with pytest.raises(meltburn.SimulationError) as err:
        sim.step_frame()
    assert err.value.frame == 1 and err.value.system
    assert "fluid/Temperature/value at cell (3, 3, 3)" in str(err.value)


def test_particle_positions_are_one_n_by_3_view_the_next_step_reads():
    scene = shipped("dam_break", 16, 1)
    sim = meltburn.Simulation(meltburn.Scene.from_dict(scene))
    pos = sim.field("fluid/LiquidParticles/position")
    radius = sim.field("fluid/LiquidParticles/radius")
    assert pos.shape == (radius.shape[0], 3) and radius.shape[0] > 1000
    assert pos.dtype == np.float32 and pos.flags.writeable
    # One allocation, x y z of a particle side by side: no copy was made to give the (N, 3) shape.
    assert pos.strides == (12, 4) and pos.base is not None
    assert np.array_equal(sim.field("fluid/LiquidParticles/position"), pos)
    # The column of water fills x < 0.6 of the 2 x 1 x 1 tank; its markers live within 3 cells of its surface.
    assert pos.min() >= 0.0 and pos[:, 1:].max() <= 1.0 and pos[:, 0].max() < 0.6 + 3 * 2.0 / 16
    # A write reaches the engine: a NaN in particle 7's y stops the next step, naming the array and element.
    pos[7, 1] = float("nan")
    with pytest.raises(meltburn.SimulationError) as err:
        sim.step_frame()
    assert "fluid/LiquidParticles/position at element 7 (y)" in str(err.value)
