"""Maps as buildings draw them: an ARIA map's walls are its LINES and DATA, its forbidden lines
and areas keep the robot out without being walls, and a ROS map's unknown cells are no walls
to a sonar but no place for the robot either."""

import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.localization import PoseGrid, expected_ranges
from beliefbot.maps import MapError, Pose, RobotGeometry, load_map

# a 4 x 4 m room whose bottom wall has a doorway from x 1.5 to 2.5 m, closed only by a
# ForbiddenLine; a forbidden 0.5 x 0.5 m square in the room's upper right
ROOM = """2D-Map
LineMinPos: 0 0
LineMaxPos: 4000 4000
NumLines: 5
Cairn: RobotHome 2000 2000 0 "" ICON "Home"
Cairn: ForbiddenLine 2000 0 0.000000 "" ICON "doorway" 1500 0 2500 0
Cairn: ForbiddenArea 3250 3250 0.000000 "" ICON "stairs" 3000 3000 3500 3500
LINES
0 0 1500 0
2500 0 4000 0
4000 0 4000 4000
4000 4000 0 4000
0 4000 0 0
"""

#: one sonar at the robot's centre looking ahead: a range is the distance from the pose itself
POINT = RobotGeometry("point", (Pose(0.0, 0.0, 0.0),), radius=0.2, min_range=0.0, max_range=5.0)


@pytest.fixture
def room(tmp_path):
    path = tmp_path / "room.map"
    path.write_text(ROOM)
    return load_map(path)


def test_an_aria_map_has_only_the_walls_it_draws(room):
    assert room.bounds == (0.0, 0.0, 4.0, 4.0)
    assert_allclose(room.walls, np.array([[0, 0, 1500, 0], [2500, 0, 4000, 0], [4000, 0, 4000, 4000],
                                          [4000, 4000, 0, 4000], [0, 4000, 0, 0]]) / 1000.0)
    # the doorway's line and the square's four edges, none of them a wall
    assert_allclose(room.keep_out[0], [1.5, 0.0, 2.5, 0.0])
    assert_allclose(room.keep_out[1:], [[3.0, 3.0, 3.5, 3.0], [3.5, 3.0, 3.5, 3.5], [3.5, 3.5, 3.0, 3.5],
                                        [3.0, 3.5, 3.0, 3.0]])


def test_expected_ranges_go_out_through_the_doorway(room):
    # an 8 x 8 x 4 grid: cell centres at 0.25, 0.75, ... m, headings -pi, -pi/2, 0, pi/2
    table = expected_ranges(room, PoseGrid(room, 8, 8, 4, geometry=POINT), POINT)[..., 0]
    south, east, north = 1, 2, 3
    # from (2.25, 0.75) south: through the doorway, nothing to hear: no echo, max range
    assert table[4, 1, south] == pytest.approx(5.0)
    # from (0.75, 0.75) south the wall at y = 0 is 0.75 m away; east from (2.25, 0.75) the
    # wall at x = 4 is 1.75 m away; north from (3.25, 2.75) the forbidden square is not heard:
    # the top wall, 1.25 m away
    assert table[1, 1, south] == pytest.approx(0.75, abs=1e-6)
    assert table[4, 1, east] == pytest.approx(1.75, abs=1e-6)
    assert table[6, 5, north] == pytest.approx(1.25, abs=1e-6)


def test_the_simulator_has_no_wall_across_the_doorway(room):
    from beliefbot.sim.bullet import p
    from beliefbot.sim.world import WORLD, build_world

    cid = p.connect(p.DIRECT)
    try:
        build_world(room, cid)
        starts = [[2.0, 1.0, 0.25], [1.0, 1.0, 0.25], [3.25, 2.0, 0.25]]
        ends = [[2.0, -9.0, 0.25], [1.0, -9.0, 0.25], [3.25, 12.0, 0.25]]
        hits = p.rayTestBatch(starts, ends, collisionFilterMask=WORLD, physicsClientId=cid)
    finally:
        p.disconnect(physicsClientId=cid)
    assert hits[0][0] < 0                                   # out through the doorway: nothing
    assert hits[1][2] * 10.0 == pytest.approx(1.0)          # the wall beside it, 1 m south
    assert hits[2][2] * 10.0 == pytest.approx(2.0)          # through the forbidden square to the top wall


