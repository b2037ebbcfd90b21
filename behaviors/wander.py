"""Avoid-and-wander on the front sonar ring: keeps a robot moving without hitting walls."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Map, Pose, RobotGeometry
from beliefbot.maps.rays import cast_rays


@dataclass(frozen=True)
class WanderParams:
    """Speeds [m/s, rad/s] and clearances [m, as read by the sonars] of avoid-and-wander.

    Sonars 2-5 look ahead (+-30 and +-10 degrees), 0-1 left, 6-7 right. Readings are from
    the sonar, about 0.17 m ahead of the robot's centre.
    """

    cruise_mps: float = 0.3
    turn_radps: float = 1.0
    #: turn in place when anything ahead is nearer than this
    stop_m: float = 0.5
    #: slow down and steer away when anything ahead is nearer than this
    slow_m: float = 1.0
    #: steer away from a side nearer than this
    side_m: float = 0.35
    #: standard deviation of the random steering while cruising
    wander_radps: float = 0.25
    #: steps to back off and turn after a stall
    escape_steps: int = 3


class AvoidAndWander:
    """A reactive brain: cruise with a random drift, steer from near walls, turn in place when
    blocked ahead, back off when stalled. Seeded by the injected generator.
    """

    def __init__(self, params: WanderParams = WanderParams(), *, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self._turn_sign = 1.0  # keep turning one way until clear, so it never dithers
        self._blocked = False
        self._escape = 0
        self._drift = 0.0

    def command(self, ranges: np.ndarray, stalled: bool) -> tuple[float, float]:
        """(forward m/s, rotate rad/s) for the next step, from sonar ranges (8,) metres."""
        p = self.params
        r = np.asarray(ranges, dtype=np.float64)
        left, right = min(r[0], r[1]), min(r[6], r[7])
        ahead = float(r[2:6].min())
        more_room_left = (r[0] + r[1] + r[2] + r[3]) >= (r[4] + r[5] + r[6] + r[7])
        if stalled and self._escape == 0:
            self._escape = p.escape_steps
            self._turn_sign = 1.0 if more_room_left else -1.0
        if self._escape > 0:
            self._escape -= 1
            return -0.5 * p.cruise_mps, self._turn_sign * p.turn_radps
        if ahead < p.stop_m:
            if not self._blocked:
                self._blocked = True
                self._turn_sign = 1.0 if more_room_left else -1.0
            return 0.0, self._turn_sign * p.turn_radps
        self._blocked = False
        self._turn_sign = 1.0 if more_room_left else -1.0
        self._drift = 0.7 * self._drift + self.rng.normal(0.0, p.wander_radps)
        rotate = self._drift
        forward = p.cruise_mps
        if ahead < p.slow_m:
            frac = (ahead - p.stop_m) / (p.slow_m - p.stop_m)
            forward *= 0.4 + 0.6 * frac
            rotate += self._turn_sign * p.turn_radps * (1.0 - frac)
        if left < p.side_m:
            rotate -= 0.5 * p.turn_radps
        if right < p.side_m:
            rotate += 0.5 * p.turn_radps
        return forward, float(np.clip(rotate, -p.turn_radps, p.turn_radps))


class Stay:
    """A brain that never moves: for the lab's question of repeated updates at one pose."""

    def command(self, ranges: np.ndarray, stalled: bool) -> tuple[float, float]:
        return 0.0, 0.0


#: the filter's estimate is trusted for keep-out readings when it stands for at least this
#: share of the belief, within these standard deviations [m], [rad]
TRUST_MASS = 0.5
TRUST_SIGMA_M = 0.25
TRUST_SIGMA_RAD = math.radians(20.0)


class KeepOutRanges:
    """Virtual sonar readings of the lines the robot may not cross, as ARIA's forbidden range
    device (ArForbiddenRangeDevice) gives obstacle avoidance: from a believed pose, each
    sonar's distance along its axis to the nearest of the map's keep-out lines (forbidden
    lines, forbidden areas' edges, a ROS map's unknown border) and of the map's bounds (the
    mapped area, outside which the filter cannot follow the robot, unless walls close it). No
    sonar hears these; the wanderer takes, per sonar, the nearer of the real and the virtual
    reading. ``for_map`` gives None for a map with no such line, where the wanderer's path
    then depends on its sonars alone, whatever the filter (conditions of a sweep that differ
    only in the filter see the same robot path).
    """

    @classmethod
    def for_map(cls, map: Map, geometry: RobotGeometry) -> KeepOutRanges | None:
        device = cls(map, geometry)
        return device if len(device.lines) else None

    def __init__(self, map: Map, geometry: RobotGeometry):
        xmin, ymin, xmax, ymax = map.bounds
        # bounds that walls close already need no virtual readings of their own
        outline = np.array([[xmin, ymin, xmax, ymin], [xmax, ymin, xmax, ymax],
                            [xmax, ymax, xmin, ymax], [xmin, ymax, xmin, ymin]])[:0 if map.bounds_walled else 4]
        #: every line: ndarray (L, 4), float64, [x0, y0, x1, y1] metres
        self.lines = np.concatenate([np.asarray(map.keep_out, dtype=np.float64).reshape(-1, 4), outline])
        self.geometry = geometry
        self._mounts = geometry.sonar_array()

    def ranges(self, pose: Pose) -> np.ndarray:
        """ndarray (n_sonars,), float64 metres: along each sonar's axis from its mounting at
        ``pose``, the distance to the nearest line, max_range where none is nearer."""
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        mx, my, mth = self._mounts.T
        origins = np.stack([pose.x + c * mx - s * my, pose.y + s * mx + c * my], axis=1)
        directions = np.stack([np.cos(pose.theta + mth), np.sin(pose.theta + mth)], axis=1)
        nearest, _ = cast_rays(origins, directions, self.lines)
        return np.minimum(nearest, self.geometry.max_range)


def trusted(estimate) -> bool:
    """Whether a PoseEstimate is sure enough to place keep-out lines by (TRUST_*): before the
    filter has found the robot, the wanderer goes by its sonars alone."""
    if estimate is None:
        return False
    sx, sy, st = estimate.sigmas()
    return estimate.mass >= TRUST_MASS and max(sx, sy) <= TRUST_SIGMA_M and st <= TRUST_SIGMA_RAD
