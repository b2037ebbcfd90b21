"""Planar poses in REP-103 frames: x east, y north, theta counter-clockwise from +x."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(theta: float) -> float:
    """Wrap an angle in radians to [-pi, pi)."""
    wrapped = (theta + math.pi) % TWO_PI - math.pi
    # float modulo can round a tiny negative argument up to exactly 2*pi
    return wrapped - TWO_PI if wrapped >= math.pi else wrapped


def wrap_angles(theta: np.ndarray) -> np.ndarray:
    """Vectorised wrap_angle: any array of radians to [-pi, pi), same shape."""
    wrapped = np.mod(np.asarray(theta, dtype=np.float64) + math.pi, TWO_PI) - math.pi
    return np.where(wrapped >= math.pi, wrapped - TWO_PI, wrapped)


def compose_poses(parent_from_a: np.ndarray, a_from_b: np.ndarray) -> np.ndarray:
    """Vectorised ``Pose.__matmul__``: every pose of one array composed with every pose of another.

    parent_from_a (N, 3) and a_from_b (K, 3), rows [x m, y m, theta rad]. Returns
    parent_from_b, ndarray (N, K, 3) float64, theta wrapped to [-pi, pi). For robot poses and
    sonar mountings this gives every sonar's origin and heading in the world.
    """
    a = np.asarray(parent_from_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(a_from_b, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(a[:, 2:3]), np.sin(a[:, 2:3])
    out = np.empty((len(a), len(b), 3))
    out[..., 0] = a[:, 0:1] + c * b[:, 0] - s * b[:, 1]
    out[..., 1] = a[:, 1:2] + s * b[:, 0] + c * b[:, 1]
    out[..., 2] = wrap_angles(a[:, 2:3] + b[:, 2])
    return out


@dataclass(frozen=True, slots=True)
class Pose:
    """A pose (x [m], y [m], theta [rad]); theta is wrapped to [-pi, pi) on construction.

    Read ``a @ b`` as frame composition: if ``a`` is world_from_robot and ``b`` is
    robot_from_sensor, ``a @ b`` is world_from_sensor.
    """

    x: float
    y: float
    theta: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", float(self.x))
        object.__setattr__(self, "y", float(self.y))
        object.__setattr__(self, "theta", wrap_angle(float(self.theta)))

    def __iter__(self):
        yield self.x
        yield self.y
        yield self.theta

    def __matmul__(self, other: Pose) -> Pose:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )

    def inverse(self) -> Pose:
        """The inverse transform: (a.inverse() @ a) is the identity."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose(-c * self.x - s * self.y, s * self.x - c * self.y, -self.theta)

    def relative_to(self, origin: Pose) -> Pose:
        """This pose seen from ``origin``'s frame: ``origin.inverse() @ self``.

        For two odometry readings, ``new.relative_to(old)`` is the motion in the robot's frame
        at ``old`` (forward, left, turn), which is what the motion model consumes.
        """
        return origin.inverse() @ self

    def transform_points(self, points: np.ndarray) -> np.ndarray:
        """Map points, shape (..., 2) metres in this pose's frame, into the parent frame."""
        pts = np.asarray(points, dtype=np.float64)
        c, s = math.cos(self.theta), math.sin(self.theta)
        out = np.empty_like(pts)
        out[..., 0] = self.x + c * pts[..., 0] - s * pts[..., 1]
        out[..., 1] = self.y + s * pts[..., 0] + c * pts[..., 1]
        return out

    def distance_to(self, other: Pose) -> float:
        """Euclidean distance between the positions, metres."""
        return math.hypot(self.x - other.x, self.y - other.y)

    def angle_to(self, other: Pose) -> float:
        """Absolute heading difference, radians in [0, pi]."""
        return abs(wrap_angle(other.theta - self.theta))

    def to_list(self) -> list[float]:
        return [self.x, self.y, self.theta]

    def to_array(self) -> np.ndarray:
        """The pose as ndarray shape (3,), float64: x [m], y [m], theta [rad]."""
        return np.array([self.x, self.y, self.theta])

    @classmethod
    def from_sequence(cls, values) -> Pose:
        x, y, theta = values
        return cls(x, y, theta)

    def __str__(self) -> str:
        return f"({self.x:.3f} m, {self.y:.3f} m, {math.degrees(self.theta):.1f} deg)"


IDENTITY = Pose(0.0, 0.0, 0.0)
