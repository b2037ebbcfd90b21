"""Odometry from wheel motion, with the systematic and random errors of real encoders."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from beliefbot.maps import Pose, wrap_angle

from .errors import SimError


@dataclass(frozen=True)
class OdometryModel:
    """How the dead-reckoned pose parts from the true one. Distances [m], angles [rad].

    The encoders see the wheels' motion: the body's forward distance d and rotation a in each
    physics step (sliding sideways along a wall is not seen). Odometry then integrates

        d_odo = distance_scale * d
                + N(0, sigma_distance_per_m**2 * |d| + sigma_distance_per_rad**2 * |a|)
        a_odo = rotation_scale * a + heading_drift_per_m * d
                + N(0, sigma_rotation_per_rad**2 * |a| + sigma_rotation_per_m**2 * |d|)

    so random errors grow with the square root of the distance or angle (whatever the step
    size) and systematic ones in proportion to it.

    distance_scale: odometry distance per true distance (wheel radius error); 1 is exact.
    rotation_scale: odometry rotation per true rotation (wheel base error); 1 is exact.
    heading_drift_per_m: heading error per metre driven (unequal wheels) [rad/m].
    sigma_distance_per_m: random distance error [m per sqrt(m)].
    sigma_rotation_per_rad: random rotation error [rad per sqrt(rad)].
    sigma_rotation_per_m: random heading error from driving [rad per sqrt(m)].
    sigma_distance_per_rad: random distance error from turning, the rotation-to-translation
      coupling [m per sqrt(rad)].

    The default drifts like a well-kept Pioneer on a hard floor: about 1% in distance and 2%
    in rotation, a few centimetres and degrees over a room's width. ``perfect()`` has none.
    """

    distance_scale: float = 1.01
    rotation_scale: float = 0.98
    heading_drift_per_m: float = 0.005
    sigma_distance_per_m: float = 0.01
    sigma_rotation_per_rad: float = 0.02
    sigma_rotation_per_m: float = 0.005
    sigma_distance_per_rad: float = 0.005

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise SimError(f"OdometryModel.{f.name} = {value!r}: expected a finite number")
            if f.name.startswith("sigma_") and value < 0:
                raise SimError(f"OdometryModel.{f.name} = {value!r}: expected >= 0")
            if f.name.endswith("_scale") and value <= 0:
                raise SimError(f"OdometryModel.{f.name} = {value!r}: expected > 0")

    @classmethod
    def perfect(cls) -> OdometryModel:
        """Odometry that follows the wheels exactly."""
        return cls(1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def noisy(self) -> bool:
        return any(getattr(self, f.name) > 0 for f in fields(self) if f.name.startswith("sigma_"))


class Odometer:
    """Integrates wheel motion into a pose in the odometry frame, with OdometryModel's errors."""

    def __init__(self, model: OdometryModel, rng: np.random.Generator):
        self.model = model
        self.rng = rng
        self.x = self.y = self.theta = 0.0

    def reset(self) -> None:
        """Back to (0, 0, 0)."""
        self.x = self.y = self.theta = 0.0

    def pose(self) -> Pose:
        return Pose(self.x, self.y, self.theta)

    def integrate(self, distance_m: float, rotation_rad: float) -> None:
        """Add one step of true wheel motion: forward distance [m], rotation [rad]."""
        m = self.model
        d = m.distance_scale * distance_m
        a = m.rotation_scale * rotation_rad + m.heading_drift_per_m * distance_m
        if m.noisy:
            ad, aa = abs(distance_m), abs(rotation_rad)
            nd, na = self.rng.standard_normal(2)
            sd = math.sqrt(m.sigma_distance_per_m ** 2 * ad + m.sigma_distance_per_rad ** 2 * aa)
            sa = math.sqrt(m.sigma_rotation_per_rad ** 2 * aa + m.sigma_rotation_per_m ** 2 * ad)
            d += nd * sd
            a += na * sa
        mid = self.theta + a / 2
        self.x += d * math.cos(mid)
        self.y += d * math.sin(mid)
        self.theta = wrap_angle(self.theta + a)
