"""What a run asks of a pose filter: the ``Filter`` protocol that the grid Bayes filter
(``GridFilter``) and the particle filter (``ParticleFilter``) both satisfy, so that the brain,
its hooks and the runs use either without asking which it is.

A filter holds a belief over the robot's pose in one map: ``predict`` moves it by an odometry
delta, ``correct`` folds in a sonar reading, and it reports its most likely pose, its
sub-cell estimate, how good the belief is against the truth, and a picture of itself.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from beliefbot.maps import Map, Pose

from .adaptive import MixtureLearner
from .estimate import PoseEstimate
from .filter import Correction, PoseSpread
from .metrics import Quality


@runtime_checkable
class Filter(Protocol):
    """A pose filter over ``map``; poses in metres and radians, in the map's frame."""

    #: the map the filter localizes in
    map: Map
    #: what the last ``correct`` did; None before the first
    last_correction: Correction | None
    #: the sensor model's learning state (adaptive.MixtureLearner: what it has learnt, from how
    #: many updates); None for a model that stays as it is
    learner: MixtureLearner | None

    @property
    def degenerate(self) -> bool:
        """True when the last correct found the reading impossible everywhere (and ignored it)."""

    def reset_uniform(self) -> None:
        """Forget everything: the belief spread evenly over the places the robot can be."""

    def set_pose(self, pose: Pose, spread: PoseSpread | tuple[float, float] = PoseSpread()) -> None:
        """Believe the robot is near ``pose``, within ``spread`` (sigma_xy_m, sigma_theta_rad)."""

    def predict(self, delta: Pose) -> None:
        """Move the belief by the odometry ``delta`` (``new_odom.relative_to(old_odom)``)."""

    def predict_gap(self, most: tuple[float, float]) -> None:
        """Spread the belief by a motion nobody saw, between none and ``most`` = (forward [m],
        turn [rad]): a gap in the link (MotionModel.gap_motion)."""

    def correct(self, ranges: np.ndarray) -> Correction:
        """Fold in one reading: ranges ndarray (n_sonars,) metres; max_range means no echo."""

    def best_pose(self) -> Pose:
        """The single most likely pose."""

    def estimate(self) -> PoseEstimate:
        """The sub-cell pose near the belief's mode, with its covariance and mass."""

    def quality(self, true_pose: Pose, *, estimate: PoseEstimate | None = None) -> Quality:
        """The belief's quality figures against the truth; ``estimate``: this filter's own
        estimate(), if the caller has it already."""

    def render_frame(self, *, update: int | None = None, step: int | None = None,
                     previous_best: Pose | None = None, delta: Pose | None = None,
                     true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                     width_px: int = 400) -> np.ndarray:
        """One video frame of the belief and of Pr(o|s) of the last reading: (H, W, 3) uint8
        BGR, its size set by the map and width_px alone."""
