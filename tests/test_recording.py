import math

import numpy as np
import pytest

from beliefbot.maps import PIONEER_3DX, Pose, load_map, robot_type
from beliefbot.robot import (NotSupported, RecordingRobot, ReplayError, ReplayRobot, Robot, open_robot,
                             read_log)


class UnicycleRobot(Robot):
    """A noiseless kinematic robot in an open room, to exercise the wrappers around any Robot."""

    step_duration_s = 0.5

    def __init__(self, know_truth=True, geometry=PIONEER_3DX):
        self.geometry = geometry
        self.pose = Pose(1.0, 1.0, 0.0)
        self.t = 0.0
        self.know_truth = know_truth
        self.closed = False

    def step(self, forward, rotate):
        d = self.step_duration_s
        self.pose = self.pose @ Pose(forward * d, 0.0, rotate * d)
        self.t += d

    def sonar(self):
        return np.full(self.geometry.n_sonars, 2.0) + self.pose.x

    def odometry(self):
        return self.pose.relative_to(Pose(1.0, 1.0, 0.0))

    @property
    def stalled(self):
        return False

    @property
    def time_s(self):
        return self.t

    def true_pose(self):
        if not self.know_truth:
            raise NotSupported("no truth")
        return self.pose

    def close(self):
        self.closed = True


COMMANDS = [(0.2, 0.0), (0.2, 0.5), (0.0, -0.5), (0.1, 0.1)]


def record(path, know_truth=True, geometry=PIONEER_3DX):
    world = load_map("tutorial")
    inner = UnicycleRobot(know_truth, geometry)
    with RecordingRobot(inner, path, map_name=world.name, map_hash=world.content_hash, url="test:unicycle",
                        seed=3) as robot:
        seen = []
        for f, r in COMMANDS:
            robot.step(f, r)
            seen.append((robot.sonar(), robot.odometry(), robot.true_pose() if know_truth else None, robot.time_s))
    assert inner.closed
    return world, seen


def test_recording_then_replay_serves_the_same_steps(tmp_path):
    path = tmp_path / "log.jsonl"
    world, seen = record(path)
    log = read_log(path)
    assert log.header.robot == "test:unicycle" and log.header.map_hash == world.content_hash
    assert [s.command for s in log.steps] == COMMANDS
    with open_robot(f"replay:{path}", map=world, geometry=PIONEER_3DX) as replay:
        assert replay.step_duration_s == 0.5
        for sonar, odom, truth, t in seen:
            replay.step(9.9, 9.9)  # replays what happened, whatever the brain now says
            np.testing.assert_array_equal(replay.sonar(), sonar)
            assert replay.odometry() == odom and replay.true_pose() == truth and replay.time_s == t
        with pytest.raises(ReplayError, match="holds 4 steps; the brain asked for step 5"):
            replay.step(0, 0)


def test_replay_of_a_run_without_truth(tmp_path):
    path = tmp_path / "log.jsonl"
    record(path, know_truth=False)
    replay = ReplayRobot(path)
    with pytest.raises(ReplayError, match="before the first step"):
        replay.sonar()
    replay.step(0, 0)
    with pytest.raises(NotSupported, match="true poses"):
        replay.true_pose()
    with pytest.raises(NotSupported, match="kidnapped"):
        replay.kidnap(Pose(0, 0, 0))


def test_replay_refuses_another_map_or_geometry(tmp_path):
    path = tmp_path / "log.jsonl"
    record(path)
    with pytest.raises(ReplayError, match="recorded in map 'tutorial'.*not in 'shannon'"):
        ReplayRobot(path, map=load_map("shannon"))
    other = type(PIONEER_3DX)(name="bigger", sonars=PIONEER_3DX.sonars, radius=0.4, min_range=0.1, max_range=5.0)
    with pytest.raises(ReplayError, match="geometry 'pioneer-3dx'.*'bigger'"):
        ReplayRobot(path, geometry=other)


def test_a_log_says_which_ring_and_a_replay_with_another_is_refused(tmp_path):
    """A p3dx heard through both rings (16 sonars) against the lab's front ring (8)."""
    path = tmp_path / "log.jsonl"
    both = robot_type("p3dx").geometry
    record(path, geometry=both)
    log = read_log(path)
    assert log.header.geometry.same_as(both) and log.header.geometry.name == "p3dx"
    assert all(len(step.sonar) == 16 for step in log.steps)
    with pytest.raises(ReplayError, match=r"geometry 'p3dx' \(16 sonars\), which differs from "
                                          r"'pioneer-3dx' \(8 sonars\)"):
        ReplayRobot(path, geometry=PIONEER_3DX)
    with ReplayRobot(path, geometry=both) as replay:
        replay.step(0.0, 0.0)
        assert replay.sonar().shape == (16,) and replay.geometry.same_as(both)


def test_context_manager_closes_on_exception(tmp_path):
    inner = UnicycleRobot()
    with pytest.raises(RuntimeError):
        with RecordingRobot(inner, tmp_path / "log.jsonl", map_name="tutorial", map_hash="x", url="test:") as robot:
            robot.step(0.1, 0.0)
            raise RuntimeError("brain failed")
    assert inner.closed
    assert len(read_log(tmp_path / "log.jsonl").steps) == 1
    assert math.isclose(inner.pose.x, 1.05)


def test_replay_urls_take_no_options(tmp_path):
    from beliefbot.robot import RobotURLError

    path = tmp_path / "log.jsonl"
    record(path)
    with pytest.raises(RobotURLError, match="takes no options, got speed"):
        open_robot(f"replay:{path}?speed=2")


def test_a_log_that_cannot_be_written_is_a_clear_error(tmp_path):
    from beliefbot.maps.files import OutputError

    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="cannot write the run log"):
        RecordingRobot(UnicycleRobot(), tmp_path / "file" / "log.jsonl", map_name="m", map_hash="h", url="t:")
