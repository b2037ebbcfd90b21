"""Recordings made by other systems, read as steps: a laser scan with its poses, and the ring
of pseudo-sonars a laser stands in for.

A reader of a foreign format (``robot/carmen.py``: CARMEN logs) yields ``ImportedStep``s in time
order; ``pseudo_sonar`` turns each step's laser scan into the ranges a sonar ring would read.
A reader of another format (a ROS bag's sonar and pose topics, say) yields the same steps, with
``sonar`` filled in directly and no scan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Pose, RobotGeometry

from .errors import ForeignLogError


@dataclass(frozen=True)
class LaserScan:
    """One planar laser scan in the laser's own frame.

    bearings: ndarray (n_beams,) float64, radians counter-clockwise from the laser's x axis,
    increasing. ranges: ndarray (n_beams,) float64 metres; ``inf`` where the beam had no return.
    resolution_rad: the angle between neighbouring beams (each beam stands for a wedge that
    wide). robot_from_laser: where the laser sits on the robot.
    """

    bearings: np.ndarray
    ranges: np.ndarray
    resolution_rad: float
    robot_from_laser: Pose

    @property
    def field_of_view(self) -> tuple[float, float]:
        """The bearings [rad] the beams cover, from the first beam's wedge edge to the last's."""
        half = 0.5 * self.resolution_rad
        return float(self.bearings[0] - half), float(self.bearings[-1] + half)


@dataclass(frozen=True)
class ImportedStep:
    """One step of a foreign recording, at one timestamp.

    t [s] on the recording's clock. odometry: the raw odometry there (its own frame).
    true_pose: the reference pose of the robot (world frame), or None. command (forward m/s,
    rotate rad/s). scan: the laser scan taken then, or None when ``sonar`` holds ranges.
    """

    t: float
    odometry: Pose
    true_pose: Pose | None
    command: tuple[float, float]
    scan: LaserScan | None = None
    sonar: np.ndarray | None = None


def check_ring_visible(scan: LaserScan, geometry: RobotGeometry, type_name: str) -> None:
    """Raise ForeignLogError if a sonar's axis leaves the laser's field of view anywhere between
    the ring's min_range and max_range (seen from the laser, not the robot's centre)."""
    lo, hi = scan.field_of_view
    laser = scan.robot_from_laser
    for index, mount in enumerate(geometry.sonars):
        for reach in (geometry.min_range, geometry.max_range):
            x = mount.x + reach * math.cos(mount.theta) - laser.x
            y = mount.y + reach * math.sin(mount.theta) - laser.y
            bearing = math.atan2(y, x) - laser.theta
            bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
            if not lo <= bearing <= hi:
                raise ForeignLogError(
                    f"ring '{type_name}': sonar {index} (heading {math.degrees(mount.theta):.0f} deg) is seen "
                    f"from the laser at {math.degrees(bearing):.1f} deg at {reach:g} m, outside the laser's "
                    f"field of view ({math.degrees(lo):.1f} to {math.degrees(hi):.1f} deg); "
                    "choose a ring the laser faces, such as p3dx-front")


def pseudo_sonar(scan: LaserScan, geometry: RobotGeometry, beam_width_rad: float = 0.0) -> np.ndarray:
    """The ranges the ring would read, from one laser scan: ndarray (n_sonars,) float64 metres.

    Everything is measured from each sonar's mounting (its position and heading on the robot),
    not from the robot's centre or the laser. Each laser return is a point in the robot frame;
    it stands for the surface patch across its beam, ``r * resolution`` wide at its range ``r``.

    ``beam_width_rad`` 0: the sonar's axis (a ray from its mounting along its heading) hits a
    return when it passes within half that patch, ``r * resolution / 2``, of the point, ahead
    of the mounting; the reading is the distance along the axis to the nearest such return.
    With a laser at the sonar's own mounting this is the one beam whose wedge holds the axis.

    ``beam_width_rad`` > 0: as a sonar hears the nearest echo in its cone, the reading is the
    distance from the mounting to the nearest return whose bearing, seen from the mounting, is
    within half the width of the sonar's heading.

    Readings are clipped to [min_range, max_range]; no return (within range) reads max_range.
    """
    laser = scan.robot_from_laser
    finite = np.isfinite(scan.ranges)
    r = scan.ranges[finite]
    angle = laser.theta + scan.bearings[finite]
    px = laser.x + r * np.cos(angle)                       # (n_returns,) robot frame [m]
    py = laser.y + r * np.sin(angle)
    mounts = geometry.sonar_array()                        # (n_sonars, 3)
    dx = px[None, :] - mounts[:, 0:1]                      # (n_sonars, n_returns)
    dy = py[None, :] - mounts[:, 1:2]
    c, s = np.cos(mounts[:, 2:3]), np.sin(mounts[:, 2:3])
    along = dx * c + dy * s
    across = -dx * s + dy * c
    if beam_width_rad > 0.0:
        seen = (along > 0.0) & (np.abs(np.arctan2(across, along)) <= 0.5 * beam_width_rad)
        distance = np.hypot(dx, dy)
    else:
        seen = (along > 0.0) & (np.abs(across) <= 0.5 * scan.resolution_rad * r[None, :])
        distance = along
    reading = np.where(seen, distance, np.inf).min(axis=1, initial=np.inf)
    reading = np.clip(reading, geometry.min_range, geometry.max_range)
    return reading
