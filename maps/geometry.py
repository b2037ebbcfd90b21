"""The robot's geometry as data: its sonar mountings, its radius and its sonar range limits.

One table, used by the simulator, the expected-range table and the driver alike.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from .errors import MapError
from .pose import Pose


@dataclass(frozen=True)
class RobotGeometry:
    """A robot body as the estimator and the simulator see it.

    sonars: mounting poses in the robot frame (x forward, y left; metres, radians), in ring
    order. radius: the circle used to grow obstacles [m]. min_range, max_range: what a sonar
    can read [m]; no echo reads as max_range.
    """

    name: str
    sonars: tuple[Pose, ...]
    radius: float
    min_range: float
    max_range: float

    @property
    def n_sonars(self) -> int:
        return len(self.sonars)

    def sonar_array(self) -> np.ndarray:
        """Mountings as ndarray shape (n_sonars, 3), float64: x [m], y [m], heading [rad]."""
        return np.array([s.to_list() for s in self.sonars], dtype=np.float64)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "sonars": [[round(v, 9) for v in s.to_list()] for s in self.sonars],
            "radius": self.radius,
            "min_range": self.min_range,
            "max_range": self.max_range,
        }

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "geometry") -> RobotGeometry:
        try:
            return cls(
                name=str(data["name"]),
                sonars=tuple(Pose.from_sequence(s) for s in data["sonars"]),
                radius=float(data["radius"]),
                min_range=float(data["min_range"]),
                max_range=float(data["max_range"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise MapError(f"{source}: not a robot geometry ({exc!r}); expected name, sonars "
                           "[[x, y, theta], ...], radius, min_range, max_range") from None

    def content_hash(self) -> str:
        """A hex digest of the geometry's numbers (not its name)."""
        body = self.to_dict()
        body.pop("name")
        return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]

    def same_as(self, other: RobotGeometry, tol: float = 1e-6) -> bool:
        """True when the numbers agree within ``tol`` (metres and radians)."""
        if self.n_sonars != other.n_sonars:
            return False
        a = np.r_[self.sonar_array().ravel(), self.radius, self.min_range, self.max_range]
        b = np.r_[other.sonar_array().ravel(), other.radius, other.min_range, other.max_range]
        return bool(np.allclose(a, b, atol=tol, rtol=0.0))


# ARIA params/p3dx.p SonarUnit 0-7 (x mm, y mm, heading deg), from reference/pioneer.md.
_P3DX_FRONT_RING_MM_DEG = (
    (69, 136, 90),
    (114, 119, 50),
    (148, 78, 30),
    (166, 27, 10),
    (166, -27, -10),
    (148, -78, -30),
    (114, -119, -50),
    (69, -136, -90),
)

PIONEER_3DX = RobotGeometry(
    name="pioneer-3dx",
    sonars=tuple(Pose(x / 1000.0, y / 1000.0, math.radians(h)) for x, y, h in _P3DX_FRONT_RING_MM_DEG),
    radius=0.250,
    min_range=0.10,
    max_range=5.0,
)
