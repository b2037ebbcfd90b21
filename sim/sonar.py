"""Simulated sonars: a cone of rays per sonar, the nearest echo, noise, specular loss, dropouts."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import RobotGeometry, compose_poses

from .errors import SimError


@dataclass(frozen=True)
class SonarModel:
    """How one sonar firing turns into a range. Every knob is seeded through the caller's rng.

    beam_width_rad: full horizontal width of the cone; rays are spread evenly across it and the
      nearest echo wins (real sonars: 15-30 degrees).
    rays: rays per sonar; 1 casts the centre ray only (then the beam width does not matter).
    sigma_m: standard deviation of the Gaussian noise added to a range with an echo [m].
    specular_rad: a ray meeting a wall further than this from the wall's normal gets no echo
      (specular reflection; real sonars: roughly 22-45 degrees); None turns this off.
    dropout: probability that a firing hears nothing at all and reads max range.
    fire_interval_s: time between two sonars of the ring firing (40 ms on a Pioneer), so a
      fresh set of n takes n times this.
    height_m: height of the sonars above the floor [m].

    The default is a gentle ring: a 15 degree cone of 5 rays and 2 cm noise, without specular
    loss or dropouts. ``realistic()`` is closer to a real ring, ``ideal()`` reads the exact
    centre-ray distance.
    """

    beam_width_rad: float = math.radians(15.0)
    rays: int = 5
    sigma_m: float = 0.02
    specular_rad: float | None = None
    dropout: float = 0.0
    fire_interval_s: float = 0.040
    height_m: float = 0.25

    def __post_init__(self) -> None:
        checks = [
            ("beam_width_rad", 0.0 <= self.beam_width_rad < math.pi, "in [0, pi)"),
            ("rays", type(self.rays) is int and self.rays >= 1, "an integer >= 1"),
            ("sigma_m", self.sigma_m >= 0.0, ">= 0"),
            ("specular_rad", self.specular_rad is None or 0.0 < self.specular_rad <= math.pi / 2,
             "in (0, pi/2] or None"),
            ("dropout", 0.0 <= self.dropout <= 1.0, "in [0, 1]"),
            ("fire_interval_s", self.fire_interval_s >= 0.0, ">= 0"),
            ("height_m", self.height_m > 0.0, "> 0"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise SimError(f"SonarModel.{name} = {getattr(self, name)!r}: expected {expected}")

    @classmethod
    def ideal(cls) -> SonarModel:
        """The centre ray's exact distance: no cone, no noise, no losses."""
        return cls(rays=1, sigma_m=0.0)

    @classmethod
    def realistic(cls) -> SonarModel:
        """A harsher ring, like a real Pioneer's: wide cone, specular loss past 40 deg, dropouts."""
        return cls(beam_width_rad=math.radians(25.0), rays=7, sigma_m=0.03,
                   specular_rad=math.radians(40.0), dropout=0.02)

    def ray_offsets(self) -> np.ndarray:
        """Headings of the rays relative to the sonar's axis: shape (rays,), radians."""
        if self.rays == 1:
            return np.zeros(1)
        return np.linspace(-self.beam_width_rad / 2, self.beam_width_rad / 2, self.rays)


class SonarRing:
    """The ray batches of one robot's sonar ring, and what their hits read.

    Built once per robot: the rays of each sonar in the robot frame. ``rays(pose_xyt, which)``
    gives the batch for rayTestBatch; ``readings(...)`` turns its results into ranges.
    """

    def __init__(self, geometry: RobotGeometry, model: SonarModel):
        self.geometry = geometry
        self.model = model
        mounts = geometry.sonar_array()  # (n, 3)
        offsets = model.ray_offsets()
        n, r = len(mounts), len(offsets)
        #: robot_from_ray: per ray, its origin x, y [m] and heading [rad]; shape (n, r, 3)
        self.local = np.empty((n, r, 3))
        self.local[..., 0] = mounts[:, None, 0]
        self.local[..., 1] = mounts[:, None, 1]
        self.local[..., 2] = mounts[:, None, 2] + offsets[None, :]

    def rays(self, x: float, y: float, theta: float,
             which: np.ndarray) -> tuple[list, list, np.ndarray]:
        """The rays of sonars ``which`` (index array) from robot pose (x, y, theta).

        Returns (from, to, directions): lists of [x, y, z] for rayTestBatch, and the unit
        directions, shape (len(which) * rays, 2).
        """
        world_from_ray = compose_poses([[x, y, theta]], self.local[which].reshape(-1, 3))[0]
        origin = np.empty((len(world_from_ray), 3))
        origin[:, 0:2] = world_from_ray[:, 0:2]
        origin[:, 2] = self.model.height_m
        heading = world_from_ray[:, 2]
        direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        end = origin.copy()
        end[:, 0:2] += self.geometry.max_range * direction
        return origin.tolist(), end.tolist(), direction

    def readings(self, hits: tuple, direction: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Ranges from rayTestBatch results for len(hits) / rays sonars: shape (k,), float64 m.

        Per sonar: the nearest ray with an echo (specular rays have none); no echo or a dropout
        reads max_range; an echo gets Gaussian noise and is clipped to [min_range, max_range].
        """
        geometry, model = self.geometry, self.model
        fraction = np.array([h[2] if h[0] >= 0 else np.inf for h in hits])
        dist = fraction * geometry.max_range
        if model.specular_rad is not None:
            normal = np.array([h[4][:2] for h in hits])
            cos_incidence = -(normal * direction).sum(axis=1)
            dist[cos_incidence < math.cos(model.specular_rad)] = np.inf
        nearest = dist.reshape(-1, model.rays).min(axis=1)
        echo = np.isfinite(nearest) & (nearest < geometry.max_range)
        if model.dropout > 0.0:
            echo &= rng.random(len(nearest)) >= model.dropout
        out = np.full(len(nearest), geometry.max_range)
        if model.sigma_m > 0.0:
            nearest = nearest + model.sigma_m * rng.standard_normal(len(nearest))
        out[echo] = np.clip(nearest[echo], geometry.min_range, geometry.max_range)
        return out
