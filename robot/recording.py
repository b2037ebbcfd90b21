"""Recording any robot's steps to a run log, and replaying a log as a robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from beliefbot.maps import Pose, RobotGeometry

from .base import Robot
from .errors import NotSupported, ReplayError, RobotURLError
from .log import GapRecord, KidnapRecord, LogHeader, LogWriter, RunLog, StepRecord, read_log
from .urls import split_query, split_url


class RecordingRobot(Robot):
    """Wraps a robot and writes every step it takes to a run log, flushed per step; a gap in
    the link the robot survived during a step goes in a line of its own just before the step's.

    map_name, map_hash: the map the run is in (``Map.name``, ``Map.content_hash``).
    """

    def __init__(self, robot: Robot, path: str | Path, *, map_name: str, map_hash: str, url: str,
                 seed: int | None = None, extra: dict | None = None):
        self.inner = robot
        self.step_duration_s = robot.step_duration_s
        self.geometry = robot.geometry
        header = LogHeader(robot=url, map_name=map_name, map_hash=map_hash, geometry=robot.geometry,
                           step_duration_s=robot.step_duration_s, seed=seed, extra=dict(extra or {}))
        self._writer = LogWriter(path, header)
        self._gaps_written = 0
        self._steps = 0

    def step(self, forward: float, rotate: float) -> None:
        self.inner.step(forward, rotate)
        gaps = self.inner.gaps
        for gap in gaps[self._gaps_written:]:
            self._writer.write_gap(gap)
        self._gaps_written = len(gaps)
        try:
            truth = self.inner.true_pose()
        except NotSupported:
            truth = None
        self._writer.write_step(StepRecord(
            t=self.inner.time_s, command=(float(forward), float(rotate)), odometry=self.inner.odometry(),
            sonar=np.asarray(self.inner.sonar(), dtype=np.float64), stalled=self.inner.stalled,
            true_pose=truth))
        self._steps += 1

    def sonar(self) -> np.ndarray:
        return self.inner.sonar()

    def odometry(self) -> Pose:
        return self.inner.odometry()

    @property
    def stalled(self) -> bool:
        return self.inner.stalled

    @property
    def time_s(self) -> float:
        return self.inner.time_s

    @property
    def gaps(self) -> tuple[GapRecord, ...]:
        return self.inner.gaps

    def true_pose(self) -> Pose:
        return self.inner.true_pose()

    def kidnap(self, pose: Pose) -> None:
        self.inner.kidnap(pose)
        self._writer.write_kidnap(KidnapRecord(self._steps, pose))

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            self._writer.close()


class ReplayRobot(Robot):
    """Serves a recorded run back, one step per ``step()`` call, in order.

    The commands given to ``step`` are not checked against the recorded ones: the replay is
    what happened. ``log`` is a path or a log already read. Passing ``map`` (any object with
    ``name`` and ``content_hash``, such as a Map) or ``geometry`` refuses a log recorded with
    different ones.
    """

    def __init__(self, log: str | Path | RunLog, *, map=None, geometry: RobotGeometry | None = None):
        self.log = log if isinstance(log, RunLog) else read_log(log)
        header, path = self.log.header, self.log.path
        if map is not None and map.content_hash != header.map_hash:
            raise ReplayError(f"{path}: recorded in map '{header.map_name}' (hash {header.map_hash}), "
                              f"not in '{map.name}' (hash {map.content_hash})")
        if geometry is not None and not geometry.same_as(header.geometry):
            raise ReplayError(f"{path}: recorded with robot geometry '{header.geometry.name}' "
                              f"({header.geometry.n_sonars} sonars), which differs from "
                              f"'{geometry.name}' ({geometry.n_sonars} sonars)")
        self.header = header
        self.geometry = header.geometry
        self.step_duration_s = header.step_duration_s
        self._index = -1

    @property
    def steps_taken(self) -> int:
        return self._index + 1

    @property
    def steps_left(self) -> int:
        return len(self.log.steps) - self.steps_taken

    def _current(self) -> StepRecord:
        if self._index < 0:
            raise ReplayError(f"{self.log.path}: no readings before the first step of a replay")
        return self.log.steps[self._index]

    @property
    def gaps(self) -> tuple[GapRecord, ...]:
        """The recorded gaps up to the current step (a gap belongs to the step it happened in)."""
        return tuple(g for g in self.log.gaps if g.step <= self._index)

    def step(self, forward: float, rotate: float) -> None:
        if self._index + 1 >= len(self.log.steps):
            raise ReplayError(f"{self.log.path}: the log holds {len(self.log.steps)} steps; "
                              f"the brain asked for step {self._index + 2}")
        self._index += 1

    def sonar(self) -> np.ndarray:
        return self._current().sonar.copy()

    def odometry(self) -> Pose:
        return self._current().odometry

    @property
    def stalled(self) -> bool:
        return self._current().stalled

    @property
    def time_s(self) -> float:
        return 0.0 if self._index < 0 else self._current().t

    def true_pose(self) -> Pose:
        truth = self._current().true_pose
        if truth is None:
            raise NotSupported(f"{self.log.path}: this run was not recorded with true poses")
        return truth

    def close(self) -> None:
        pass


def open_replay_url(url: str, **kwargs) -> ReplayRobot:
    """``replay:PATH`` -> ReplayRobot."""
    scheme, rest = split_url(url)
    path, query = split_query(rest)
    if query:
        raise RobotURLError(f"{url!r}: a replay URL takes no options, got {', '.join(sorted(query))}")
    return ReplayRobot(path, **kwargs)
