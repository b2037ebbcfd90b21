import logging
import math
import os
import stat

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import LocalizationError, PoseGrid, expected_ranges
from beliefbot.localization import range_cache, ranges
from beliefbot.localization.range_cache import bins_cache_path, load_cached_ranges, ranges_cache_path
from beliefbot.localization.ranges import (STRIP_WALLS, WallBuckets, WallStrips, build_expected_ranges,
                                           expected_ranges_reference, sonar_offsets)
from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry, load_map, map_from_raster, robot_type


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("BELIEFBOT_CACHE", str(folder))
    return folder


@pytest.fixture(scope="module")
def tutorial():
    return load_map("tutorial")


def _random_map(rng, n_boxes=4, n_segments=3) -> Map:
    x0, y0 = rng.uniform(-3, 3, 2)
    w, h = rng.uniform(2, 7, 2)
    corners = rng.uniform([x0, y0], [x0 + w, y0 + h], (n_boxes, 2))
    sizes = rng.uniform(0.05, 1.0, (n_boxes, 2))
    boxes = np.concatenate([corners, np.minimum(corners + sizes, [x0 + w, y0 + h])], axis=1)
    segments = rng.uniform([x0, y0, x0, y0], [x0 + w, y0 + h, x0 + w, y0 + h], (n_segments, 4))
    return Map(name="random", bounds=(x0, y0, x0 + w, y0 + h), start=Pose(x0 + w / 2, y0 + h / 2),
               boxes=boxes, segments=segments)


def _random_geometry(rng) -> RobotGeometry:
    n = int(rng.integers(1, 9))
    mounts = rng.uniform([-0.2, -0.2, -math.pi], [0.2, 0.2, math.pi], (n, 3))
    sonars = tuple(Pose(*m) for m in mounts)
    lo, hi = float(rng.uniform(0.0, 0.3)), float(rng.uniform(1.0, 6.0))
    return RobotGeometry("random", sonars, radius=0.2, min_range=lo, max_range=hi)


def _raster_map(rng, shape=(60, 50), resolution=0.1, n_blobs=25) -> Map:
    occ = np.zeros(shape, dtype=bool)
    for _ in range(n_blobs):
        i, j = rng.integers(0, shape[0] - 3), rng.integers(0, shape[1] - 3)
        occ[i:i + rng.integers(1, 4), j:j + rng.integers(1, 4)] = True
    return map_from_raster("raster", occ, (-1.3, 0.7), resolution, Pose(0.0, 1.0))


# -- the table against hand-placed poses -----------------------------------------------------


def _sonar_origin(grid, ix, iy, it, k):
    """The sonar's world pose by Pose composition, independent of sonar_offsets."""
    return grid.indices_to_pose(ix, iy, it) @ PIONEER_3DX.sonars[k]


def test_facing_east_in_the_tutorial_world_by_hand(tutorial):
    grid = PoseGrid(tutorial, 10, 10, 4)  # cells 0.5 m, headings -pi, -pi/2, 0, pi/2
    ix, iy, it = grid.pose_to_indices(Pose(3.75, 3.25, 0.0))
    assert (grid.xs[ix], grid.ys[iy], grid.thetas[it]) == (3.75, 3.25, 0.0)
    assert grid.free[ix, iy]
    got = expected_ranges(tutorial, grid, cache=False)[ix, iy, it]
    # sonars 3 and 4 (166, +-27 mm, +-10 deg) see the east wall x = 5 m
    assert_allclose(got[3], (5.0 - 3.916) / math.cos(math.radians(10)), atol=1e-6)
    assert_allclose(got[4], (5.0 - 3.916) / math.cos(math.radians(10)), atol=1e-6)
    # sonar 1 (114, 119 mm, 50 deg) also reaches the east wall, below the north-east corner
    assert_allclose(got[1], (5.0 - 3.864) / math.cos(math.radians(50)), atol=1e-6)
    # sonar 0 (69, 136 mm) faces north to y = 5; sonar 7 (69, -136 mm) south to the thin wall's top
    assert_allclose(got[0], 5.0 - 3.386, atol=1e-6)
    assert_allclose(got[7], 3.114 - 2.6, atol=1e-6)
    # sonar 2 (148, 78 mm, 30 deg): the east wall, at a height below 5 m
    assert_allclose(got[2], (5.0 - 3.898) / math.cos(math.radians(30)), atol=1e-6)


