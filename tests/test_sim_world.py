import math

import numpy as np
from beliefbot.sim.bullet import p
import pytest
from numpy.testing import assert_allclose
from raycast_reference import cast

from beliefbot.maps import Map, Pose, load_map, map_from_raster
from beliefbot.sim.world import QUADS_PER_MESH, WORLD, build_world


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def ray_distances(client, origins, headings, length=10.0, z=0.25):
    start = np.c_[origins, np.full(len(origins), z)]
    end = start + np.c_[np.cos(headings), np.sin(headings), np.zeros(len(headings))] * length
    hits = p.rayTestBatch(start.tolist(), end.tolist(), collisionFilterMask=WORLD,
                          physicsClientId=client)
    return np.array([h[2] * length if h[0] >= 0 else np.inf for h in hits])


def free_points(world, n, rng):
    pts = rng.uniform(world.bounds[:2], world.bounds[2:], (6 * n, 2))
    pts = pts[(world.clearance(pts) > 0.01) & ~world.inside_boxes(pts)]
    assert len(pts) >= n
    return pts[:n]


def assert_rays_meet_walls(client, world, rng, n=300):
    origins = free_points(world, n, rng)
    headings = rng.uniform(-np.pi, np.pi, len(origins))
    want = cast(world.walls, origins, headings, 10.0)
    assert_allclose(ray_distances(client, origins, headings), want, atol=1e-9, rtol=0)


def test_tutorial_rays_meet_the_walls_exactly(client, rng):
    world = load_map("tutorial")
    scene = build_world(world, client)
    assert len(scene.walls) == 1 and scene.surfaces == ("diffuse",)   # one mesh, bubble wrap
    assert_rays_meet_walls(client, world, rng)


def test_thin_and_diagonal_segments_are_zero_thick(client, rng):
    world = Map(name="thin", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(0.5, 0.5, 0.0),
                boxes=[[3.0, 0.0, 4.0, 1.0]],
                segments=[[1.0, 1.0, 2.5, 2.5], [2.0, 0.0, 2.0, 1.0], [3.5, 1.0, 3.5, 2.0]])
    build_world(world, client)
    assert_rays_meet_walls(client, world, rng)
    # from both sides of the diagonal, by hand: it lies on y = x, so a ray along +x from
    # (1.0, 1.5) meets it at x = 1.5 and a ray along -x from (2.0, 1.5) meets it there too
    got = ray_distances(client, np.array([[1.0, 1.5], [2.0, 1.5]]), np.array([0.0, math.pi]))
    assert_allclose(got, [0.5, 0.5], atol=1e-12)


def test_raster_map_rays_meet_its_cell_borders(client, rng):
    occupied = rng.random((120, 90)) < 0.05
    occupied[50:70, 30:45] = True
    world = map_from_raster("noise", occupied, (-3.0, 2.0), 0.05, Pose(0.0, 0.0, 0.0))
    build_world(world, client)
    assert_rays_meet_walls(client, world, rng, n=100)


def test_many_walls_are_split_over_meshes(client):
    n = QUADS_PER_MESH + 10
    x = np.linspace(0.1, 9.9, n)
    world = Map(name="comb", bounds=(0.0, 0.0, 10.0, 2.0), start=Pose(5.0, 1.5, 0.0),
                segments=np.stack([x, np.zeros(n), x, np.full(n, 0.5)], axis=1))
    scene = build_world(world, client)
    assert len(scene.bodies) == math.ceil(len(world.walls) / QUADS_PER_MESH) + 1 == 3
    # the last comb tooth, which lands in the second mesh, is there
    got = ray_distances(client, np.array([[9.95, 0.25]]), np.array([math.pi]))
    assert_allclose(got, [9.95 - x[-1]], atol=1e-12)


def test_walls_reach_the_given_height_and_the_floor_is_masked(client):
    world = load_map("empty")
    build_world(world, client, wall_height_m=0.3)
    assert np.isfinite(ray_distances(client, np.array([[1.0, 1.0]]), np.array([0.0]), z=0.29))[0]
    assert np.isinf(ray_distances(client, np.array([[1.0, 1.0]]), np.array([0.0]), z=0.31))[0]
    down = p.rayTestBatch([[1.0, 1.0, 0.25]], [[1.0, 1.0, -1.0]], physicsClientId=client)[0]
    assert down[0] >= 0 and down[2] == pytest.approx(0.25 / 1.25)
    masked = p.rayTestBatch([[1.0, 1.0, 0.25]], [[1.0, 1.0, -1.0]], collisionFilterMask=WORLD,
                            physicsClientId=client)[0]
    assert masked[0] == -1


def test_walls_of_each_surface_get_their_own_bodies(client, rng):
    world = Map(name="mixed", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(0.5, 0.5, 0.0),
                boxes=[[3.0, 0.0, 4.0, 1.0]], segments=[[1.0, 1.0, 2.5, 2.5]],
                box_surfaces=("diffuse",))
    scene = build_world(world, client)
    assert sorted(scene.surfaces) == ["diffuse", "smooth"]
    assert_rays_meet_walls(client, world, rng)
    # a ray into the box meets a diffuse body, one along the floor to the outline a smooth one
    start = [[2.0, 0.5, 0.25], [0.5, 2.0, 0.25]]
    end = [[5.0, 0.5, 0.25], [-1.0, 2.0, 0.25]]
    hits = p.rayTestBatch(start, end, collisionFilterMask=WORLD, physicsClientId=client)
    surface = dict(zip(scene.walls, scene.surfaces))
    assert [surface[h[0]] for h in hits] == ["diffuse", "smooth"]
