import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.maps import Map, MapError, Pose, load_map
from beliefbot.maps.map import _supercover


def room(**kw):
    return Map(name="room", bounds=(0.0, 0.0, 2.0, 1.0), start=Pose(0.5, 0.5, 0), **kw)


def test_walls_include_bounds_boxes_and_segments():
    m = room(boxes=[[1.0, 0.0, 1.5, 0.5]], segments=[[0.2, 0.8, 0.6, 0.8]])
    assert len(m.walls) == 4 + 4 + 1
    assert m.width == 2.0 and m.height == 1.0


def test_clearance_by_hand():
    m = room(boxes=[[1.0, 0.0, 1.5, 0.5]])
    pts = np.array([[0.5, 0.5],   # 0.5 from west, south, north walls; 0.5 from box
                    [0.3, 0.5],   # 0.3 from the west wall
                    [1.2, 0.2],   # inside the box
                    [2.5, 0.5],   # outside
                    [1.6, 0.6]])  # corner of the box at (1.5, 0.5): sqrt(0.02)
    assert_allclose(m.clearance(pts), [0.5, 0.3, 0.0, 0.0, np.sqrt(0.02)], atol=1e-12)


def test_occupancy_of_boxes_by_hand():
    # 2 x 1 m at 0.25 m: 8 x 4 cells. Box x in [1.0, 1.5], y in [0, 0.5] covers cells
    # ix 4..5, iy 0..1; its borders at 1.0 and 1.5 do not reach the neighbours' interiors.
    occ = room(boxes=[[1.0, 0.0, 1.5, 0.5]]).occupancy(0.25).occupied
    assert occ.shape == (8, 4)
    expected = np.zeros((8, 4), bool)
    expected[4:6, 0:2] = True
    np.testing.assert_array_equal(occ, expected)


def test_occupancy_of_a_thin_segment_by_hand():
    # diagonal from (0.1, 0.1) to (0.6, 0.35) at 0.25 m: passes cells (0,0), (1,0), (1,1), (2,1)
    occ = room(segments=[[0.1, 0.1, 0.6, 0.35]]).occupancy(0.25).occupied
    assert sorted(zip(*np.nonzero(occ))) == [(0, 0), (1, 0), (1, 1), (2, 1)]


def test_supercover_through_corners_uses_half_open_cells():
    ix, iy = _supercover(np.array([0.0, 0.0, 2.0, 2.0]))
    assert sorted(zip(ix.tolist(), iy.tolist())) == [(0, 0), (1, 1), (2, 2)]
    ix, iy = _supercover(np.array([0.5, 2.5, 0.5, 0.2]))  # vertical
    assert sorted(zip(ix.tolist(), iy.tolist())) == [(0, 0), (0, 1), (0, 2)]
    ix, iy = _supercover(np.array([2.0, 1.0, 0.0, 3.0]))  # falling through a corner
    assert sorted(zip(ix.tolist(), iy.tolist())) == [(0, 2), (0, 3), (1, 1), (1, 2), (2, 1)]


def test_configuration_space_by_hand():
    # 2 x 1 m at 0.1 m, radius 0.25: a centre at x = 0.05 + 0.1 i is blocked by the west wall
    # while 0.05 + 0.1 i <= 0.25, i.e. i <= 2; likewise from the other walls.
    cs = room().configuration_space(0.1, 0.25).occupied
    assert cs.shape == (20, 10)
    free_x = np.flatnonzero(~cs[:, 5])
    free_y = np.flatnonzero(~cs[10, :])
    assert free_x.tolist() == list(range(3, 17))
    assert free_y.tolist() == list(range(3, 7))


def test_configuration_space_grows_a_box_by_the_radius():
    m = room(boxes=[[1.0, 0.0, 1.5, 0.5]])
    cs = m.configuration_space(0.1, 0.25)
    xs, ys = cs.centres()
    # exact: blocked iff clearance <= radius
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    clearance = m.clearance(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape)
    np.testing.assert_array_equal(cs.occupied, clearance <= 0.25 + 1e-9)
    assert cs.occupied[8, 5] and cs.occupied[16, 2] and not cs.occupied[5, 5]


def test_bad_resolution_is_a_map_error():
    with pytest.raises(MapError, match="resolution"):
        room().occupancy(-0.1)


def test_content_hash_ignores_name_but_not_geometry():
    a, b = load_map("shannon"), load_map("empty")
    assert a.content_hash != b.content_hash
    renamed = Map(name="other", bounds=a.bounds, start=a.start, boxes=a.boxes, surface=a.surface)
    assert renamed.content_hash == a.content_hash