def test_forbidden_areas_are_not_allowed_places(room, rng):
    inside_square, in_room = np.array([[3.25, 3.25]]), np.array([[2.0, 2.0]])
    assert not room.allowed(inside_square)[0] and room.allowed(in_room)[0]
    assert room.keep_out_clearance(np.array([[2.0, 0.5]]))[0] == pytest.approx(0.5)
    for _ in range(50):   # a drawn start or kidnapping keeps clear of the keep-out lines too
        pose = room.random_free_pose(rng, 0.3)
        pt = np.array([[pose.x, pose.y]])
        assert room.allowed(pt)[0] and room.keep_out_clearance(pt)[0] > 0.3


def test_a_turned_forbidden_area_turns_about_its_pose(tmp_path):
    text = ROOM.replace('ForbiddenArea 3250 3250 0.000000', 'ForbiddenArea 3250 3250 90.000000')
    text = text.replace("3000 3000 3500 3500", "3000 3150 3500 3350")   # 0.5 wide, 0.2 tall
    path = tmp_path / "turned.map"
    path.write_text(text)
    world = load_map(path)
    # a quarter turn about (3.25, 3.25): 0.2 wide, 0.5 tall
    assert world.allowed(np.array([[3.25, 3.45]]))[0] is np.False_
    assert world.allowed(np.array([[3.45, 3.25]]))[0] is np.True_


def test_a_malformed_forbidden_line_names_its_line(tmp_path):
    path = tmp_path / "bad.map"
    path.write_text(ROOM.replace("1500 0 2500 0", "1500 0 x"))
    with pytest.raises(MapError, match=r"bad.map: line 6: expected 'Cairn: ForbiddenLine X Y TH"):
        load_map(path)


def test_a_ros_maps_unknown_cells_are_no_walls_but_no_place_to_go(tmp_path):
    # 10 x 10 cells of 0.1 m: a free room with an occupied wall along the left column, an
    # unknown strip along the right column (trinary: 0 occupied, 254 free, 205 unknown)
    image = np.full((10, 10), 254, dtype=np.uint8)
    image[:, 0] = 0
    image[:, 9] = 205
    cv2.imwrite(str(tmp_path / "room.pgm"), image)
    (tmp_path / "room.yaml").write_text("image: room.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n"
                                        "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n")
    world = load_map(tmp_path / "room.yaml")
    grid = PoseGrid(world, 10, 10, 4, geometry=POINT)
    table = expected_ranges(world, grid, POINT)[..., 0]
    west, east = 0, 2
    # from (0.45, 0.55) west: the occupied column's face at x = 0.1; east: through the unknown
    # strip and out of the raster, no echo
    assert table[4, 5, west] == pytest.approx(0.35, abs=1e-6)
    assert table[4, 5, east] == pytest.approx(5.0)
    # the robot may not be in the unknown strip, and its border with the free cells keeps it out
    assert not world.allowed(np.array([[0.95, 0.5]]))[0] and world.allowed(np.array([[0.5, 0.5]]))[0]
    assert_allclose(world.keep_out, [[0.9, 0.0, 0.9, 1.0]])


# a 5 x 4 m room, a shelf in its north-west corner and a pillar in the east (so that its
# halves do not look alike), cut in two by a ForbiddenLine at x = 3 m; the robot starts in the
# west part, facing west
SPLIT_ROOM = """2D-Map
LineMinPos: 0 0
LineMaxPos: 5000 4000
Cairn: RobotHome 1000 2000 180 "" ICON "Home"
{forbidden}
LINES
0 0 5000 0
5000 0 5000 4000
5000 4000 0 4000
0 4000 0 0
0 3000 800 3000
3900 500 4500 500
4500 500 4500 1100
4500 1100 3900 1100
3900 1100 3900 500
"""
FORBIDDEN = 'Cairn: ForbiddenLine 3000 2000 0 "" ICON "line" 3000 0 3000 4000'


def wander_xs(tmp_path, forbidden: str, seed: int) -> np.ndarray:
    from beliefbot.behaviors.runs import RunConfig, run
    from beliefbot.robot import read_log

    folder = tmp_path / f"{seed}-{bool(forbidden)}"
    folder.mkdir()
    (folder / "room.map").write_text(SPLIT_ROOM.format(forbidden=forbidden))
    run(RunConfig(robot=f"sim:{folder / 'room.map'}", steps=300, update_every=2, seed=seed, start="map",
                  kidnap_at=None, video=False, progress=False), folder / "run")
    return np.array([step.true_pose.x for step in read_log(folder / "run" / "log.jsonl").steps])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_wanderer_does_not_cross_a_forbidden_line_it_cannot_hear(tmp_path, seed):
    """The same seeded run with and without the ForbiddenLine: no sonar hears it either way
    (the map's walls are the same), yet with it the robot stays in the west part once the
    filter has found it, and without it the wanderer goes east of x = 3 m."""
    with_line, without = wander_xs(tmp_path, FORBIDDEN, seed), wander_xs(tmp_path, "", seed)
    assert with_line.max() < 3.0 - 0.2          # not even the robot's edge across it
    assert without.max() > 3.0


