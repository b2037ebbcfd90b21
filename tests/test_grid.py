import math

import numpy as np
import pytest

from beliefbot.localization import LocalizationError, PoseGrid
from beliefbot.maps import Pose, load_map


def test_cell_centres_and_indices_by_hand():
    grid = PoseGrid(load_map("tutorial"), 10, 5, 8)
    assert grid.shape == (10, 5, 8) and grid.dx == 0.5 and grid.dy == 1.0
    np.testing.assert_allclose(grid.xs[:2], [0.25, 0.75])
    np.testing.assert_allclose(grid.thetas, -math.pi + np.arange(8) * math.pi / 4)
    assert grid.pose_to_indices(Pose(0.6, 2.5, 0.0)) == (1, 2, 4)
    assert grid.pose_to_indices(Pose(0.6, 2.5, math.pi / 2 - 0.3)) == (1, 2, 6)
    assert grid.pose_to_indices(Pose(5.0, 5.0, -math.pi)) == (9, 4, 0)
    assert grid.indices_to_pose(1, 2, 6) == Pose(0.75, 2.5, math.pi / 2)


def test_k_shorthand_and_bad_sizes():
    assert PoseGrid(load_map("empty"), 20).shape == (20, 20, 20)
    with pytest.raises(LocalizationError, match="ntheta=0"):
        PoseGrid(load_map("empty"), 20, 20, 0)
    with pytest.raises(LocalizationError, match="outside the map"):
        PoseGrid(load_map("empty"), 20).pose_to_indices(Pose(-1, 0, 0))


def test_free_mask_by_hand():
    # tutorial at 10 x 10: centres 0.25, 0.75, ... The west column (x = 0.25) touches the wall
    # at exactly the robot's radius, so it is blocked; x = 0.75 is free unless near a box.
    grid = PoseGrid(load_map("tutorial"), 10)
    free = grid.free
    assert not free[0, :].any() and not free[-1, :].any()
    assert free[1, 5]                 # (0.75, 2.75): open floor
    assert not free[1, 8]             # (0.75, 4.25): inside the corner box
    assert not free[1, 7]             # (0.75, 3.75): exactly the radius below the box
    assert not free[5, 2]             # (2.75, 1.25): 0.15 m from the thin wall at x = 2.6
    assert free[3, 2]                 # (1.75, 1.25)


def test_default_shape_is_the_labs_grid_on_its_rooms_and_10_cm_5_degrees_elsewhere():
    from beliefbot.localization.grid import default_shape
    from beliefbot.maps import Map
    assert default_shape(load_map("tutorial")) == (20, 20, 20)
    floor = Map(name="floor", bounds=(0.0, 0.0, 24.4, 51.7), start=Pose(1, 1, 0))
    assert default_shape(floor) == (244, 517, 72)


def test_filter_bytes_counts_bins_belief_scratch_and_marginals():
    from beliefbot.localization.grid import filter_bytes
    cells = 244 * 517 * 72
    # one byte per sonar and cell, two float64 beliefs, three float64 (x, y) marginals, and
    # the sensor's log table of 256 x 256 float64 per sonar
    assert filter_bytes((244, 517, 72), 8) == cells * 8 + cells * 16 + 3 * 8 * 244 * 517 + 8 * 2 ** 19
    assert filter_bytes((244, 517, 72), 16) == cells * 16 + cells * 16 + 3 * 8 * 244 * 517 + 16 * 2 ** 19
    # the bins of a ring of five are padded to eight columns
    assert filter_bytes((10, 10, 10), 5) - 5 * 2 ** 19 == filter_bytes((10, 10, 10), 8) - 8 * 2 ** 19


