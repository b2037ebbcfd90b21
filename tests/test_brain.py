import json

import numpy as np
import pytest

from beliefbot.behaviors.brain import Brain, Hook
from beliefbot.behaviors.hooks import MetricsHook, VideoHook
from beliefbot.behaviors.runs import frame_renderer, make_filter
from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.localization import GaussianSensor, MotionModel
from beliefbot.maps import load_map
from beliefbot.robot import RecordingRobot, open_robot, read_log

WORLD = load_map("tutorial")


class Recorder(Hook):
    def __init__(self, stop_at_update=None):
        self.steps, self.updates, self.closed = [], [], None
        self.stop_at_update = stop_at_update

    def before_step(self, brain, step):
        self.steps.append(step)

    def on_update(self, brain, update):
        self.updates.append(update)
        if update.index == self.stop_at_update:
            raise KeyboardInterrupt

    def close(self, brain, error):
        self.closed = error


def brain_on_sim(tmp_path, hooks, update_every=3):
    robot = RecordingRobot(open_robot("sim:tutorial", seed=1), tmp_path / "log.jsonl", map_name=WORLD.name,
                           map_hash=WORLD.content_hash, url="sim:tutorial")
    filt = make_filter(WORLD, (10, 10, 12), GaussianSensor(sigma_m=0.5), MotionModel(), robot.geometry)
    return robot, Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(1)),
                        update_every=update_every, hooks=hooks)


def test_updates_come_every_n_steps_with_the_odometry_between_them(tmp_path):
    rec = Recorder()
    robot, brain = brain_on_sim(tmp_path, [rec])
    with robot:
        updates = brain.run(10)
    log = read_log(tmp_path / "log.jsonl")
    assert len(log.steps) == 11 and rec.steps == list(range(11))
    assert [u.step for u in updates] == [1, 4, 7, 10]  # the settle step, then every 3 steps
    assert log.steps[0].command == (0.0, 0.0)
    for previous, update in zip(updates, updates[1:]):
        old = log.steps[previous.step - 1].odometry
        new = log.steps[update.step - 1].odometry
        np.testing.assert_allclose(update.delta.to_array(), new.relative_to(old).to_array(), atol=1e-12)
        np.testing.assert_array_equal(update.sonar, log.steps[update.step - 1].sonar)
        assert update.previous_best == previous.best_pose
        assert update.true_pose == log.steps[update.step - 1].true_pose
    assert updates[0].delta.to_list() == [0.0, 0.0, 0.0] and rec.closed is None


def test_an_interrupted_run_closes_its_hooks_and_keeps_whole_outputs(tmp_path):
    rec = Recorder(stop_at_update=2)
    video = VideoHook(tmp_path / "belief.mp4", tmp_path / "belief.png", frame_renderer)
    metrics = MetricsHook(tmp_path / "metrics.json")
    robot, brain = brain_on_sim(tmp_path, [video, metrics, rec])
    with pytest.raises(KeyboardInterrupt):
        with robot:
            brain.run(50)
    assert isinstance(rec.closed, KeyboardInterrupt)
    body = json.loads((tmp_path / "metrics.json").read_text())
    assert body["summary"]["completed"] is False and body["summary"]["stopped_by"] == "KeyboardInterrupt"
    assert len(body["updates"]) == 3
    import cv2

    assert int(cv2.VideoCapture(str(tmp_path / "belief.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    assert len(read_log(tmp_path / "log.jsonl").steps) == 7


def test_update_every_must_be_positive():
    with pytest.raises(ValueError, match="update_every"):
        Brain(None, None, behavior=None, update_every=0)


def test_every_hook_is_closed_when_one_fails_to_close(tmp_path):
    class Broken(Hook):
        def close(self, brain, error):
            raise OSError("disk full")

    rec = Recorder()
    robot, brain = brain_on_sim(tmp_path, [Broken(), rec])
    with pytest.raises(OSError, match="disk full"):
        with robot:
            brain.run(3)
    assert rec.closed is None  # the later hook was still closed, and saw a run that completed
