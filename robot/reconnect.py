"""A robot that survives a lost link: on ConnectionLost it reopens the robot and goes on.

The retry lives here, in the robot layer, as a wrapper around any Robot: the layer that knows
how a robot is opened (its URL and options) and what a lost link looks like (ConnectionLost)
is the one that can reopen it, and the brain above sees one robot whose ``gaps`` say where the
link was lost. The brain keeps its belief and treats each gap as a motion of unknown size.

While it reconnects no robot is open: the old one is closed (the driver has already sent
STOP and stopped its keep-alive, so the robot's watchdog stops it even if STOP was lost), and
a reopened one is connected with its motors still and then given a settle step (0, 0).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Pose

from .base import Robot
from .errors import ConnectionLost, RobotError
from .log import GapRecord
from .pioneer import Clock, WallClock

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReconnectPolicy:
    """When to try reopening a robot whose link was lost.

    attempts: how many tries before giving up (None: for ever; 0: never, the lost link ends the
    run). Before try k (from 1) it waits min(first_wait_s * 2^(k-1), max_wait_s): by default
    1, 2, 4, 8 and 10 s, five tries over about 25 s plus the time each try takes to fail.
    watchdog_s: how long the robot drives on without hearing from its client before it stops
    itself (P2OS's watchdog is 2 s); it bounds the motion nobody saw.
    """

    attempts: int | None = 5
    first_wait_s: float = 1.0
    max_wait_s: float = 10.0
    watchdog_s: float = 2.0

    def __post_init__(self) -> None:
        if self.attempts is not None and (isinstance(self.attempts, bool) or not isinstance(self.attempts, int)
                                          or self.attempts < 0):
            raise RobotError(f"reconnect attempts {self.attempts!r}: expected an integer >= 0 or None (for ever)")
        for name in ("first_wait_s", "max_wait_s", "watchdog_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise RobotError(f"reconnect {name}={value!r}: expected seconds >= 0")

    def wait_before(self, attempt: int) -> float:
        """Seconds to wait before try ``attempt`` (1, 2, ...)."""
        return min(self.first_wait_s * 2.0 ** min(attempt - 1, 60), self.max_wait_s)

    def describe(self) -> str:
        return "for ever" if self.attempts is None else f"{self.attempts}"


class ReconnectingRobot(Robot):
    """Wraps an open robot; a step whose link is lost reopens it with ``reopen()`` and goes on.

    ``reopen`` opens and connects a new robot of the same geometry (``open_robot(url, ...)``
    again). The step that lost the link ends, once a robot is back, with a settle step (0, 0)
    on it, so the readings after it are fresh and the robot is still; the command it was given
    is not repeated on readings older than the gap. Readings and odometry are those of the last
    completed step (so a link lost between steps shows at the next step). ``time_s`` runs on
    across gaps. After ``policy.attempts`` failed tries the step raises ConnectionLost with the
    original message. ``clock`` (default wall time) measures the gaps and waits between tries.
    """

    def __init__(self, robot: Robot, reopen: Callable[[], Robot], policy: ReconnectPolicy = ReconnectPolicy(),
                 *, name: str = "robot", clock: Clock | None = None):
        self.inner = robot
        self.name = name
        self.policy = policy
        self.step_duration_s = robot.step_duration_s
        self.geometry = robot.geometry
        self._reopen = reopen
        self._clock: Clock = clock or WallClock()
        self._gaps: list[GapRecord] = []
        self._steps = 0
        self._offset_s = 0.0
        try:
            self._take_state()
        except ConnectionLost:
            # lost between the open and the first step: the first step reopens it; until then
            # the state is the opened robot's (connect reset its odometry to its origin)
            self._sonar = np.full(self.geometry.n_sonars, self.geometry.max_range)
            self._odometry, self._stalled, self._time_s = Pose(0.0, 0.0, 0.0), False, 0.0
            self._state_at = self._clock.now()

    def _take_state(self) -> None:
        """Keep the resting state the robot is in now: it is what the brain reads until the next step."""
        self._sonar = np.asarray(self.inner.sonar(), dtype=np.float64).copy()
        self._odometry = self.inner.odometry()
        self._stalled = bool(self.inner.stalled)
        self._time_s = self._offset_s + self.inner.time_s
        self._state_at = self._clock.now()

    def step(self, forward: float, rotate: float) -> None:
        try:
            self.inner.step(forward, rotate)
        except ConnectionLost as lost:
            if self.policy.attempts == 0:
                raise
            self._recover(lost, forward, rotate)
        else:
            self._take_state()
        self._steps += 1

    def _recover(self, lost: ConnectionLost, forward: float, rotate: float) -> None:
        """Close the lost robot, try to reopen it as the policy says, record the gap."""
        lost_clock = self._clock.now()
        lost_t = self._time_s + (lost_clock - self._state_at)
        before, last_good_at = self._odometry, self._state_at
        self._close_inner()
        attempt = 0
        while True:
            attempt += 1
            if self.policy.attempts is not None and attempt > self.policy.attempts:
                raise ConnectionLost(f"{lost}; gave up after {self.policy.attempts} reconnection attempt"
                                     f"{'s' if self.policy.attempts != 1 else ''} over "
                                     f"{self._clock.now() - lost_clock:.0f} s") from None
            wait = self.policy.wait_before(attempt)
            log.warning("%s: link lost (%s); reconnection attempt %d of %s in %.1f s", self.name, lost,
                        attempt, self.policy.describe(), wait)
            self._clock.sleep(wait)
            try:
                robot = self._reopen()
            except RobotError as exc:
                log.warning("%s: reconnection attempt %d failed: %s", self.name, attempt, exc)
                continue
            self.inner = robot   # from here close() stops and releases it, whatever happens
            if not robot.geometry.same_as(self.geometry) or robot.step_duration_s != self.step_duration_s:
                self._close_inner()
                raise RobotError(f"{self.name}: the robot that answered after the lost link is not the same "
                                 f"kind ({robot.geometry.name}, {robot.step_duration_s:g} s steps; expected "
                                 f"{self.geometry.name}, {self.step_duration_s:g} s)")
            try:
                after = robot.odometry()
                back_clock = self._clock.now()
                robot.step(0.0, 0.0)
            except ConnectionLost as again:
                log.warning("%s: reconnection attempt %d: the link went again (%s)", self.name, attempt, again)
                self._close_inner()
                continue
            break
        duration_s = back_clock - last_good_at
        # the robot ran its last command at most until it stopped itself: the step's own length
        # and then its watchdog's time without a word from us
        moving_s = min(duration_s, self.step_duration_s + self.policy.watchdog_s)
        gap = GapRecord(step=self._steps, t=lost_t, duration_s=duration_s, reason=str(lost),
                        odometry_before=before, odometry_after=after,
                        max_motion=(float(forward) * moving_s, float(rotate) * moving_s), attempts=attempt)
        self._gaps.append(gap)
        # the run's clock goes on from where it was, across the time lost
        self._offset_s = lost_t + (self._clock.now() - lost_clock) - robot.time_s
        self._take_state()
        log.warning("%s: reconnected after %.1f s (attempt %d); the run goes on", self.name, duration_s, attempt)

    def _close_inner(self) -> None:
        try:
            self.inner.close()
        except RobotError as exc:
            log.warning("%s: closing the lost robot: %s", self.name, exc)

    @property
    def gaps(self) -> tuple[GapRecord, ...]:
        return tuple(self._gaps)

    def sonar(self) -> np.ndarray:
        return self._sonar.copy()

    def odometry(self) -> Pose:
        return self._odometry

    @property
    def stalled(self) -> bool:
        return self._stalled

    @property
    def time_s(self) -> float:
        return self._time_s

    def true_pose(self) -> Pose:
        return self.inner.true_pose()

    def kidnap(self, pose: Pose) -> None:
        self.inner.kidnap(pose)

    def close(self) -> None:
        self.inner.close()