def test_facing_north_and_west_by_hand(tutorial):
    grid = PoseGrid(tutorial, 10, 10, 4)
    ix, iy, north = grid.pose_to_indices(Pose(1.75, 2.25, math.pi / 2))
    _, _, west = grid.pose_to_indices(Pose(1.75, 2.25, math.pi))
    table = expected_ranges(tutorial, grid, cache=False)
    # facing north, sonar 0 (69 mm ahead, 136 mm left) points west, from x = 1.75 - 0.136 to 0
    assert_allclose(table[ix, iy, north, 0], 1.75 - 0.136, atol=1e-6)
    # sonars 3/4 point 10 degrees either side of north from y = 2.25 + 0.166, and pass east of
    # the corner box (x <= 1) to the north wall
    assert_allclose(table[ix, iy, north, 3:5], (5.0 - 2.416) / math.cos(math.radians(10)),
                    atol=1e-6)
    # facing west (theta = -pi), sonar 7 points north and sonar 0 south
    assert_allclose(table[ix, iy, west, 7], 5.0 - (2.25 + 0.136), atol=1e-6)
    assert_allclose(table[ix, iy, west, 0], 2.25 - 0.136, atol=1e-6)


def test_offsets_agree_with_pose_composition(tutorial):
    grid = PoseGrid(tutorial, 7, 6, 9)
    offsets, directions = sonar_offsets(grid, PIONEER_3DX)
    for ix, iy, it, k in [(0, 0, 0, 0), (3, 2, 4, 5), (6, 5, 8, 7), (2, 4, 1, 3)]:
        sonar = _sonar_origin(grid, ix, iy, it, k)
        assert_allclose([grid.xs[ix] + offsets[it, k, 0], grid.ys[iy] + offsets[it, k, 1]],
                        [sonar.x, sonar.y], atol=1e-12)
        assert_allclose(directions[it, k], [math.cos(sonar.theta), math.sin(sonar.theta)],
                        atol=1e-12)


def test_nothing_in_range_reads_max_and_a_wall_too_close_reads_min():
    room = Map(name="hall", bounds=(0.0, 0.0, 40.0, 40.0), start=Pose(20.0, 20.0))
    grid = PoseGrid(room, 2, 2, 8)  # centres at 10 and 30 m: every wall is 9.8 m or more away
    assert np.all(expected_ranges(room, grid, cache=False) == np.float32(5.0))
    hugging = Map(name="closet", bounds=(0.0, 0.0, 1.0, 0.3), start=Pose(0.5, 0.15))
    grid = PoseGrid(hugging, 1, 1, 4)  # centre (0.5, 0.15); facing east, sonar 0: 14 mm to y = 0.3
    _, _, east = grid.pose_to_indices(Pose(0.5, 0.15, 0.0))
    got = expected_ranges(hugging, grid, cache=False)[0, 0, east, 0]
    assert got == np.float32(PIONEER_3DX.min_range)


def test_table_is_float32_read_only_and_within_limits(tutorial):
    table = expected_ranges(tutorial, PoseGrid(tutorial, 8, 9, 10), cache=False)
    assert table.shape == (8, 9, 10, 8) and table.dtype == np.float32
    assert not table.flags.writeable
    assert table.min() >= np.float32(PIONEER_3DX.min_range)
    assert table.max() <= np.float32(PIONEER_3DX.max_range)


# -- the fast kernels against the numpy reference --------------------------------------------


@pytest.mark.parametrize("method", ["direct", "strips"])
def test_kernels_match_reference_on_random_maps(method):
    rng = np.random.default_rng(7)
    for _ in range(6):
        world = _random_map(rng)
        grid = PoseGrid(world, *(int(v) for v in rng.integers(1, 13, 3)))
        geometry = _random_geometry(rng)
        want = expected_ranges_reference(world, grid, geometry)
        got = build_expected_ranges(world, grid, geometry, method=method, progress=False)
        assert_allclose(got, want, atol=1e-5, rtol=0)


@pytest.mark.parametrize("method", ["direct", "strips", "auto"])
def test_kernels_match_reference_on_a_raster_map(method):
    world = _raster_map(np.random.default_rng(3))
    assert len(world.walls) > 50
    grid = PoseGrid(world, 23, 19, 12)
    want = expected_ranges_reference(world, grid, PIONEER_3DX)
    got = build_expected_ranges(world, grid, PIONEER_3DX, method=method, progress=False)
    assert_allclose(got, want, atol=1e-5, rtol=0)


