import numpy as np
import pytest

from beliefbot.behaviors.brain import Brain, Hook
from beliefbot.behaviors.runs import frame_renderer, make_filter
from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.localization import Filter, GaussianSensor, GridFilter, MotionModel, PoseGrid, quality, render_frame
from beliefbot.localization.mcl import MclConfig, ParticleFilter
from beliefbot.localization.particles_render import render_particle_frame
from beliefbot.localization.ranges import expected_range_bins
from beliefbot.maps import PIONEER_3DX, load_map
from beliefbot.robot import open_robot

WORLD = load_map("tutorial")


def test_both_filters_satisfy_the_protocol_and_a_filter_missing_a_part_does_not():
    grid = PoseGrid(WORLD, 10, 10, 12)
    grid_filter = GridFilter(grid, expected_range_bins(WORLD, grid))
    particles = ParticleFilter(WORLD, PIONEER_3DX, rng=np.random.default_rng(0), config=MclConfig(100, 200))
    assert isinstance(grid_filter, Filter) and isinstance(particles, Filter)
    assert grid_filter.map is WORLD and particles.map is WORLD

    class NoFrames:
        """A particle filter's every part but its picture."""
        map, last_correction, learner, degenerate = WORLD, None, None, False
        reset_uniform = set_pose = predict = predict_gap = correct = best_pose = estimate = quality = ParticleFilter.predict

    assert not isinstance(NoFrames(), Filter)
    NoFrames.render_frame = ParticleFilter.render_frame
    assert isinstance(NoFrames(), Filter)


class Checks(Hook):
    """At each update, the frame and the quality the run's code gives, against the same things
    computed here from the filter's own state with the renderer and metrics for its kind."""

    def __init__(self):
        self.checked = 0

    def on_update(self, brain, update):
        f = brain.filter
        frame = frame_renderer(brain, update)
        args = dict(update=update.index, step=update.step, previous_best=update.previous_best, delta=update.delta,
                    true_pose=update.true_pose)
        if type(f) is GridFilter:
            want = render_frame(f.grid, f.belief, f.likelihood(), estimate=update.estimate, **args)
            assert update.quality == quality(f.grid, f.belief, update.true_pose, estimate=update.estimate)
        else:
            want = render_particle_frame(f, **args)
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        np.testing.assert_array_equal(frame, want)
        # the best pose's error, measured by hand
        assert update.quality.error_m == pytest.approx(update.best_pose.distance_to(update.true_pose), abs=1e-12)
        self.checked += 1


@pytest.mark.parametrize("kind", ["grid", "mcl"])
def test_the_brain_runs_either_filter_through_the_protocol_alone(kind):
    robot = open_robot("sim:tutorial", seed=1)
    filt = make_filter(WORLD, (10, 10, 12), GaussianSensor(sigma_m=0.5), MotionModel(), robot.geometry, kind=kind,
                       mcl=MclConfig(200, 500), seed=1)
    assert isinstance(filt, Filter)
    checks = Checks()
    brain = Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(1)), update_every=3, hooks=[checks])
    assert brain.filter_map is WORLD
    with robot:
        updates = brain.run(7)
        truth = robot.true_pose()
    assert [u.step for u in updates] == [1, 4, 7] and checks.checked == 3
    assert filt.last_correction is not None and filt.degenerate is filt.last_correction.degenerate
    # told where the robot is, either filter believes it; told nothing, neither does
    # (within half a diagonal of the grid's 0.5 m cells, 0.354 m)
    filt.set_pose(truth, (0.05, 0.05))
    assert filt.best_pose().distance_to(truth) < 0.36
    assert filt.estimate().pose.distance_to(truth) < 0.36
    filt.reset_uniform()
    assert filt.quality(truth).mass_near_truth < 0.2
