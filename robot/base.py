"""The interface every brain talks to: a robot that moves in fixed-time steps."""

from __future__ import annotations

import abc
import time
from typing import Protocol

import numpy as np

from beliefbot.maps import Pose, RobotGeometry

from .errors import NotSupported
from .log import GapRecord


class Clock(Protocol):
    """Where a robot reads the time and waits [s]: wall time, or a test's virtual time."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    """Real time: ``time.monotonic`` and ``time.sleep`` [s]."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)


class Robot(abc.ABC):
    """A differential-drive robot with a sonar ring, driven in fixed-time steps.

    ``step(forward, rotate)`` drives at forward [m/s] and rotate [rad/s] for
    ``step_duration_s``, stops, and returns once the robot is still and every sonar has a
    reading taken after the stop. Readings and odometry then describe that resting state.
    Use it as a context manager: leaving the block by any path stops the robot and closes it.
    """

    #: length of one step [s]
    step_duration_s: float
    #: sonar mountings, radius and range limits
    geometry: RobotGeometry

    @abc.abstractmethod
    def step(self, forward: float, rotate: float) -> None:
        """Drive at (forward m/s, rotate rad/s) for one step, stop, and refresh the sonars."""

    @abc.abstractmethod
    def sonar(self) -> np.ndarray:
        """The latest ranges: ndarray shape (n_sonars,), float64 metres; no echo = max_range."""

    @abc.abstractmethod
    def odometry(self) -> Pose:
        """The robot's dead-reckoned pose in its own odometry frame (starts at its origin)."""

    @property
    @abc.abstractmethod
    def stalled(self) -> bool:
        """True when the last step was blocked (wheels stalled or bumped)."""

    @property
    @abc.abstractmethod
    def time_s(self) -> float:
        """Seconds since the robot was opened, on its own clock (simulated or wall time)."""

    @property
    def gaps(self) -> tuple[GapRecord, ...]:
        """The lost links this robot survived so far, in order (a robot that reopens its link,
        or a replay of a run that did); none for a robot that never does."""
        return ()

    def true_pose(self) -> Pose:
        """The pose in the map frame, where the truth is known (simulator, simulated replays)."""
        raise NotSupported(f"{type(self).__name__} does not know its true pose")

    def kidnap(self, pose: Pose) -> None:
        """Move the robot to ``pose`` without its odometry noticing (simulator only)."""
        raise NotSupported(f"{type(self).__name__} cannot be kidnapped; only a simulated robot can")

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the robot and release it. Safe to call more than once."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()
