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