def test_a_robot_that_leaves_the_map_is_reported(tmp_path, room):
    """A behaviour that drives straight out through the doorway (no keep-out readings): the
    updates say when the true pose was off the map, and the summary says so."""
    from beliefbot.behaviors.brain import Brain
    from beliefbot.behaviors.hooks import run_summary
    from beliefbot.behaviors.runs import make_filter
    from beliefbot.localization import MotionModel
    from beliefbot.localization.sensor import BeamSensor
    from beliefbot.maps import PIONEER_3DX
    from beliefbot.sim import SimRobot

    class Straight:
        def command(self, ranges, stalled):
            return 0.3, 0.0

    with SimRobot(room, seed=0, start=Pose(2.0, 1.0, -math.pi / 2)) as robot:
        filt = make_filter(room, (16, 16, 8), BeamSensor(), MotionModel(), PIONEER_3DX)
        brain = Brain(robot, filt, behavior=Straight(), update_every=2)
        brain.run(14)    # 0.15 m a step: out through y = 0 after about 7 steps
    flags = [u.off_map for u in brain.updates]
    assert flags[0] is False and flags[-1] is True
    first = flags.index(True)
    assert all(flags[first:])
    summary = run_summary(brain)
    assert summary.first_off_map_update == first and summary.off_map_updates == len(flags) - first
    assert f"the robot left the map at update {first}" in summary.describe()


def test_bounds_are_walled_where_walls_run_along_them_all_the_way(room, tmp_path):
    from beliefbot.behaviors.wander import KeepOutRanges
    from beliefbot.maps import PIONEER_3DX

    assert load_map("tutorial").bounds_walled                  # a world's implied outer walls
    assert not room.bounds_walled                              # the doorway in the bottom wall
    closed = tmp_path / "closed.map"
    closed.write_text(ROOM.replace("0 0 1500 0\n2500 0 4000 0", "0 0 1500 0\n1500 0 2500 0\n2500 0 4000 0"))
    assert load_map(closed).bounds_walled                      # the same wall in pieces
    # so the wanderer's virtual lines: the doorway's forbidden line, the square and the bounds;
    # a closed world with nothing forbidden needs none
    assert len(KeepOutRanges(room, PIONEER_3DX).lines) == 1 + 4 + 4
    assert len(KeepOutRanges(load_map(closed), PIONEER_3DX).lines) == 1 + 4
    assert KeepOutRanges.for_map(load_map("tutorial"), PIONEER_3DX) is None


def test_the_strip_sweep_hears_an_open_map_as_the_direct_test_does(tmp_path):
    """A map of many short walls and no outline (rays leave it through its open side): the
    strip sweep, which many-walled maps use, against the test of every wall."""
    from beliefbot.localization.ranges import STRIP_WALLS, build_expected_ranges
    from beliefbot.maps import PIONEER_3DX

    rng = np.random.default_rng(7)
    n = 2 * STRIP_WALLS
    x0, y0 = rng.uniform(0.0, 6.0, n), rng.uniform(0.0, 5.0, n)
    # walls along three sides, cut into pieces; the east side open; clutter inside
    pieces = np.linspace(0.0, 1.0, 41)
    sides = [np.stack([a + pieces[:-1] * (b - a), c + pieces[:-1] * (d - c), a + pieces[1:] * (b - a),
                       c + pieces[1:] * (d - c)], axis=1) for a, c, b, d in ((0, 0, 6, 0), (0, 5, 6, 5), (0, 0, 0, 5))]
    clutter = np.stack([x0, y0, x0 + rng.uniform(-0.1, 0.1, n), y0 + rng.uniform(-0.1, 0.1, n)], axis=1)
    text = "2D-Map\nLINES\n" + "\n".join(" ".join(str(int(round(v * 1000))) for v in row)
                                         for row in np.concatenate([*sides, clutter])) + "\n"
    (tmp_path / "open.map").write_text(text)
    world = load_map(tmp_path / "open.map")
    assert len(world.walls) > STRIP_WALLS and not world.bounds_walled
    grid = PoseGrid(world, 12, 10, 8)
    direct = build_expected_ranges(world, grid, PIONEER_3DX, method="direct", progress=False)
    strips = build_expected_ranges(world, grid, PIONEER_3DX, method="strips", progress=False)
    assert_allclose(strips, direct, atol=1e-5, rtol=0)
    assert (direct == PIONEER_3DX.max_range).any()       # some rays do go out unheard
