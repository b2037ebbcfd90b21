"""Simulated sonars: the physics of one firing of a Polaroid-type ranging sonar, ray by ray.

The model. A Pioneer's sonar is a Polaroid 600-series electrostatic transducer (a piston of
19 mm radius) driven at about 50 kHz (a 7 mm wavelength), whose ranging board reports the
time of the first echo above a threshold; a reading is half the round trip.

- The cone. The ping leaves in a main lobe; ``rays`` rays spread evenly across it stand for
  it, each carrying the sector around it. Off the axis the lobe is weaker: the far-field
  amplitude of a circular piston, ``piston_lobe`` (2 J1(x) / x, x = ka sin(angle)), with ka
  set so that the lobe's first null is at half ``beam_width_rad``. An echo is heard when the
  two-way amplitude (the lobe where it left times the lobe where it came back; 1 on the
  axis) reaches ``detection_threshold``; the ranging board's gain grows with time to make up
  for the spreading of the sound, so the threshold does not depend on range. The nearest
  heard echo of any ray sets the reading.
- Surfaces (maps.SURFACES). A diffuse wall scatters sound back at any angle: the ray's
  distance. A smooth wall echoes straight back only when met within its critical angle of
  the normal; past it the wall is a mirror: the ray reflects and travels on, up to
  ``max_bounces`` reflections. When it meets a surface that echoes, the echo returns the way
  it came and the reading is the whole path (multipath: longer than the nearest wall). When
  the reflected ray comes back past the transducer itself (two smooth walls meeting in a
  corner are a retro-reflector), the echo reads half the round trip. A reflected ray passes
  by the transducer, not through it: it counts when it passes within the transducer's radius
  (``aperture_m``) plus the half-width of its ray's sector at that distance, so that a corner
  anywhere in the cone is caught by the ray nearest to it. A ray that never comes back reads
  nothing, and no echo anywhere in the cone reads max range.
- Noise and faults: Gaussian range noise (``sigma_m``), a firing that hears nothing at all
  (``dropout``), and cross-talk (``crosstalk``: the chance that a firing also hears the echo
  of a neighbour's ping, which reads as that neighbour's range when it is the nearer).

A reading is therefore never shorter than the nearest wall a ray of the beam meets (every
echo path starts with one of those distances), before noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from beliefbot.maps import SURFACES, Map, RobotGeometry, compose_poses
from beliefbot.maps.rays import cast_rays

from .bullet import p
from .errors import SimError
from .world import WORLD, Scene

#: the first zero of Bessel's J1: a piston's first null is where ka sin(angle) reaches it
_J1_FIRST_ZERO = 3.8317059702075125
#: nodes of the trapezoid rule over Bessel's integral (periodic: exact to 1e-15 for |x| < 10)
_J1_NODES = np.linspace(-math.pi, math.pi, 64, endpoint=False)
#: a reflected ray restarts this far along its new direction, off the wall it left [m]
_RESTART_M = 1e-7
#: maps with at most this many walls are traced by numpy against every wall at once; larger
#: ones by Bullet's rayTestBatch over its bounding-volume tree (a cost per ray nearly
#: independent of the walls, where numpy's grows with rays x walls: the two meet near 64 walls
#: for a ring's rays)
NUMPY_MAX_WALLS = 64


def bessel_j1(x: np.ndarray) -> np.ndarray:
    """Bessel's J1 of ``x`` (any shape, float64): J1(x) = 1/(2 pi) int cos(t - x sin t) dt."""
    x = np.asarray(x, dtype=np.float64)
    return np.cos(_J1_NODES - x[..., None] * np.sin(_J1_NODES)).mean(axis=-1)