def test_the_memory_a_filter_allocates_is_what_filter_bytes_says(rng):
    """tracemalloc sees numpy's allocations: building the filter from range bins and running
    full and selective updates allocates the belief, its scratch and the marginals, and no
    further belief-sized temporaries."""
    import tracemalloc

    from beliefbot.localization import GridFilter
    from beliefbot.localization.grid import filter_bytes
    from beliefbot.localization.ranges import RangeBins
    world = load_map("tutorial")
    grid = PoseGrid(world, 120, 120, 72)
    n = grid.geometry.n_sonars
    bins = RangeBins(rng.integers(0, 256, (72, 120, 120, n), dtype=np.uint8), 5.0)
    grid.free  # the mask is the grid's, made once
    belief_bytes = grid.size * 8
    # load the kernels (numba's compiler allocates too) and the sensor's table first
    # (the serial kernel and the parallel one, which the large filter may pick: a kernel
    # compiled while traced would count)
    for threads in (None, 2):
        small = GridFilter(PoseGrid(world, 6, 6, 4), RangeBins(bins.bins[:4, :6, :6].copy(), 5.0), selective=True,
                           threads=threads)
        small.predict(Pose(0.1, 0.0, 0.1))
        small.correct(np.full(n, 2.0))
        small.estimate()
    tracemalloc.start()
    try:
        f = GridFilter(grid, bins, selective=True)
        f.set_pose(Pose(1.2, 2.4, 0.3), (0.05, 0.05))
        f.predict(Pose(0.1, 0.0, 0.1))
        f.correct(np.full(n, 2.0))
        f.reset_uniform()
        f.predict(Pose(0.1, 0.0, 0.1))
        f.correct(np.full(n, 2.0))
        f.estimate()
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # the bins were given and the sensor's table was made before
    held = filter_bytes(grid.shape, n) - bins.bins.nbytes - n * 2 ** 19  # 256 x 256 float64 per sonar
    assert current <= held + belief_bytes // 5  # (x, y) masks, scratch rows, the window
    assert peak <= held + belief_bytes // 4, f"peak {peak / 1e6:.1f} MB over {held / 1e6:.1f} MB held"


def test_a_run_resolves_the_default_grid_and_refuses_one_too_large_for_memory(tmp_path):
    from beliefbot.behaviors.runs import RunConfig, RunError, plan
    from beliefbot.localization.grid import available_memory_bytes, describe_grid
    from beliefbot.tools.floorplan import write_building_map
    path = write_building_map(tmp_path / "floor.map", width_m=12.0, height_m=20.0, walls=2000)
    checked = plan(RunConfig(robot=f"sim:{path}"))
    assert checked.config.grid == (120, 200, 72)
    assert plan(RunConfig(robot="sim:tutorial")).config.grid == (20, 20, 20)
    line = describe_grid(checked.world, checked.config.grid, 8)
    assert line.startswith("floor: grid 120x200x72 (1.7 M cells of 10.0 x 10.0 cm, 5.0 deg), filter memory ")
    huge = (40_000, 40_000, 72)  # 115 G cells: no machine here holds its filter
    assert available_memory_bytes() is not None
    with pytest.raises(RunError, match=r"--grid 40000x40000x72: the run would need [\d,]+ MB, more than the "
                                       r"[\d,]+ MB this machine has available; choose a coarser grid"):
        plan(RunConfig(robot=f"sim:{path}", grid=huge))


def test_a_run_counts_the_belief_copy_and_the_video_beside_the_filter(tmp_path):
    from beliefbot.behaviors.runs import RUN_PROCESS_BYTES, RunConfig, RunError, plan, run_bytes
    from beliefbot.localization.grid import available_memory_bytes, filter_bytes
    shape = (100, 200, 72)
    cells = 100 * 200 * 72
    # a float64 copy of the belief per update; with video also the likelihood
    assert run_bytes(shape, 8, False) == filter_bytes(shape, 8) + 8 * cells + RUN_PROCESS_BYTES
    assert run_bytes(shape, 8, True) == filter_bytes(shape, 8) + 16 * cells + RUN_PROCESS_BYTES
    # a grid whose filter (24 bytes a cell) fits in what is available but whose run with video
    # (40 bytes a cell) does not is refused before anything is built
    have = available_memory_bytes()
    side = int(math.sqrt(have / 32 / 72))
    big = (side, side, 72)
    assert filter_bytes(big, 8) < have < run_bytes(big, 8, True)
    with pytest.raises(RunError, match="the run would need"):
        plan(RunConfig(robot="sim:tutorial", grid=big))
