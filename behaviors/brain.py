"""The brain loop: fixed-time steps, a filter update every N steps, hooks for everything else.

Step 0 is a settle step (drive nowhere) so that every later quantity comes from the robot;
the filter folds in that first reading at update 0, then the odometry delta and the latest
reading every ``update_every`` steps. A replayed log goes through the same loop, so it
reproduces the live run's estimates.

A gap in the link (``robot.gaps``: the robot was reopened, its odometry frame may have
restarted) splits the odometry at the next update: the motion up to the last pose before the
gap, then the gap as a motion of unknown size (``filter.predict_gap``), then the motion from
the first pose after it. The jump between the two frames is never taken for motion.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from beliefbot.localization.estimate import PoseEstimate
from beliefbot.localization.mcl import filter_quality
from beliefbot.localization.metrics import Quality
from beliefbot.localization.protocol import Filter
from beliefbot.maps import Pose
from beliefbot.maps.pose import IDENTITY
from beliefbot.robot import GapRecord, NotSupported, Robot

from .wander import KeepOutRanges, trusted


class Behavior(Protocol):
    def command(self, ranges: np.ndarray, stalled: bool) -> tuple[float, float]:
        """(forward m/s, rotate rad/s) for the next step."""


@dataclass(frozen=True)
class Update:
    """One filter update, as hooks see it.

    index counts updates from 0; step is the number of steps taken when it happened; delta is
    the odometry since the previous update in the robot frame (since the last gap's first pose,
    if ``gaps`` came since the previous update); sonar (n_sonars,) metres; estimate:
    the filter's sub-cell pose estimate with its covariance; log_evidence: log Pr(reading |
    belief before it), natural log, over the quantised range bins (Correction.log_evidence).
    """

    index: int
    step: int
    delta: Pose
    sonar: np.ndarray
    best_pose: Pose
    previous_best: Pose | None
    true_pose: Pose | None
    quality: Quality | None
    degenerate: bool
    estimate: PoseEstimate | None = None
    log_evidence: float | None = None
    #: the true pose was outside the map's bounds, where the grid cannot follow the robot (None:
    #: no truth known)
    off_map: bool | None = None
    #: the gaps in the link folded into this update
    gaps: tuple[GapRecord, ...] = ()


class Hook:
    """Something that watches a run: override what you need; all are no-ops here."""

    def before_step(self, brain: Brain, step: int) -> None:
        pass

    def on_update(self, brain: Brain, update: Update) -> None:
        pass

    def close(self, brain: Brain, error: BaseException | None) -> None:
        """Called once when the run ends; ``error`` is what ended it early, or None."""


class Brain:
    """Drives ``robot`` with ``behavior`` and keeps ``filter`` up to date.

    behavior None sends (0, 0) every step, which is what a replay needs (a replay serves what
    was recorded whatever it is told). ``keep_out`` (a wander.KeepOutRanges): the behaviour is
    given, per sonar, the nearer of the reading and the keep-out line's virtual range from the
    believed pose (the last trusted estimate moved on by the odometry since), so it keeps off
    forbidden lines and inside the map; until the filter's estimate is trusted it goes by its
    sonars alone.
    """

    def __init__(self, robot: Robot, filter: Filter, *, behavior: Behavior | None, update_every: int = 5,
                 hooks: Sequence[Hook] = (), keep_out: KeepOutRanges | None = None):
        if update_every < 1:
            raise ValueError("update_every must be at least 1")
        self.robot = robot
        self.filter = filter
        self.behavior = behavior
        self.update_every = int(update_every)
        self.hooks = list(hooks)
        self.updates: list[Update] = []
        self.steps_taken = 0
        self.keep_out = keep_out
        #: why the run ended before its last step at someone's request (``stop``), else None
        self.stopped_by: str | None = None
        self._stop = threading.Event()
        #: the gaps in the link so far, in order
        self.gaps: list[GapRecord] = []
        self._pending_gaps: list[GapRecord] = []
        self._last_odometry: Pose | None = None

    def stop(self, reason: str) -> None:
        """Ask the run to end before its next step (safe from any thread): the step under way
        finishes, the hooks close as at a normal end, and ``stopped_by`` says ``reason``."""
        if not self._stop.is_set():
            self.stopped_by = reason
            self._stop.set()

    def _truth(self) -> Pose | None:
        try:
            return self.robot.true_pose()
        except NotSupported:
            return None

    def _update(self) -> Update:
        odom = self.robot.odometry()
        gaps, self._pending_gaps = tuple(self._pending_gaps), []
        start = self._last_odometry
        for gap in gaps:
            if self.updates:   # before the first update there is no belief to move
                self.filter.predict(gap.odometry_before.relative_to(start))
                self.filter.predict_gap(gap.max_motion)
            start = gap.odometry_after
        delta = IDENTITY if start is None else odom.relative_to(start)
        self._last_odometry = odom
        previous = self.updates[-1].best_pose if self.updates else None
        if self.updates:
            self.filter.predict(delta)
        sonar = np.asarray(self.robot.sonar(), dtype=np.float64)
        correction = self.filter.correct(sonar)
        truth = self._truth()
        estimate = self.filter.estimate()
        update = Update(
            index=len(self.updates), step=self.steps_taken, delta=delta, sonar=sonar,
            best_pose=self.filter.best_pose(), previous_best=previous, true_pose=truth,
            quality=None if truth is None else filter_quality(self.filter, truth, estimate=estimate),
            degenerate=bool(self.filter.degenerate), estimate=estimate,
            log_evidence=correction.log_evidence, gaps=gaps,
            off_map=None if truth is None else not bool(self.filter_map.inside_bounds(
                np.array([[truth.x, truth.y]]))[0]))
        self.updates.append(update)
        for hook in self.hooks:
            hook.on_update(self, update)
        return update

    @property
    def filter_map(self):
        """The map the filter localizes in."""
        return self.filter.map

    def believed_pose(self) -> Pose | None:
        """The last update's estimate moved on by the odometry since, if the filter's estimate
        is trusted (wander.trusted); None otherwise."""
        if not self.updates or not trusted(self.updates[-1].estimate):
            return None
        return self.updates[-1].estimate.pose @ self.robot.odometry().relative_to(self._last_odometry)

    def _ranges_for_behavior(self) -> np.ndarray:
        ranges = np.asarray(self.robot.sonar(), dtype=np.float64)
        if self.keep_out is None:
            return ranges
        pose = self.believed_pose()
        if pose is None:
            return ranges
        # a line may be nearer than believed by the estimate's spread: read it two sigmas early
        margin = 2.0 * max(self.updates[-1].estimate.sigmas()[:2])
        virtual = np.maximum(self.keep_out.ranges(pose) - margin, self.robot.geometry.min_range)
        return np.minimum(ranges, virtual)

    def _step(self, forward: float, rotate: float) -> None:
        for hook in self.hooks:
            hook.before_step(self, self.steps_taken)
        self.robot.step(forward, rotate)
        self.steps_taken += 1
        gaps = self.robot.gaps
        if len(gaps) > len(self.gaps):
            self._pending_gaps.extend(gaps[len(self.gaps):])
            self.gaps.extend(gaps[len(self.gaps):])

    def run(self, n_steps: int) -> list[Update]:
        """Settle, then take ``n_steps`` more steps; returns the updates made."""
        error: BaseException | None = None
        try:
            self._step(0.0, 0.0)
            self._update()
            for _ in range(n_steps):
                if self._stop.is_set():
                    break
                if self.behavior is None:
                    forward, rotate = 0.0, 0.0
                else:
                    forward, rotate = self.behavior.command(self._ranges_for_behavior(), self.robot.stalled)
                self._step(forward, rotate)
                if (self.steps_taken - 1) % self.update_every == 0:
                    self._update()
        except BaseException as exc:
            error = exc
            raise
        finally:
            self._close_hooks(error)
        return self.updates

    def _close_hooks(self, error: BaseException | None) -> None:
        """Close every hook, even when one fails; the first failure is raised after the rest
        (unless the run already failed, whose error then stands)."""
        failure: BaseException | None = None
        for hook in self.hooks:
            try:
                hook.close(self, error)
            except Exception as exc:
                failure = failure or exc
        if failure is not None and error is None:
            raise failure