def test_strips_match_reference_on_a_map_with_thousands_of_walls():
    rng = np.random.default_rng(11)
    world = _raster_map(rng, shape=(200, 160), resolution=0.05, n_blobs=500)
    assert len(world.walls) > 1500 > STRIP_WALLS
    grid = PoseGrid(world, 15, 12, 8)
    want = expected_ranges_reference(world, grid, PIONEER_3DX)
    got = build_expected_ranges(world, grid, method="auto", progress=False)
    assert_allclose(got, want, atol=1e-5, rtol=0)


def _many_wall_map(rng, n_short=1500) -> Map:
    """Random short walls (a third of them axis-aligned, a sixth starting on a 10 cm lattice),
    a few long ones spanning many strips, and walls reaching outside the bounds."""
    w, h = rng.uniform(3, 6, 2)
    a = rng.uniform([0, 0], [w, h], (n_short, 2))
    a[: n_short // 6] = np.round(a[: n_short // 6] * 10) / 10
    angle = rng.uniform(-np.pi, np.pi, n_short)
    angle[: n_short // 3] = rng.integers(0, 4, n_short // 3) * np.pi / 2  # axis-aligned
    length = rng.uniform(0.005, 0.3, n_short)
    short = np.concatenate([a, a + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)], 1)
    long = np.concatenate([rng.uniform([-1, -1], [w + 1, h + 1], (12, 2)),
                           rng.uniform([-1, -1], [w + 1, h + 1], (12, 2))], 1)
    return Map(name="many", bounds=(0.0, 0.0, w, h), start=Pose(w / 2, h / 2),
               segments=np.concatenate([short, long]))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_strips_equal_the_reference_on_random_many_wall_maps(seed):
    rng = np.random.default_rng(seed)
    world = _many_wall_map(rng)
    # the Pioneer's sonars on 12 headings cast along the axes; random mountings elsewhere
    geometry = PIONEER_3DX if seed == 0 else _random_geometry(rng)
    grid = PoseGrid(world, *(int(v) for v in rng.integers(20, 35, 2)), 12, geometry=geometry)
    want = expected_ranges_reference(world, grid, geometry)
    got = build_expected_ranges(world, grid, geometry, method="strips", progress=False)
    # the same formula in float64, then float32: equal, or one float32 rounding step apart
    assert np.all(np.abs(got - want) <= np.spacing(want))
    assert np.mean(got == want) > 0.9999
    assert np.any(want == np.float32(geometry.min_range)) and np.any(want < np.float32(geometry.max_range))


def test_strips_equal_the_reference_on_rays_grazing_wall_ends():
    """A wall whose end point lies on one of the table's rays, or beside it by 1e-12 to 1e-6 m
    (inside or outside the segment slack), alone in a room so that no other wall hides it; rays
    along y (|dx| < 1e-15) and others: the sweep's choice of which rows may hit a wall must keep
    every one the exact test hits."""
    rng = np.random.default_rng(8)
    room = dict(name="grazing", bounds=(0.0, 0.0, 3.0, 2.0), start=Pose(1.5, 1.0))
    shape = (7, 5, 8)
    grid = PoseGrid(Map(**room), *shape)
    offsets, directions = sonar_offsets(grid, PIONEER_3DX)
    rays = np.argwhere(np.ones((*shape, PIONEER_3DX.n_sonars), dtype=bool))
    steep = np.abs(directions[rays[:, 2], rays[:, 3], 0]) < 1e-9
    rays = np.concatenate([rng.permutation(rays[steep])[:40], rng.permutation(rays[~steep])[:60]])
    ix, iy, it, k = rays.T
    d = directions[it, k]
    on_ray = (np.stack([grid.xs[ix], grid.ys[iy]], axis=1) + offsets[it, k]
              + rng.uniform(0.2, 4.0, (len(rays), 1)) * d)
    beside = np.array([0.0, 1e-12, -1e-12, 1e-10, -1e-10, 1e-6, -1e-6])
    ends = on_ray[:, None, :] + beside[None, :, None] * np.stack([-d[:, 1], d[:, 0]], axis=1)[:, None, :]
    ends = ends.reshape(-1, 2)
    angle = rng.uniform(-np.pi, np.pi, len(ends))
    angle[::2] = rng.integers(0, 4, len(angle[::2])) * np.pi / 2  # half of them axis-aligned
    far = ends + rng.uniform(0.01, 0.2, (len(ends), 1)) * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    hits = 0
    for wall in np.concatenate([ends, far], axis=1):
        world = Map(**room, segments=wall[None, :])
        grid = PoseGrid(world, *shape)
        want = expected_ranges_reference(world, grid, PIONEER_3DX)
        got = build_expected_ranges(world, grid, PIONEER_3DX, method="strips", progress=False)
        assert np.all(np.abs(got - want) <= np.spacing(want))
        assert np.all((got < PIONEER_3DX.max_range) == (want < PIONEER_3DX.max_range))
        hits += np.count_nonzero(want < PIONEER_3DX.max_range)
    assert hits > 0


def test_strips_read_every_wall_a_column_can_hit_once():
    rng = np.random.default_rng(4)
    walls = np.concatenate([rng.uniform(0, 10, (400, 4)), [[-2.0, 1.0, 12.0, 1.5], [3.0, 0.0, 3.0, 9.0]]])
    strips = WallStrips.build(walls, (0.0, 0.0, 10.0, 10.0), 2.0)
    ax, ex = strips.walls[0], strips.walls[2]
    edges = strips.x0 + strips.width * np.arange(strips.n + 1)
    lo_x, hi_x = walls[:, 0::2].min(axis=1), walls[:, 0::2].max(axis=1)
    reach = math.ceil(2.0 / strips.width) + 2
    for s0 in range(strips.n):
        for s1 in range(s0, min(strips.n, s0 + reach)):
            own = strips.walls[:, strips.starts[s0]:strips.starts[s1 + 1]]
            extra = strips.extra[:, strips.extra_starts[s0]:strips.extra_starts[s0 + 1]]
            assert max(own.shape[1], extra.shape[1]) <= strips.widest  # the kernel's scratch
            read = np.concatenate([own, extra], axis=1)
            keys = sorted(map(tuple, read[[0, 1, 2, 3]].T.round(12).tolist()))
            assert len(keys) == len(set(keys))  # once each
            # every wall whose x-range meets the strips' span (the edge strips stand in for
            # everything beyond them) is read
            left = -np.inf if s0 == 0 else edges[s0]
            right = np.inf if s1 == strips.n - 1 else edges[s1 + 1]
            meets = (hi_x >= left) & (lo_x <= right)
            want = sorted(map(tuple, np.concatenate([walls[meets, :2], walls[meets, 2:] - walls[meets, :2]], 1)
                              .round(12).tolist()))
            assert set(want) <= set(keys)
    assert len(ax) == len(walls) and np.all(np.isfinite(ex))


def test_kernels_match_reference_on_the_tutorial_and_an_aria_map(tutorial):
    from pathlib import Path

    from beliefbot.maps import load_aria_map

    triangle = load_aria_map(Path(__file__).parent / "data" / "triangle.map")
    for world, shape in ((tutorial, (20, 20, 36)), (triangle, (12, 12, 8))):
        grid = PoseGrid(world, *shape)
        want = expected_ranges_reference(world, grid, PIONEER_3DX)
        for method in ("direct", "strips"):
            got = build_expected_ranges(world, grid, PIONEER_3DX, method=method, progress=False)
            assert_allclose(got, want, atol=1e-5, rtol=0)


def test_wall_buckets_list_every_wall_crossing_a_bucket():
    rng = np.random.default_rng(5)
    walls = rng.uniform(0, 10, (300, 4))
    walls[:20, 2] = walls[:20, 0]  # vertical
    walls[20:40, 3] = walls[20:40, 1]  # horizontal
    buckets = WallBuckets.build(walls, (0.0, 0.0, 10.0, 10.0), 5.0)
    gnx, gny = buckets.shape
    # brute force: sample points along each wall and find the buckets they fall in
    s = np.linspace(0, 1, 2001)
    for w, (ax, ay, bx, by) in enumerate(walls):
        x, y = ax + s * (bx - ax), ay + s * (by - ay)
        i = np.clip((x - buckets.origin[0]) // buckets.cell, 0, gnx - 1).astype(int)
        j = np.clip((y - buckets.origin[1]) // buckets.cell, 0, gny - 1).astype(int)
        for b in set((i * gny + j).tolist()):
            assert w in buckets.ids[buckets.starts[b]:buckets.starts[b + 1]]
    assert buckets.starts[-1] == len(buckets.ids)


# -- the cache -------------------------------------------------------------------------------


def test_second_call_loads_the_cache(cache, tutorial, monkeypatch):
    grid = PoseGrid(tutorial, 6, 5, 4)
    first = expected_ranges(tutorial, grid)
    path = ranges_cache_path(tutorial, grid)
    assert path.is_file() and path.parent.parent == cache
    assert not list(path.parent.glob(".*.part"))

    def no_build(*args, **kwargs):
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(ranges, "build_expected_ranges", no_build)
    second = expected_ranges(tutorial, grid)
    assert_allclose(second, first, rtol=0, atol=0)
    assert_allclose(second, expected_ranges_reference(tutorial, grid), atol=1e-5, rtol=0)
    assert not second.flags.writeable


def test_limits_that_float32_rounds_still_load(cache, tutorial):
    # float32(0.7) < 0.7 and float32(4.3) > 4.3 in float64: a stored table must still fit
    awkward = RobotGeometry("awkward", PIONEER_3DX.sonars, 0.25, 0.7, 4.3)
    grid = PoseGrid(tutorial, 6, 5, 4)
    table = expected_ranges(tutorial, grid, awkward)
    assert table.min() == np.float32(0.7) and table.max() == np.float32(4.3)
    assert_allclose(load_cached_ranges(tutorial, grid, awkward), table, rtol=0, atol=0)


def test_cache_key_changes_with_map_grid_geometry_and_limits(cache, tutorial):
    grid = PoseGrid(tutorial, 6, 5, 4)
    base = ranges_cache_path(tutorial, grid)
    assert ranges_cache_path(tutorial, PoseGrid(tutorial, 6, 5, 4)) == base
    moved = Map(name="tutorial", bounds=tutorial.bounds, start=tutorial.start,
                boxes=np.add(tutorial.boxes, [0.01, 0, 0.01, 0]))
    sonars = PIONEER_3DX.sonars
    variants = [
        ranges_cache_path(moved, PoseGrid(moved, 6, 5, 4)),
        ranges_cache_path(tutorial, PoseGrid(tutorial, 5, 6, 4)),
        ranges_cache_path(tutorial, grid, RobotGeometry("p", sonars[:7], 0.25, 0.1, 5.0)),
        ranges_cache_path(tutorial, grid, RobotGeometry("p", sonars, 0.25, 0.1, 4.0)),
        ranges_cache_path(tutorial, grid, RobotGeometry("p", sonars, 0.25, 0.2, 5.0)),
    ]
    assert len({base, *variants}) == 6
    # the radius only decides the free mask, not the table
    assert ranges_cache_path(tutorial, grid, RobotGeometry("p", sonars, 0.3, 0.1, 5.0)) == base


@pytest.mark.parametrize("spoil", ["garbage", "truncated", "shape", "values", "pickle"])
def test_a_corrupt_or_mismatched_cache_file_is_rebuilt(cache, tutorial, spoil, caplog):
    grid = PoseGrid(tutorial, 6, 5, 4)
    want = expected_ranges(tutorial, grid)
    path = ranges_cache_path(tutorial, grid)
    if spoil == "garbage":
        path.write_bytes(b"not a numpy file")
    elif spoil == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif spoil == "shape":
        np.save(path, np.ones((6, 5, 4, 7), dtype=np.float32))
    elif spoil == "values":
        np.save(path, np.full((6, 5, 4, 8), np.nan, dtype=np.float32))
    else:
        np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    assert load_cached_ranges(tutorial, grid) is None
    with caplog.at_level(logging.WARNING, logger="beliefbot.localization.ranges"):
        got = expected_ranges(tutorial, grid)
    assert "rebuilding" in caplog.text
    assert_allclose(got, want, rtol=0, atol=0)
    assert_allclose(load_cached_ranges(tutorial, grid), want, rtol=0, atol=0)


def test_an_unwritable_cache_is_logged_and_the_table_returned(tmp_path, monkeypatch, tutorial,
                                                              caplog):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("BELIEFBOT_CACHE", str(blocker))
    grid = PoseGrid(tutorial, 4)
    with caplog.at_level(logging.WARNING, logger="beliefbot.localization.ranges"):
        table = expected_ranges(tutorial, grid)
    assert "cannot write the cache" in caplog.text
    assert_allclose(table, expected_ranges_reference(tutorial, grid), atol=1e-5, rtol=0)


def test_cache_dir_defaults_to_home(monkeypatch, tmp_path):
    monkeypatch.delenv("BELIEFBOT_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert range_cache.cache_dir() == tmp_path / ".cache" / "beliefbot"


# -- inputs and progress ---------------------------------------------------------------------


def test_bad_inputs_are_refused(tutorial):
    other = load_map("shannon")
    with pytest.raises(LocalizationError, match="made for map 'shannon', not for 'tutorial'"):
        expected_ranges(tutorial, PoseGrid(other, 3), cache=False)
    with pytest.raises(LocalizationError, match="range limits"):
        backwards = RobotGeometry("bad", PIONEER_3DX.sonars, 0.25, 5.0, 1.0)
        expected_ranges(tutorial, PoseGrid(tutorial, 3), backwards, cache=False)
    with pytest.raises(LocalizationError, match="method 'fast'"):
        build_expected_ranges(tutorial, PoseGrid(tutorial, 3), method="fast")


@pytest.mark.parametrize("method", ["direct", "strips"])
def test_progress_bar_only_when_asked_and_same_table_in_chunks(tutorial, capsys, method):
    grid = PoseGrid(tutorial, 5, 4, 30)
    quiet = build_expected_ranges(tutorial, grid, method=method, progress=False)
    assert capsys.readouterr().err == ""
    shown = build_expected_ranges(tutorial, grid, method=method, progress=True)  # theta chunks
    assert "expected ranges tutorial 5x4x30" in capsys.readouterr().err
    assert_allclose(shown, quiet, rtol=0, atol=0)
    assert_allclose(shown, expected_ranges_reference(tutorial, grid), atol=1e-5, rtol=0)


def test_ranges_at_poses_agree_with_the_table_at_cell_centres():
    from beliefbot.localization.ranges import ranges_at_poses

    world = load_map("tutorial")
    grid = PoseGrid(world, 7, 6, 5)
    table = build_expected_ranges(world, grid)
    ix, iy, it = np.meshgrid(np.arange(7), np.arange(6), np.arange(5), indexing="ij")
    poses = np.stack([grid.xs[ix.ravel()], grid.ys[iy.ravel()], grid.thetas[it.ravel()]], axis=1)
    np.testing.assert_allclose(ranges_at_poses(world, poses), table.reshape(-1, 8), atol=2e-6)


def test_ranges_at_a_hand_placed_pose():
    from beliefbot.localization.ranges import ranges_at_poses

    # tutorial, at (1.5, 1.0) facing north: sonar 0 looks west (x = 1.5 - 0.136 to the wall at 0),
    # sonar 7 looks east to the thin wall's face at x = 2.5
    r = ranges_at_poses(load_map("tutorial"), np.array([[1.5, 1.0, math.pi / 2]]))[0]
    assert r[0] == pytest.approx(1.5 - 0.136)
    assert r[7] == pytest.approx(2.5 - 1.5 - 0.136)


# -- range bins, built and read a few rows at a time -----------------------------------------


def test_range_bins_are_the_quantised_table_built_or_read_back(cache, tutorial, monkeypatch):
    from beliefbot.localization.ranges import RangeBins, expected_range_bins
    from beliefbot.localization.sensor import quantize_ranges
    # pieces of one heading bin (and one x row) at a time
    monkeypatch.setattr(ranges, "_PIECE_ENTRIES", 1)
    for geometry in (PIONEER_3DX, robot_type("p3dx").geometry):
        grid = PoseGrid(tutorial, 9, 7, 6, geometry=geometry)
        want = quantize_ranges(expected_ranges_reference(tutorial, grid, geometry), geometry.max_range)
        built = expected_range_bins(tutorial, grid, geometry)
        assert isinstance(built, RangeBins) and built.max_range == geometry.max_range
        assert built.bins.dtype == np.uint8 and built.bins.shape == (6, 9, 7, geometry.n_sonars)
        # float32 rounding may move a range across a bin edge by one bin, no more
        got = built.bins.transpose(1, 2, 0, 3).astype(int)
        assert np.abs(got - want).max() <= 1 and np.mean(got == want) > 0.99
        # exactly the float32 table, quantised
        table = build_expected_ranges(tutorial, grid, geometry)
        np.testing.assert_array_equal(built.bins, quantize_ranges(table, geometry.max_range).transpose(2, 0, 1, 3))
        # the cache file it wrote holds the bins, whole; the float32 table is not written
        np.testing.assert_array_equal(np.load(bins_cache_path(tutorial, grid, geometry)), built.bins)
        assert not ranges_cache_path(tutorial, grid, geometry).exists()
        with monkeypatch.context() as m:
            m.setattr(ranges._Sweep, "prepare", no_build)
            np.testing.assert_array_equal(expected_range_bins(tutorial, grid, geometry).bins, built.bins)


def no_build(*args, **kwargs):
    raise AssertionError("rebuilt although cached")


def test_range_bins_are_made_from_a_cached_float32_table_and_then_kept(cache, tutorial, monkeypatch):
    from beliefbot.localization.ranges import expected_range_bins
    from beliefbot.localization.sensor import quantize_ranges
    monkeypatch.setattr(ranges, "_PIECE_ENTRIES", 1)  # read one x row at a time
    grid = PoseGrid(tutorial, 9, 7, 6)
    table = expected_ranges(tutorial, grid)  # a tool's call: the float32 table, cached
    with monkeypatch.context() as m:
        m.setattr(ranges._Sweep, "prepare", no_build)
        bins = expected_range_bins(tutorial, grid).bins
    np.testing.assert_array_equal(bins, quantize_ranges(table, PIONEER_3DX.max_range).transpose(2, 0, 1, 3))
    np.testing.assert_array_equal(np.load(bins_cache_path(tutorial, grid)), bins)


def test_a_cache_the_disk_has_no_room_for_is_logged_and_skipped(cache, tutorial, monkeypatch, caplog):
    from collections import namedtuple

    from beliefbot.localization.ranges import expected_range_bins
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(range_cache.shutil, "disk_usage", lambda path: usage(10 ** 9, 10 ** 9 - 10 ** 6, 10 ** 6))
    grid = PoseGrid(tutorial, 9, 7, 6)
    with caplog.at_level(logging.WARNING):
        bins = expected_range_bins(tutorial, grid).bins
    assert "not caching" in caplog.text and "MB free" in caplog.text
    assert not bins_cache_path(tutorial, grid).exists() and not list(cache.rglob("*.part"))
    assert bins.shape == (6, 9, 7, PIONEER_3DX.n_sonars)


def test_range_bins_rebuild_a_cache_file_that_is_cut_short(cache, tutorial, caplog):
    from beliefbot.localization.ranges import expected_range_bins
    grid = PoseGrid(tutorial, 9, 7, 6)
    first = expected_range_bins(tutorial, grid).bins
    path = bins_cache_path(tutorial, grid)
    path.write_bytes(path.read_bytes()[:-100])
    with caplog.at_level(logging.WARNING):
        again = expected_range_bins(tutorial, grid).bins
    assert "rebuilding unreadable cache" in caplog.text
    np.testing.assert_array_equal(again, first)
    np.testing.assert_array_equal(np.load(path), first)  # written whole again


def test_range_bins_of_a_many_wall_map_are_the_quantised_table(cache, monkeypatch):
    from beliefbot.localization.ranges import expected_range_bins
    from beliefbot.localization.sensor import quantize_ranges
    world = _many_wall_map(np.random.default_rng(6))
    assert len(world.walls) > STRIP_WALLS
    grid = PoseGrid(world, 17, 23, 12)
    monkeypatch.setattr(ranges, "_PIECE_ENTRIES", 1)  # one heading bin a piece
    bins = expected_range_bins(world, grid).bins
    table = build_expected_ranges(world, grid, progress=False)
    np.testing.assert_array_equal(bins, quantize_ranges(table, PIONEER_3DX.max_range).transpose(2, 0, 1, 3))
    np.testing.assert_array_equal(np.load(bins_cache_path(world, grid)), bins)
    assert np.all(np.abs(table - expected_ranges_reference(world, grid)) <= np.spacing(table))


def test_cache_files_get_a_plain_files_permissions(cache, tutorial):
    from beliefbot.localization.ranges import expected_range_bins
    grid = PoseGrid(tutorial, 5, 4, 3)
    old = os.umask(0o022)
    try:
        expected_range_bins(tutorial, grid)
        expected_ranges(tutorial, grid)
    finally:
        os.umask(old)
    for path in (bins_cache_path(tutorial, grid), ranges_cache_path(tutorial, grid)):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path  # 0666 less the umask, not mkstemp's 0600
