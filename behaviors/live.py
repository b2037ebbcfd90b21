"""What a running brain shows to a live view, and what the view may ask of it.

The brain publishes into a ``LiveSlot`` (a lock around the latest snapshot: the frame of the
last update and the figures beside it) and never waits for anyone reading it; a server in
another thread reads the slot. Requests from the view (stop the run, kidnap the simulated
robot) are queued by ``LiveHook`` and carried out in the brain's own thread before its next
step, so the robot is only ever driven from one thread.
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from beliefbot.maps import BeliefbotError, Map, Pose

from .brain import Brain, Hook, Update

#: what ``Brain.stopped_by`` says after Stop on the live page
STOPPED_FROM_PAGE = "stopped from the live page"


class LiveError(BeliefbotError):
    """A request from the live view that cannot be carried out (a kidnap into a wall, of a
    robot that is not simulated)."""


@dataclass(frozen=True)
class LiveState:
    """The figures a live view shows, as of the latest step and update.

    step: steps taken; update: index of the latest update (None before the first); sonar:
    that update's ranges [m], one per sonar of the robot's ring; estimate, best_pose,
    true_pose: [x m, y m, theta rad] (true_pose None where the truth is unknown); error_m,
    error_rad: the estimate's error where the truth is known; frame_version counts the frames
    published (0: none yet); kidnaps: the kidnappings carried out from the view.
    """

    step: int = 0
    steps_total: int = 0
    update: int | None = None
    sonar: tuple[float, ...] = ()
    estimate: tuple[float, float, float] | None = None
    best_pose: tuple[float, float, float] | None = None
    true_pose: tuple[float, float, float] | None = None
    error_m: float | None = None
    error_rad: float | None = None
    frame_version: int = 0
    finished: bool = False
    stopped_by: str | None = None
    kidnaps: tuple[dict, ...] = ()

    def to_dict(self) -> dict:
        return {"step": self.step, "steps_total": self.steps_total, "update": self.update,
                "sonar": list(self.sonar), "estimate": self.estimate, "best_pose": self.best_pose,
                "true_pose": self.true_pose, "error_m": self.error_m, "error_rad": self.error_rad,
                "frame_version": self.frame_version, "finished": self.finished,
                "stopped_by": self.stopped_by, "kidnaps": list(self.kidnaps)}


class LiveSlot:
    """The latest LiveState and frame, replaced whole under a lock: readers in any thread get
    a consistent pair, and a publisher never waits longer than a reader's copy of a reference."""

    def __init__(self, steps_total: int = 0):
        self._lock = threading.Lock()
        self._state = LiveState(steps_total=steps_total)
        self._frame: np.ndarray | None = None

    def read(self) -> tuple[LiveState, np.ndarray | None]:
        """(state, frame): frame (H, W, 3) uint8 BGR of state.frame_version, None before the first."""
        with self._lock:
            return self._state, self._frame

    def change(self, frame: np.ndarray | None = None, **fields) -> None:
        """Replace the state's ``fields``, and with ``frame`` the frame (counting a new version)."""
        with self._lock:
            if frame is not None:
                self._frame = frame
                fields["frame_version"] = self._state.frame_version + 1
            self._state = replace(self._state, **fields)


def _triple(pose: Pose | None) -> tuple[float, float, float] | None:
    return None if pose is None else (float(pose.x), float(pose.y), float(pose.theta))


class LiveHook(Hook):
    """Publishes each step and update into ``slot`` (the frame through ``render``, shared with
    the video by a ``FrameCache``), and carries out the view's requests before the next step.

    map and clearance_m: where a kidnap may put the robot (a free point ``clearance_m`` from
    every wall); can_kidnap: whether the robot is simulated.
    """

    def __init__(self, slot: LiveSlot, render: Callable[[Brain, Update], np.ndarray], *, map: Map,
                 clearance_m: float, can_kidnap: bool):
        self.slot = slot
        self.render = render
        self.map = map
        self.clearance_m = clearance_m
        self.can_kidnap = can_kidnap
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._stop_requested = threading.Event()
        self._brain: Brain | None = None
        self._kidnaps: list[dict] = []

    # -- from the view's thread ----------------------------------------------------------

    def request_stop(self) -> int:
        """Ask the run to end before its next step; returns the steps taken so far."""
        self._stop_requested.set()
        brain = self._brain
        if brain is not None:
            brain.stop(STOPPED_FROM_PAGE)
        return self.slot.read()[0].step

    def request_kidnap(self, x: float, y: float, theta: float | None = None) -> None:
        """Queue a kidnapping to (x, y) [m] facing theta [rad] (None: the heading it has), carried
        out before the next step. Refused with LiveError if the robot is not simulated or the
        point is not free ``clearance_m`` from every wall."""
        if not self.can_kidnap:
            raise LiveError("only a simulated robot can be kidnapped")
        values = (x, y) + (() if theta is None else (theta,))
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise LiveError(f"kidnap to {values}: expected finite numbers x [m], y [m] and optionally theta [rad]")
        if not self.map.can_hold(np.array([[x, y]], dtype=np.float64), self.clearance_m)[0]:
            raise LiveError(f"kidnap to ({x:.3f} m, {y:.3f} m): not a free point of map '{self.map.name}' "
                            f"{self.clearance_m:.2f} m from every wall")
        self._requests.put((float(x), float(y), None if theta is None else float(theta)))

    def kidnaps(self) -> list[dict]:
        """The kidnappings carried out: {"before_step", "update" (the first after it), "pose"}."""
        return list(self._kidnaps)

    # -- in the brain's thread -----------------------------------------------------------

    def before_step(self, brain: Brain, step: int) -> None:
        self._brain = brain
        if self._stop_requested.is_set():
            brain.stop(STOPPED_FROM_PAGE)
        while True:
            try:
                x, y, theta = self._requests.get_nowait()
            except queue.Empty:
                break
            if theta is None:
                theta = brain.robot.true_pose().theta
            target = Pose(x, y, theta)
            brain.robot.kidnap(target)
            self._kidnaps.append({"before_step": step, "update": len(brain.updates), "pose": target.to_list()})
            self.slot.change(kidnaps=tuple(self._kidnaps))
        self.slot.change(step=step)

    def on_update(self, brain: Brain, update: Update) -> None:
        frame = self.render(brain, update)
        q = update.quality
        self.slot.change(
            frame=frame, step=brain.steps_taken, update=update.index,
            sonar=tuple(float(r) for r in update.sonar), best_pose=_triple(update.best_pose),
            estimate=None if update.estimate is None else _triple(update.estimate.pose),
            true_pose=_triple(update.true_pose), error_m=None if q is None else float(q.estimate_error_m),
            error_rad=None if q is None else float(q.estimate_error_rad))

    def close(self, brain: Brain, error: BaseException | None) -> None:
        stopped_by = brain.stopped_by if error is None else type(error).__name__
        self.slot.change(step=brain.steps_taken, finished=True, stopped_by=stopped_by)