def piston_lobe(off_axis_rad: np.ndarray, half_width_rad: float) -> np.ndarray:
    """One-way amplitude of a circular piston's main lobe (1 on the axis), same shape as
    ``off_axis_rad``: 2 J1(x) / x with x = ka sin(angle), ka putting the first null at
    ``half_width_rad``; 0 beyond it (the side lobes, 17.6 dB down one way, are left out).
    A lobe of no width is 1 on the axis only."""
    angle = np.abs(np.asarray(off_axis_rad, dtype=np.float64))
    if half_width_rad <= 0.0:
        return (angle == 0.0).astype(np.float64)
    x = _J1_FIRST_ZERO * np.sin(np.minimum(angle, half_width_rad)) / math.sin(half_width_rad)
    safe = np.where(x > 1e-12, x, 1.0)
    amplitude = np.where(x > 1e-12, 2.0 * bessel_j1(safe) / safe, 1.0)
    return np.where(angle < half_width_rad, np.maximum(amplitude, 0.0), 0.0)


@dataclass(frozen=True)
class SonarModel:
    """How one sonar firing turns into a range (the module's docstring has the physics).

    Every random draw comes from the caller's rng.

    beam_width_rad: full width of the main lobe, null to null; rays are spread evenly across it
      and the nearest heard echo wins (a Polaroid 600: about 30 degrees).
    rays: rays per sonar; 1 casts the centre ray only (then the beam width does not matter).
    sigma_m: standard deviation of the Gaussian noise added to a range with an echo [m].
    specular: smooth walls reflect as the map's surfaces say (mirror-wise past their critical
      angle); False: every wall echoes at any angle, as a diffuse one does.
    specular_rad: the critical angle of every smooth wall [rad], in place of the surface's
      own (maps.SURFACES); None: the surface's. Only with ``specular``.
    max_bounces: mirror reflections a ray is followed through before it is given up.
    detection_threshold: the least two-way lobe amplitude (1 on the axis) that is heard;
      0 hears every ray of the cone alike.
    aperture_m: radius of the transducer's face [m]: a reflected ray passing this close (plus
      its sector's half-width) comes back to it.
    crosstalk: probability that a firing also hears the echo of a neighbour's ping (the
      sonar next to it in ring order, either side).
    dropout: probability that a firing hears nothing at all and reads max range.
    fire_interval_s: time between two sonars of the ring firing (40 ms on a Pioneer), so a
      fresh set of n takes n times this.
    height_m: height of the sonars above the floor [m].

    The defaults are the gentle ring (``gentle()``): a 15 degree cone of 5 rays heard alike,
    2 cm noise, every wall echoing at any angle. ``realistic()`` is a Polaroid ring in the
    map's surfaces, ``ideal()`` reads the exact centre-ray distance; ``PRESETS`` names them.
    """

    beam_width_rad: float = math.radians(15.0)
    rays: int = 5
    sigma_m: float = 0.02
    specular: bool = False
    specular_rad: float | None = None
    max_bounces: int = 3
    detection_threshold: float = 0.0
    aperture_m: float = 0.019
    crosstalk: float = 0.0
    dropout: float = 0.0
    fire_interval_s: float = 0.040
    height_m: float = 0.25

    def __post_init__(self) -> None:
        checks = [
            ("beam_width_rad", 0.0 <= self.beam_width_rad < math.pi, "in [0, pi)"),
            ("rays", type(self.rays) is int and self.rays >= 1, "an integer >= 1"),
            ("sigma_m", self.sigma_m >= 0.0, ">= 0"),
            ("specular", isinstance(self.specular, bool), "True or False"),
            ("specular_rad", self.specular_rad is None or 0.0 < self.specular_rad <= math.pi / 2,
             "in (0, pi/2] or None"),
            ("specular_rad", self.specular_rad is None or self.specular,
             "None while specular is off (turn it on: sonar_specular=on)"),
            ("max_bounces", type(self.max_bounces) is int and self.max_bounces >= 0,
             "an integer >= 0"),
            ("detection_threshold", 0.0 <= self.detection_threshold <= 1.0, "in [0, 1]"),
            ("aperture_m", self.aperture_m >= 0.0, ">= 0"),
            ("crosstalk", 0.0 <= self.crosstalk <= 1.0, "in [0, 1]"),
            ("dropout", 0.0 <= self.dropout <= 1.0, "in [0, 1]"),
            ("fire_interval_s", self.fire_interval_s >= 0.0, ">= 0"),
            ("height_m", self.height_m > 0.0, "> 0"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise SimError(f"SonarModel.{name} = {getattr(self, name)!r}: expected {expected}")

    @classmethod
    def gentle(cls) -> SonarModel:
        """The default ring: 15 degrees, 5 rays heard alike, 2 cm, every wall echoing at any angle."""
        return cls()

    @classmethod
    def ideal(cls) -> SonarModel:
        """The centre ray's exact distance: no cone, no noise, no losses, any wall echoes."""
        return cls(rays=1, sigma_m=0.0)

    @classmethod
    def realistic(cls) -> SonarModel:
        """A Polaroid ring in the map's surfaces: a 30 degree lobe of 11 rays heard down to
        -30 dB two-way (out to 12.4 degrees off the axis), specular smooth walls with three
        bounces, 3 cm noise (a Polaroid ranges to about 1%), 2% of firings hearing nothing."""
        return cls(beam_width_rad=math.radians(30.0), rays=11, sigma_m=0.03, specular=True,
                   max_bounces=3, detection_threshold=0.03, dropout=0.02)

    def noiseless(self) -> SonarModel:
        """This model without its random part (noise, dropouts, cross-talk): the same physics,
        deterministic readings."""
        return replace(self, sigma_m=0.0, dropout=0.0, crosstalk=0.0)

    def ray_offsets(self) -> np.ndarray:
        """Headings of the rays relative to the sonar's axis: shape (rays,), radians."""
        if self.rays == 1:
            return np.zeros(1)
        return np.linspace(-self.beam_width_rad / 2, self.beam_width_rad / 2, self.rays)

    def sector_half_width_rad(self) -> float:
        """Half the angle between two neighbouring rays: the sector each ray stands for [rad]."""
        return 0.0 if self.rays == 1 else self.beam_width_rad / (2 * (self.rays - 1))


#: the presets a ``sim:`` URL names with ``sonar=``
PRESETS = {"realistic": SonarModel.realistic, "gentle": SonarModel.gentle,
           "ideal": SonarModel.ideal}


def _cos_critical(model: SonarModel, surface: str) -> float:
    """The cosine of a surface's critical angle under ``model``; -1 echoes at any angle."""
    critical = SURFACES[surface].critical_angle_rad
    if not model.specular or critical is None:
        return -1.0
    return math.cos(model.specular_rad if model.specular_rad is not None else critical)


class SonarRing:
    """One robot's sonar ring in one physics scene: fires sonars, returns their ranges.

    Built once per robot from its RobotGeometry (any number of sonars, in ring order), the
    SonarModel, the Map (its walls and what each is made of, ``Map.wall_surfaces``) and the
    Scene built from that map in physics client ``client``. Rays are traced exactly in 2D: by
    numpy against the map's walls when they are few (NUMPY_MAX_WALLS), else by rayTestBatch
    against the scene's wall bodies, which are grouped by surface.
    """

    def __init__(self, geometry: RobotGeometry, model: SonarModel, map: Map, scene: Scene,
                 client: int):
        self.geometry = geometry
        self.model = model
        self.client = client
        mounts = geometry.sonar_array()  # (n, 3)
        offsets = model.ray_offsets()
        n, r = len(mounts), len(offsets)
        #: robot_from_ray: per ray, its origin x, y [m] and heading [rad]; shape (n, r, 3)
        self.local = np.empty((n, r, 3))
        self.local[..., 0] = mounts[:, None, 0]
        self.local[..., 1] = mounts[:, None, 1]
        self.local[..., 2] = mounts[:, None, 2] + offsets[None, :]
        self._offsets = offsets
        #: one-way lobe amplitude of each ray where it leaves, shape (r,)
        self._lobe_out = piston_lobe(offsets, model.beam_width_rad / 2)
        walls = np.asarray(map.walls, dtype=np.float64).reshape(-1, 4)
        keep = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]) > 0.0
        self._numpy = int(keep.sum()) <= NUMPY_MAX_WALLS
        if self._numpy:
            self._walls = walls[keep]                                    # (W, 4) metres
            span = self._walls[:, 2:4] - self._walls[:, 0:2]
            length = np.hypot(span[:, 0], span[:, 1])
            self._wall_normal = np.stack([-span[:, 1], span[:, 0]], axis=1) / length[:, None]  # (W, 2) unit
            #: per wall, the cosine of its critical angle
            self._cos_critical = np.array([_cos_critical(model, name)
                                           for name, k in zip(map.wall_surfaces, keep) if k])
        else:
            #: per body id, the cosine of its walls' critical angle
            self._cos_critical = np.full(max(scene.bodies) + 1, -1.0)
            for body, name in zip(scene.walls, scene.surfaces, strict=True):
                self._cos_critical[body] = _cos_critical(model, name)

    def fire(self, x: float, y: float, theta: float, which: np.ndarray,
             rng: np.random.Generator) -> np.ndarray:
        """Ranges of sonars ``which`` (index array, shape (k,)) fired from robot pose (x, y,
        theta) [m, rad]: shape (k,), float64 metres in [min_range, max_range].

        Per sonar: the nearest heard echo (cross-talk may add a neighbour's); none, or a
        dropout, reads max_range; an echo gets Gaussian noise and is clipped to the limits.
        Draws, in order: cross-talk, dropouts, noise (each only when its knob is not 0).
        """
        geometry, model = self.geometry, self.model
        which = np.asarray(which, dtype=np.int64)
        k = len(which)
        if model.crosstalk > 0.0:
            hears = rng.random(k) < model.crosstalk
            side = np.where(rng.random(k) < 0.5, -1, 1)
            neighbours = (which + side)[hears] % geometry.n_sonars
            heard = self.nearest_echoes(x, y, theta, np.concatenate([which, neighbours]))
            nearest = heard[:k]
            nearest[hears] = np.minimum(nearest[hears], heard[k:])
        else:
            nearest = self.nearest_echoes(x, y, theta, which)
        echo = np.isfinite(nearest) & (nearest < geometry.max_range)
        if model.dropout > 0.0:
            echo &= rng.random(k) >= model.dropout
        out = np.full(k, geometry.max_range)
        if model.sigma_m > 0.0:
            nearest = nearest + model.sigma_m * rng.standard_normal(k)
        out[echo] = np.clip(nearest[echo], geometry.min_range, geometry.max_range)
        return out

    def nearest_echoes(self, x: float, y: float, theta: float, which: np.ndarray) -> np.ndarray:
        """The nearest heard echo of each sonar in ``which``, noiseless: shape (k,), metres, inf
        when nothing is heard within max_range."""
        model, max_range = self.model, self.geometry.max_range
        k, r = len(which), len(self._offsets)
        world_from_ray = compose_poses([[x, y, theta]], self.local[which].reshape(-1, 3))[0]
        transducer = world_from_ray[:, 0:2]                               # (k*r, 2)
        heading = world_from_ray[:, 2]
        direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)  # (k*r, 2) unit
        lobe_out = np.tile(self._lobe_out, k)
        best = np.full(k * r, np.inf)
        position = transducer.copy()
        path = np.zeros(k * r)                                            # travelled so far [m]
        alive = np.arange(k * r)
        for bounce in range(model.max_bounces + 1):
            # a direct echo is heard within max_range; a reflected ray may travel out and back
            reach = np.full(len(alive), max_range) if bounce == 0 else 2 * max_range - path[alive]
            cos_critical, t, hit_point, normal = self._cast(position[alive], direction[alive],
                                                            reach)
            d = direction[alive]
            if bounce > 0:
                t = self._home(alive, t, d, transducer, position, path, world_from_ray, lobe_out,
                               best)
            met = np.isfinite(t)
            cos_incidence = np.abs(normal[:, 0] * d[:, 0] + normal[:, 1] * d[:, 1])
            echoes = met & (cos_incidence >= cos_critical)
            total = path[alive] + t
            loud = lobe_out[alive] ** 2 >= model.detection_threshold
            heard = echoes & loud & (total < max_range)
            best[alive[heard]] = total[heard]
            mirror = met & ~echoes
            if bounce == model.max_bounces or not mirror.any():
                break
            on = alive[mirror]
            n, dm = normal[mirror], d[mirror]
            reflected = dm - 2 * (dm * n).sum(axis=1, keepdims=True) * n
            direction[on] = reflected
            position[on] = hit_point[mirror] + _RESTART_M * reflected
            path[on] += t[mirror] + _RESTART_M
            alive = on
        return best.reshape(k, r).min(axis=1)

    def _home(self, alive, t, d, transducer, position, path, world_from_ray, lobe_out, best):
        """Reflected rays that pass by their own transducer before meeting a wall (retro-
        reflection): each one's echo, when heard, goes into ``best`` [m] (half the round trip:
        the path so far and the straight way home). Returns ``t`` with those rays' distances set
        to inf: the sound came home and goes no further."""
        model = self.model
        home = transducer[alive] - position[alive]
        along = home[:, 0] * d[:, 0] + home[:, 1] * d[:, 1]
        miss = np.abs(home[:, 0] * d[:, 1] - home[:, 1] * d[:, 0])
        reach = model.aperture_m + math.tan(model.sector_half_width_rad()) * (path[alive] + along)
        returns = (along > 0.0) & (along < t) & (miss <= reach)
        if not returns.any():
            return t
        back = alive[returns]
        reading = (path[back] + np.hypot(home[returns, 0], home[returns, 1])) / 2
        axis = world_from_ray[back, 2] - self._offsets[back % len(self._offsets)]
        cos_in = -(d[returns, 0] * np.cos(axis) + d[returns, 1] * np.sin(axis))
        amplitude = lobe_out[back] * piston_lobe(np.arccos(np.clip(cos_in, -1.0, 1.0)),
                                                 model.beam_width_rad / 2)
        heard = (amplitude >= model.detection_threshold) & (reading < self.geometry.max_range)
        best[back[heard]] = reading[heard]
        return np.where(returns, np.inf, t)

    def _cast(self, origin: np.ndarray, direction: np.ndarray, length: np.ndarray):
        """The nearest wall along each ray: origins (N, 2), unit directions (N, 2), lengths (N,)
        [m]. Returns the cosines of the critical angles of the walls met (N,), distances (N,)
        [m] (inf: none within the length), hit points (N, 2) and unit wall normals (N, 2)."""
        if self._numpy:
            return self._cast_numpy(origin, direction, length)
        return self._cast_bullet(origin, direction, length)

    def _cast_numpy(self, origin, direction, length):
        t, wall = cast_rays(origin, direction, self._walls, length)
        wall = np.maximum(wall, 0)
        point = origin + np.where(np.isfinite(t), t, 0.0)[:, None] * direction
        return self._cos_critical[wall], t, point, self._wall_normal[wall]

    def _cast_bullet(self, origin, direction, length):
        height = self.model.height_m
        start = np.empty((len(origin), 3))
        start[:, 0:2] = origin
        start[:, 2] = height
        end = start.copy()
        end[:, 0:2] += length[:, None] * direction
        hits = p.rayTestBatch(start.tolist(), end.tolist(), collisionFilterMask=WORLD,
                              physicsClientId=self.client)
        body, _, fraction, point, normal = zip(*hits)
        body = np.array(body, dtype=np.int64)
        t = np.where(body >= 0, np.array(fraction) * length, np.inf)
        # a wall is vertical: its normal is horizontal and of unit length, as Bullet gives it
        point, normal = np.array(point)[:, 0:2], np.array(normal)[:, 0:2]
        return self._cos_critical[np.maximum(body, 0)], t, point, normal
