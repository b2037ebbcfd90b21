import numpy as np
import pytest

from beliefbot.behaviors.wander import AvoidAndWander, WanderParams
from beliefbot.robot import open_robot


def test_turns_in_place_toward_the_open_side_when_blocked_ahead(rng):
    w = AvoidAndWander(rng=rng)
    blocked_right_open = np.array([4.0, 4.0, 0.3, 0.3, 0.3, 0.3, 0.5, 0.5])
    forward, rotate = w.command(blocked_right_open, stalled=False)
    assert forward == 0.0 and rotate > 0  # left (counter-clockwise) has the room
    blocked_left_open = blocked_right_open[::-1].copy()
    w = AvoidAndWander(rng=rng)
    assert w.command(blocked_left_open, stalled=False)[1] < 0


def test_keeps_turning_one_way_until_clear(rng):
    w = AvoidAndWander(rng=rng)
    first = w.command(np.array([4, 4, 0.3, 0.3, 0.3, 0.3, 1, 1.0]), stalled=False)[1]
    # the sides swap which looks roomier, but it is still blocked ahead: no dithering
    second = w.command(np.array([1, 1, 0.3, 0.3, 0.3, 0.3, 4, 4.0]), stalled=False)[1]
    assert np.sign(first) == np.sign(second)


def test_cruises_when_clear_and_backs_off_after_a_stall(rng):
    w = AvoidAndWander(WanderParams(cruise_mps=0.3), rng=rng)
    forward, rotate = w.command(np.full(8, 5.0), stalled=False)
    assert forward == pytest.approx(0.3) and abs(rotate) <= 1.0
    backs = [w.command(np.full(8, 5.0), stalled=(k == 0))[0] for k in range(3)]
    assert all(f < 0 for f in backs)


@pytest.mark.parametrize("world", ["tutorial", "shannon"])
def test_wanders_a_few_hundred_steps_without_stalling(world):
    rng = np.random.default_rng(4)
    with open_robot(f"sim:{world}?seed=4") as robot:
        brain = AvoidAndWander(rng=rng)
        stalls, path = 0, 0.0
        previous = robot.true_pose()
        for _ in range(300):
            robot.step(*brain.command(robot.sonar(), robot.stalled))
            stalls += robot.stalled
            now = robot.true_pose()
            path += now.distance_to(previous)
            previous = now
    assert stalls == 0
    assert path > 20.0  # it keeps moving: 300 steps of 0.5 s at up to 0.3 m/s is 45 m at most


def test_keep_out_ranges_are_the_distances_to_the_keep_out_lines_and_the_bounds():
    """By hand: a 4 x 3 m map with a keep-out line x = 3 from y = 0 to 3; a ring of four
    sonars at the centre looking east, north, west, south, and one 0.1 m ahead looking east."""
    import math

    from beliefbot.behaviors.wander import KeepOutRanges
    from beliefbot.maps import Map, Pose, RobotGeometry

    world = Map(name="m", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(1.0, 1.0, 0.0), walls=np.zeros((0, 4)),
                keep_out=[[3.0, 0.0, 3.0, 3.0]])
    ring = RobotGeometry("four", (Pose(0, 0, 0), Pose(0, 0, math.pi / 2), Pose(0, 0, math.pi),
                                  Pose(0, 0, -math.pi / 2), Pose(0.1, 0.0, 0.0)), 0.2, 0.0, 5.0)
    device = KeepOutRanges(world, ring)
    # at (1, 1) facing east: the line 2 m east, the top bound 2 m north, the left bound 1 m west,
    # the bottom 1 m south, and 1.9 m from the mounting ahead
    np.testing.assert_allclose(device.ranges(Pose(1.0, 1.0, 0.0)), [2.0, 2.0, 1.0, 1.0, 1.9], atol=1e-12)
    # turned a quarter left, the ring turns with it: east is now the sonar looking "right"
    np.testing.assert_allclose(device.ranges(Pose(1.0, 1.0, math.pi / 2)), [2.0, 1.0, 1.0, 2.0, 1.9], atol=1e-12)
    # past the line, looking back west: it is 0.5 m away; a far reading is clipped to max_range
    far = Map(name="far", bounds=(0.0, 0.0, 40.0, 3.0), start=Pose(1.0, 1.0, 0.0), walls=np.zeros((0, 4)))
    assert KeepOutRanges(world, ring).ranges(Pose(3.5, 1.0, math.pi))[0] == pytest.approx(0.5)
    assert KeepOutRanges(far, ring).ranges(Pose(1.0, 1.0, 0.0))[0] == 5.0


def test_the_estimate_is_trusted_only_when_sure():
    from beliefbot.behaviors.wander import trusted
    from beliefbot.localization.estimate import PoseEstimate
    from beliefbot.maps import Pose

    sure = PoseEstimate(Pose(1.0, 1.0, 0.0), np.diag([0.1 ** 2, 0.1 ** 2, 0.1 ** 2]), 0.9)
    assert trusted(sure) and not trusted(None)
    assert not trusted(PoseEstimate(sure.pose, sure.cov, 0.3))                           # a share of the belief
    assert not trusted(PoseEstimate(sure.pose, np.diag([0.5 ** 2, 0.01, 0.01]), 0.9))    # spread in x
    assert not trusted(PoseEstimate(sure.pose, np.diag([0.01, 0.01, 0.6 ** 2]), 0.9))    # unsure of its heading