def test_surfaces_follow_the_walls_and_count_in_the_hash():
    boxes = [[1.0, 1.0, 2.0, 2.0], [3.0, 1.0, 3.5, 1.5]]
    segments = [[0.5, 3.0, 2.5, 3.0]]
    plain = Map(name="r", bounds=(0.0, 0.0, 4.0, 4.0), start=Pose(0.5, 0.5, 0.0), boxes=boxes,
                segments=segments)
    assert plain.surface == "smooth" and set(plain.wall_surfaces) == {"smooth"}
    mixed = Map(name="r", bounds=(0.0, 0.0, 4.0, 4.0), start=Pose(0.5, 0.5, 0.0), boxes=boxes,
                segments=segments, box_surfaces=("smooth", "diffuse"), segment_surfaces=("diffuse",))
    assert len(mixed.wall_surfaces) == len(mixed.walls) == 4 + 8 + 1
    # by hand: a wall is diffuse exactly when it lies on the second box's outline or the segment
    on_second_box = [(w[0] in (3.0, 3.5) and w[2] in (3.0, 3.5) and {w[1], w[3]} <= {1.0, 1.5})
                     for w in mixed.walls]
    on_segment = [tuple(w) == (0.5, 3.0, 2.5, 3.0) for w in mixed.walls]
    want = ["diffuse" if a or b else "smooth" for a, b in zip(on_second_box, on_segment)]
    assert list(mixed.wall_surfaces) == want and want.count("diffuse") == 5
    assert mixed.content_hash != plain.content_hash
    diffuse = Map(name="r", bounds=(0.0, 0.0, 4.0, 4.0), start=Pose(0.5, 0.5, 0.0), boxes=boxes,
                  segments=segments, surface="diffuse")
    assert set(diffuse.wall_surfaces) == {"diffuse"} and diffuse.content_hash != mixed.content_hash
    with pytest.raises(MapError, match=r"box surfaces\[1\]: unknown surface 'glas'; expected one of smooth, diffuse"):
        Map(name="r", bounds=(0.0, 0.0, 4.0, 4.0), start=Pose(0.5, 0.5, 0.0), boxes=boxes,
            box_surfaces=("smooth", "glas"))


def test_random_free_pose_keeps_its_distances(rng):
    m = load_map("tutorial")
    here = Pose(1.0, 1.0, 0.0)
    for _ in range(20):
        p = m.random_free_pose(rng, 0.35, away_from=here, min_distance_m=2.0)
        assert m.clearance(np.array([[p.x, p.y]]))[0] > 0.35
        assert p.distance_to(here) >= 2.0
    with pytest.raises(MapError, match="no free pose"):
        m.random_free_pose(rng, 3.0)


def test_blocked_on_many_walls_matches_the_clearance_everywhere(rng):
    # 150 random short walls (a scanned map's DATA lines): blocked iff clearance <= radius,
    # the brute-force distance to every wall, on a lattice that does not line up with them
    a = rng.uniform(0.0, [2.0, 1.0], (150, 2))
    b = a + rng.normal(0.0, 0.05, (150, 2))
    m = room(segments=np.hstack([a, b]))
    xs, ys = np.linspace(-0.1, 2.1, 91), np.linspace(0.013, 0.987, 47)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    clearance = m.clearance(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape)
    blocked = m.blocked(xs, ys, 0.04)
    np.testing.assert_array_equal(blocked, clearance <= 0.04 + 1e-9)
    assert 0.2 < blocked.mean() < 0.95


def test_blocked_on_many_boxes_matches_the_point_queries_everywhere(rng):
    # 400 small boxes (an occupancy map's occupied cells), some with edges on lattice points:
    # blocked iff outside the bounds, inside (or on) a box, or within the radius of a wall,
    # each asked of the point queries one point at a time
    lo = rng.uniform(0.0, [1.9, 0.9], (400, 2))
    lo[:50] = np.round(lo[:50] / 0.025) * 0.025
    boxes = np.hstack([lo, lo + rng.uniform(0.01, 0.1, (400, 2))])
    m = room(boxes=boxes)
    xs, ys = np.arange(81) * 0.025, np.arange(41) * 0.025
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    for radius in (0.0, 0.03):
        expected = ~m.inside_bounds(pts) | m.inside_boxes(pts) | (m.clearance(pts) <= radius + 1e-9)
        np.testing.assert_array_equal(m.blocked(xs, ys, radius), expected.reshape(gx.shape))
    assert 0.2 < m.blocked(xs, ys, 0.0).mean() < 0.95


def test_clearance_is_the_distance_to_the_nearest_wall_by_brute_force(rng):
    # the nearest of: each wall's ends, and its foot of the perpendicular where that lies on it
    a = rng.uniform(0.0, [2.0, 1.0], (300, 2))
    b = a + rng.normal(0.0, 0.2, (300, 2))
    m = room(segments=np.hstack([a, b]))
    pts = rng.uniform([0.01, 0.01], [1.99, 0.99], (400, 2))
    walls = m.walls
    best = np.full(len(pts), np.inf)
    for x0, y0, x1, y1 in walls:
        e = np.array([x1 - x0, y1 - y0])
        ends = np.minimum(np.hypot(pts[:, 0] - x0, pts[:, 1] - y0), np.hypot(pts[:, 0] - x1, pts[:, 1] - y1))
        s = ((pts - [x0, y0]) @ e) / (e @ e)
        perp = np.abs((pts[:, 0] - x0) * e[1] - (pts[:, 1] - y0) * e[0]) / np.hypot(*e)
        best = np.minimum(best, np.where((s >= 0) & (s <= 1), np.minimum(perp, ends), ends))
    inside = ~m.inside_boxes(pts)
    np.testing.assert_allclose(m.clearance(pts)[inside], best[inside], rtol=0, atol=1e-12)
