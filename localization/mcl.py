"""Monte Carlo localization: a particle filter on the grid filter's motion and sonar models.

The algorithm is amcl's, as published (Thrun, Burgard and Fox, Probabilistic Robotics,
Tables 4.3, 4.4 and 8.2; Fox 2003 for KLD sampling), but for how a lost robot is found:

    predict:  every particle moves by the odometry delta in its own frame, with Gaussian noise
              of MotionModel.sigmas(delta) (isotropic sigma_xy on the translation, sigma_theta
              on the heading), and with MotionModel.jump_probability it lands at a uniformly
              random occupiable pose instead: the grid's motion model, sampled. A particle that
              lands where the robot cannot be gets weight 0 (the grid loses that mass too).
    correct:  w *= Pr(o | particle), the product over sonars of the sensor model's 256-bin
              table at the quantised range cast from the particle's exact pose (not its cell)
              and the quantised reading: the very numbers the grid uses at its cell centres.
    resample: low-variance, only when the effective sample size 1 / sum w^2 falls below
              ``resample_ess`` of the count; a share p_lost of the new particles is drawn from
              the scouts (so a kidnapped robot is found again; a lost filter's weights are
              uneven, so it resamples). p_lost is the posterior that the filter has lost the
              robot, and the scouts a small particle filter of that hypothesis, partly
              redrawn each update from the reading's likelihood (see ``_recovery``), in place
              of the book's augmented MCL (Table 8.3).
              The new count is KLD-adaptive: enough particles that the
              Kullback-Leibler distance between the sample and the posterior stays below
              ``kld_epsilon`` with probability 1 - delta, over bins of kld_bin_m x kld_bin_m x
              kld_bin_rad, between ``min_particles`` and ``max_particles``.

Particles live in arrays (x, y, theta, weight), never objects; all randomness comes from the
injected Generator, so the same seed and the same readings give the same particles. Rays are
cast by ranges.py's bucket walk, from a numba kernel here that fuses casting, quantising and
the table look-ups (``backend="numba"``); ``backend="numpy"`` does the same with
``ranges_at_poses`` and numpy indexing, as the reference the fast one is held to.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numba
import numpy as np

from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry, wrap_angles

from .errors import LocalizationError
from .estimate import NEIGHBOURHOOD_M, NEIGHBOURHOOD_RAD, PoseEstimate, weighted_pose_stats
from .filter import DEGENERATE_EVIDENCE, LAB_MOTION, Correction, PoseSpread
from .metrics import NEAR_M, NEAR_RAD, Quality
from .motion import MotionModel
from .ranges import WallBuckets, ranges_at_poses, walk_ray
from .sensor import FACTOR_FLOOR, LAB_SENSOR, SensorModel, quantize_ranges, reading_factors

BACKENDS = ("numba", "numpy")
#: the free-space raster's finest resolution [m]; coarser on maps so large it would pass 4M points
_FREE_RES_M = 0.02
_FREE_MAX_POINTS = 4_000_000
# rejection sampling of free poses gives up after this many rounds (the free share is checked)
_SAMPLE_ROUNDS = 200
# the mode of the particles is refined by this many mean-shift steps over its neighbourhood
_MEAN_SHIFT_STEPS = 3
# and started from this many of the heaviest bins
_MODE_CANDIDATES = 8
#: the share of the scouts drawn afresh each update (the robot may be lost just now; ``_fresh_scouts``)
_SCOUT_RESEED = 0.2
#: MclConfig's fields that count (positive integers)
_COUNTS = ("min_particles", "max_particles", "lost_samples", "scout_candidates")
#: MclConfig fields of earlier versions, accepted in a log's header and ignored
_RETIRED_FIELDS = ("alpha_slow", "alpha_fast")


@dataclass(frozen=True)
class MclConfig:
    """The particle filter's own settings (the models are the grid's).

    min_particles, max_particles: bounds of the KLD-adaptive count; equal bounds give a fixed
        count. The filter starts (reset_uniform, set_pose) with max_particles.
    kld_epsilon: the bound on the KL distance between the sample and the posterior.
    kld_z: the upper 1 - delta quantile of the standard normal (2.326: delta = 0.01, amcl's).
    kld_bin_m, kld_bin_rad: the histogram bins over which KLD counts occupied bins [m, rad].
    resample_ess: resample when the effective sample size falls below this share of the count.
    lost_prior: the chance per update that the filter loses the robot (a kidnapping, a slip
        the odometry did not see): the prior of the lost hypothesis (``_recovery``), in (0, 1).
    lost_samples: the scouts: how many particles track the lost hypothesis.
    scout_candidates: each scout drawn afresh is picked, by the reading's likelihood, from this
        many uniformly drawn poses (1: uniform; ``_fresh_scouts``).
    """

    min_particles: int = 500
    max_particles: int = 5000
    kld_epsilon: float = 0.01
    kld_z: float = 2.326
    kld_bin_m: float = 0.5
    kld_bin_rad: float = math.radians(10.0)
    resample_ess: float = 0.5
    lost_prior: float = 0.002
    lost_samples: int = 500
    scout_candidates: int = 50

    def __post_init__(self) -> None:
        for name in _COUNTS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise LocalizationError(f"particle filter: {name}={v!r}; expected a positive integer")
            object.__setattr__(self, name, int(v))
        if self.min_particles > self.max_particles:
            raise LocalizationError(f"particle filter: min_particles={self.min_particles} is above "
                                    f"max_particles={self.max_particles}")
        for f in fields(self):
            if f.name in _COUNTS:
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise LocalizationError(f"particle filter: {f.name}={v!r}; expected a positive number")
            object.__setattr__(self, f.name, float(v))
        if not (self.resample_ess <= 1.0 and self.lost_prior < 1.0):
            raise LocalizationError("particle filter: expected resample_ess <= 1 and lost_prior < 1")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data, *, source: str = "particle filter") -> MclConfig:
        if not isinstance(data, dict):
            raise LocalizationError(f"{source}: expected an object of particle filter settings")
        known = {f.name for f in fields(cls)}
        # logs written before the lost hypothesis name augmented MCL's averages; read, unused
        data = {k: v for k, v in data.items() if k not in _RETIRED_FIELDS}
        unknown = sorted(set(data) - known)
        if unknown:
            raise LocalizationError(f"{source}: unknown field '{unknown[0]}'; expected some of {sorted(known)}")
        return cls(**data)


# -- the pieces, as pure functions ----------------------------------------------------------

def low_variance_indices(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Probabilistic Robotics Table 4.4: n indices drawn by one random offset and n equal strides.

    weights: ndarray (M,) >= 0, summing to 1. Returns int64 (n,), sorted; index m appears
    floor or ceil of n * weights[m] times.
    """
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0  # rounding must not leave the last stride past the end
    u = (rng.uniform(0.0, 1.0 / n) + np.arange(n) / n)
    return np.minimum(np.searchsorted(cumulative, u, side="right"), len(weights) - 1)


def kld_count(k: np.ndarray | int, epsilon: float, z: float) -> np.ndarray:
    """Fox 2003, eq. 12: particles needed for k occupied bins (Wilson-Hilferty chi-square).

    n = (k - 1) / (2 epsilon) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z)^3, and 1 for
    k <= 1. Returns float64, the shape of k.
    """
    k = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    a = 2.0 / (9.0 * km1)
    n = km1 / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k > 1.0, n, 1.0)


def kld_bin_keys(x: np.ndarray, y: np.ndarray, theta: np.ndarray, bin_m: float,
                 bin_rad: float) -> np.ndarray:
    """One int64 key per particle naming its (x, y, theta) histogram bin."""
    bx = np.floor(x / bin_m).astype(np.int64)
    by = np.floor(y / bin_m).astype(np.int64)
    nth = max(1, math.ceil(2 * math.pi / bin_rad))
    bt = np.minimum(np.floor((theta + math.pi) / bin_rad).astype(np.int64), nth - 1)
    # x and y bins of any map under 1e6 bins a side fit 21 bits each
    return ((bx + (1 << 20)) << 32) | ((by + (1 << 20)) << 11) | bt


def adaptive_count(x: np.ndarray, y: np.ndarray, theta: np.ndarray, config: MclConfig) -> int:
    """KLD sampling's count for a sample (x, y, theta), drawn in random order: the smallest n
    in [min, max] such that n >= kld_count(bins occupied by the first n), else the max."""
    n_max = min(len(x), config.max_particles)
    keys = kld_bin_keys(x[:n_max], y[:n_max], theta[:n_max], config.kld_bin_m, config.kld_bin_rad)
    first = np.zeros(n_max, dtype=bool)
    first[np.unique(keys, return_index=True)[1]] = True
    k = np.cumsum(first)  # occupied bins among the first n, for n = 1..n_max
    n = np.arange(1, n_max + 1)
    ok = (n >= kld_count(k, config.kld_epsilon, config.kld_z)) & (n >= config.min_particles)
    hit = np.flatnonzero(ok)
    return int(n[hit[0]]) if len(hit) else config.max_particles


def near_pose(x: np.ndarray, y: np.ndarray, theta: np.ndarray, centre: Pose, radius_m: float,
              radius_rad: float) -> np.ndarray:
    """Which poses (arrays (n,), metres and radians) lie within radius_m of ``centre`` in x
    and in y and within radius_rad of its heading: bool ndarray (n,)."""
    return ((np.abs(x - centre.x) <= radius_m) & (np.abs(y - centre.y) <= radius_m)
            & (np.abs(wrap_angles(theta - centre.theta)) <= radius_rad))


def sample_motion(x: np.ndarray, y: np.ndarray, theta: np.ndarray, delta: Pose, motion: MotionModel,
                  rng: np.random.Generator,
                  sigmas: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move particles (n,) by the odometry ``delta`` with the motion model's noise (no jumps),
    or with ``sigmas`` = (sigma_xy [m], sigma_theta [rad]) if given.

    Each particle's world displacement is the delta's translation rotated by its own heading,
    plus N(0, sigma_xy^2) on x and y; its heading turns by delta.theta plus N(0, sigma_theta^2):
    the same mean and spread as the grid's kernels (motion.py). Returns new arrays.
    """
    sigma_xy, sigma_theta = motion.sigmas(delta) if sigmas is None else sigmas
    noise = rng.standard_normal((3, len(x)))
    c, s = np.cos(theta), np.sin(theta)
    nx = x + c * delta.x - s * delta.y + sigma_xy * noise[0]
    ny = y + s * delta.x + c * delta.y + sigma_xy * noise[1]
    nt = wrap_angles(theta + delta.theta + sigma_theta * noise[2])
    return nx, ny, nt


# -- the ray-casting kernel -------------------------------------------------------------------

@numba.njit(parallel=True, cache=True)
def _cast_and_weigh(x, y, theta, sonars, walls, gx0, gy0, cell, gnx, gny, starts, ids, rmin, rmax,
                    factors, bins, lik):
    """For each particle p: cast every sonar from its exact pose, quantise, look up the factors.

    x, y, theta (n,) float64; sonars (n_sonars, 3) mountings; factors (n_sonars, 256). Writes
    bins[p, i] (uint8, the quantised nominal range, as quantize_ranges) and lik[p] = prod_i
    factors[i, bins[p, i]].
    """
    step = rmax / 255.0
    ns = sonars.shape[0]
    for p in numba.prange(x.shape[0]):
        c, s = math.cos(theta[p]), math.sin(theta[p])
        value = 1.0
        for i in range(ns):
            ox = x[p] + c * sonars[i, 0] - s * sonars[i, 1]
            oy = y[p] + s * sonars[i, 0] + c * sonars[i, 1]
            a = theta[p] + sonars[i, 2]
            t = walk_ray(ox, oy, math.cos(a), math.sin(a), walls, gx0, gy0, cell, gnx, gny, starts, ids, rmax)
            r = min(max(t, rmin), rmax)
            q = np.uint8(np.rint(r / step))
            bins[p, i] = q
            value *= factors[i, q]
        lik[p] = value


@dataclass(frozen=True, eq=False)
class Weighed:
    """Particles as one reading weighed them: x, y [m], theta [rad], likelihood (n,) float64,
    Pr(o | particle) relative to a perfect match, in [0, 1]."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    likelihood: np.ndarray


class FreeSpace:
    """Where the robot's centre may be: a fine raster of ``Map.blocked`` at radius, read at the
    nearest raster point (the grid filter's rule at its cell centres, on a finer lattice)."""

    def __init__(self, map: Map, radius_m: float):
        xmin, ymin, xmax, ymax = map.bounds
        res = max(_FREE_RES_M, math.sqrt((xmax - xmin) * (ymax - ymin) / _FREE_MAX_POINTS))
        self.origin = (xmin, ymin)
        self.res = res
        self.bounds = map.bounds
        self.xs = xmin + (np.arange(max(1, round((xmax - xmin) / res))) + 0.5) * res
        self.ys = ymin + (np.arange(max(1, round((ymax - ymin) / res))) + 0.5) * res
        self.free = ~map.blocked(self.xs, self.ys, radius_m)
        self.share = float(self.free.mean())

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """bool, the shape of x: True where a particle's position is free."""
        xmin, ymin, xmax, ymax = self.bounds
        inside = (x > xmin) & (x < xmax) & (y > ymin) & (y < ymax)
        ix = np.clip(((x - xmin) / self.res).astype(np.int64), 0, len(self.xs) - 1)
        iy = np.clip(((y - ymin) / self.res).astype(np.int64), 0, len(self.ys) - 1)
        return inside & self.free[ix, iy]

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n poses uniform over the free space and headings: (x, y, theta) ndarrays (n,)."""
        xmin, ymin, xmax, ymax = self.bounds
        xs, ys = [], []
        got = 0
        for _ in range(_SAMPLE_ROUNDS):
            m = int((n - got) / max(self.share, 1e-3) * 1.2) + 16
            cx, cy = rng.uniform(xmin, xmax, m), rng.uniform(ymin, ymax, m)
            ok = self.contains(cx, cy)
            xs.append(cx[ok])
            ys.append(cy[ok])
            got += int(ok.sum())
            if got >= n:
                break
        x, y = np.concatenate(xs)[:n], np.concatenate(ys)[:n]
        if len(x) < n:
            raise LocalizationError("particle filter: the map has (almost) no room for the robot")
        return x, y, rng.uniform(-math.pi, math.pi, n)


class ParticleFilter:
    """Monte Carlo localization in ``map``, with the grid filter's interface.

    geometry: the robot's sonars and radius. motion, sensor: the models, the grid filter's by
    default. rng: the Generator every random draw comes from. config: MclConfig.
    backend: "numba" (the fused kernel) or "numpy" (the reference). Particles: ``x``, ``y``,
    ``theta`` (n,) float64 [m, m, rad], ``weights`` (n,) float64 summing to 1.
    """

    def __init__(self, map: Map, geometry: RobotGeometry = PIONEER_3DX, *, rng: np.random.Generator,
                 motion: MotionModel = LAB_MOTION, sensor: SensorModel = LAB_SENSOR,
                 config: MclConfig = MclConfig(), backend: str = "numba"):
        if backend not in BACKENDS:
            raise LocalizationError(f"particle filter backend {backend!r}; expected one of {', '.join(BACKENDS)}")
        if not isinstance(rng, np.random.Generator):
            raise LocalizationError(f"rng {rng!r}: expected a numpy.random.Generator")
        if not isinstance(motion, MotionModel):
            raise LocalizationError(f"motion model {motion!r}; expected a MotionModel")
        if not isinstance(sensor, SensorModel):
            raise LocalizationError(f"sensor model {sensor!r}; expected a SensorModel")
        if not isinstance(config, MclConfig):
            raise LocalizationError(f"particle filter settings {config!r}; expected an MclConfig")
        sensor.check_sonars(geometry.n_sonars, source=f"sensor model {sensor.model}")
        self.map = map
        self.geometry = geometry
        self.motion = motion
        self.sensor = sensor
        self.config = config
        self.backend = backend
        self.rng = rng
        self._max_range = float(geometry.max_range)
        self._log_lut = sensor.log_lut(geometry.n_sonars, self._max_range)
        #: the model's learning state, if it learns while the filter runs (adaptive.py)
        self.learner = sensor.learner(geometry.n_sonars, self._max_range)
        self._sonars = np.ascontiguousarray(geometry.sonar_array())
        self._walls = np.ascontiguousarray(map.walls, dtype=np.float64)
        self._buckets = WallBuckets.build(self._walls, map.bounds, self._max_range)
        self.free_space = FreeSpace(map, geometry.radius)
        if self.free_space.share == 0.0:
            raise LocalizationError(f"map {map.name!r}: no place can hold the robot")
        n_theta_bins = max(1, math.ceil(2 * math.pi / config.kld_bin_rad))
        self._n_bins = max(1, self._occupiable_bins()) * n_theta_bins
        self.last_correction: Correction | None = None
        #: the particles the last reading weighed (before any resampling) and their likelihoods
        self.weighed: Weighed | None = None
        #: the posterior that the filter has lost the robot (see _recovery)
        self._reset_recovery()
        #: updates that resampled, and the particles drawn from the scouts in all, since the start
        self.resamples = 0
        self.injected = 0
        self._lost = 0.0
        self._estimate: PoseEstimate | None = None
        self.reset_uniform()

    def _reset_recovery(self) -> None:
        self.p_lost = 0.0
        self.scouts = self.free_space.sample(self.config.lost_samples, self.rng)
        self._scout_weights = np.full(self.config.lost_samples, 1.0 / self.config.lost_samples)

    def _occupiable_bins(self) -> int:
        f = self.free_space
        gx, gy = np.meshgrid(f.xs, f.ys, indexing="ij")
        keys = np.floor(gx[f.free] / self.config.kld_bin_m) * 1e6 + np.floor(gy[f.free] / self.config.kld_bin_m)
        return len(np.unique(keys))

    # -- state ---------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """The number of particles now."""
        return len(self.x)

    def _set(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, weights: np.ndarray) -> None:
        self.x, self.y, self.theta, self.weights = x, y, theta, weights
        self._estimate = None

    def reset_uniform(self) -> None:
        """Forget everything: max_particles uniform over the free space, equal weights."""
        n = self.config.max_particles
        self._set(*self.free_space.sample(n, self.rng), np.full(n, 1.0 / n))
        self._reset_recovery()
        self.weighed = None
        self._lost = 0.0

    def set_pose(self, pose: Pose, spread: PoseSpread | tuple[float, float] = PoseSpread()) -> None:
        """Believe the robot is near ``pose``: max_particles from a Gaussian of ``spread``; those
        that fall where the robot cannot be get weight 0 (an error if all do)."""
        if not isinstance(spread, PoseSpread):
            spread = PoseSpread(*spread)
        sxy, sth = float(spread.sigma_xy_m), float(spread.sigma_theta_rad)
        if not (math.isfinite(sxy) and math.isfinite(sth) and sxy >= 0 and sth >= 0):
            raise LocalizationError(f"pose spread {spread}: expected finite non-negative sigmas")
        xmin, ymin, xmax, ymax = self.map.bounds
        if not (xmin <= pose.x <= xmax and ymin <= pose.y <= ymax):
            raise LocalizationError(f"pose {pose} is outside the map's bounds {self.map.bounds}")
        n = self.config.max_particles
        noise = self.rng.standard_normal((3, n))
        x, y = pose.x + sxy * noise[0], pose.y + sxy * noise[1]
        theta = wrap_angles(pose.theta + sth * noise[2])
        ok = self.free_space.contains(x, y)
        if not ok.any():
            raise LocalizationError(f"pose {pose} with spread {spread}: the robot cannot be there")
        self._set(x, y, theta, ok / ok.sum())
        self._reset_recovery()
        self.weighed = None
        self._lost = 0.0

    def set_particles(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                      weights: np.ndarray | None = None) -> None:
        """Replace the particles: x, y [m], theta [rad] ndarrays (n,); weights (n,) >= 0, not
        all zero (equal if None), normalised here. Particles are not checked against the map."""
        x, y, theta = (np.array(a, dtype=np.float64).ravel() for a in (x, y, theta))
        w = np.full(len(x), 1.0) if weights is None else np.array(weights, dtype=np.float64).ravel()
        if not (len(x) == len(y) == len(theta) == len(w) >= 1):
            raise LocalizationError("particles: expected x, y, theta and weights of one length >= 1")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(theta))):
            raise LocalizationError("particles: expected finite poses")
        if not (np.all(np.isfinite(w)) and w.min() >= 0 and w.sum() > 0):
            raise LocalizationError("particles: expected finite weights >= 0, not all zero")
        self._set(x, y, wrap_angles(theta), w / w.sum())
        self.weighed = None
        self._lost = 0.0

    # -- the update ----------------------------------------------------------------------

    def predict(self, delta: Pose) -> None:
        """Move every particle by the odometry ``delta`` (``new_odom.relative_to(old_odom)``)."""
        if not all(math.isfinite(v) for v in delta):
            raise LocalizationError(f"odometry delta {delta} is not finite")
        self._move(delta, None)

    def predict_gap(self, most: tuple[float, float]) -> None:
        """Spread the particles by a motion nobody saw, between none and ``most`` = (forward
        [m], turn [rad]) (a lost link; MotionModel.gap_motion), as the grid filter does."""
        mean, sigma_xy, sigma_theta = self.motion.gap_motion(most)
        self._move(mean, (sigma_xy, sigma_theta))

    def _move(self, delta: Pose, sigmas: tuple[float, float] | None) -> None:
        self.scouts = sample_motion(*self.scouts, delta, self.motion, self.rng, sigmas)
        x, y, theta = sample_motion(self.x, self.y, self.theta, delta, self.motion, self.rng, sigmas)
        jump = self.rng.random(self.n) < self.motion.jump_probability
        if jump.any():
            x[jump], y[jump], theta[jump] = self.free_space.sample(int(jump.sum()), self.rng)
        w = self.weights * self.free_space.contains(x, y)
        kept = float(w.sum())
        self._lost = 1.0 - kept
        if not kept > 0.0:  # every particle moved into a wall: start over, as the grid does
            self.reset_uniform()
            self._lost = 1.0
            return
        self._set(x, y, theta, w / kept)

    def cast_and_weigh(self, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal range bins and likelihood factors of the particles for ``factors``
        (n_sonars, 256) (``reading_factors``): bins (n, n_sonars) uint8, lik (n,) float64."""
        return self._weigh_poses(self.x, self.y, self.theta, factors)

    def _weigh_poses(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                     factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.backend == "numpy":
            poses = np.stack([x, y, theta], axis=1)
            bins = quantize_ranges(ranges_at_poses(self.map, poses, self.geometry), self._max_range)
            lik = np.prod(factors[np.arange(factors.shape[0]), bins], axis=1)
            return bins, lik
        b = self._buckets
        bins = np.empty((len(x), self.geometry.n_sonars), dtype=np.uint8)
        lik = np.empty(len(x))
        _cast_and_weigh(x, y, theta, self._sonars, self._walls, *b.origin, b.cell, *b.shape,
                        b.starts, b.ids, float(self.geometry.min_range), self._max_range,
                        np.ascontiguousarray(factors), bins, lik)
        return bins, lik

    def correct(self, ranges: np.ndarray) -> Correction:
        """Fold in one reading: ranges ndarray (n_sonars,) metres; max_range means no echo.

        Weighs the particles; then, if the effective sample size is below resample_ess of the
        count, resamples, drawing the share the lost hypothesis asks for from its scouts
        (``_recovery``). A reading that no particle explains (evidence below 1e-150 of a perfect
        match) leaves the weights as they were (degenerate).
        """
        r = np.asarray(ranges, dtype=np.float64)
        ns = self.geometry.n_sonars
        if r.shape != (ns,):
            raise LocalizationError(f"sonar reading of shape {r.shape}; expected ({ns},)")
        if not np.all(np.isfinite(r)) or r.min() < 0:
            raise LocalizationError(f"sonar reading {r.tolist()}: expected finite ranges >= 0 m")
        observed = quantize_ranges(r, self._max_range)
        factors, log_peak = reading_factors(self._log_lut, observed)
        bins, lik = self.cast_and_weigh(factors)
        v = self.weights * lik
        v[v < FACTOR_FLOOR] = 0.0
        evidence = float(v.sum())  # Pr(o | particles) / exp(log_peak)
        degenerate = evidence < DEGENERATE_EVIDENCE
        if degenerate:
            loglik = self._log_lut[np.arange(ns), bins, observed].sum(axis=1)
            with np.errstate(divide="ignore"):
                terms = np.log(self.weights) + loglik
            top = terms.max()
            log_evidence = float(top + np.log(np.exp(terms - top).sum()))
        else:
            log_evidence = math.log(evidence) + log_peak
            predicted = self.weights
            self._set(self.x, self.y, self.theta, v / evidence)
            if self.learner is not None:
                self._learn(bins, observed, predicted)
        self.weighed = Weighed(self.x, self.y, self.theta, lik)
        self.last_correction = Correction(bool(degenerate), log_evidence, self._lost)
        self._lost = 0.0
        inject = self._recovery(evidence, factors)
        ess = 1.0 / float(np.dot(self.weights, self.weights))
        if ess < self.config.resample_ess * self.n:
            self._estimate = self.estimate()  # resampling adds noise, no information
            self._resample(inject)
        self._next_scouts(factors)
        return self.last_correction

    def _learn(self, bins: np.ndarray, observed: np.ndarray, predicted: np.ndarray) -> None:
        """Teach the learner the particles near the (corrected) estimate, weighed by their
        ``predicted`` weights, from before this reading; take its table if it refits.

        Not by their corrected weights, as the grid filter teaches its cells: a few thousand
        samples let each reading pick the few it fits best, so the residuals under the
        corrected weights are those of the best-fitting samples, and the hit spread learnt from
        them shrinks below what the samples' own spacing needs, so the filter loses the robot
        more often (measured on the Intel log: docs/sensor-model.md). Under the predicted
        weights the residuals keep the pose uncertainty the samples stand for. The grid's cells
        tile the pose space, so its corrected belief does not select."""
        near = near_pose(self.x, self.y, self.theta, self.estimate().pose, NEIGHBOURHOOD_M, NEIGHBOURHOOD_RAD)
        lut = self.learner.observe(bins[near], predicted[near], observed, corrected=False)
        if lut is not None:
            self._log_lut = lut

    def _recovery(self, evidence: float, factors: np.ndarray) -> float:
        """The posterior that the robot is lost, after this reading: the share to inject.

        Two hypotheses, filtered as a hidden Markov chain: the particles track the robot, or it
        was lost (kidnapped, or slipped further than the motion model allows) at some time and
        is somewhere else. Each update a tracked robot is lost with ``lost_prior``. The lost
        hypothesis has its own small particle filter, the scouts: ``lost_samples`` particles
        moved by the same odometry and weighed by the same readings, a share _SCOUT_RESEED
        drawn afresh each update from the reading's likelihood over the free space
        (``_fresh_scouts``), so they gather wherever the recent readings fit, whatever the main
        cloud believes. The reading's likelihood is ``evidence`` (the particles' weighted mean,
        relative to a perfect match) if tracked, and the scouts' mean if lost. p_lost rises when the scouts explain the readings better than the particles
        do, for long enough to outweigh the prior. A reading the model finds odd everywhere (a
        person, glass, a map the building has outgrown) does not raise it, and scouts that
        agree with the particles cost nothing. At resampling a share p_lost of the particles
        is drawn from the scouts' posterior and p_lost returns to zero: the particles then
        carry both hypotheses. (In place of Probabilistic Robotics' augmented MCL, Table 8.3;
        why, with the figures: docs/sensor-model.md.)
        """
        cfg = self.config
        lik = self._weigh_poses(*self.scouts, factors)[1] * self.free_space.contains(*self.scouts[:2])
        scouted = float(lik.mean())
        prior = self.p_lost + (1.0 - self.p_lost) * cfg.lost_prior
        total = prior * scouted + (1.0 - prior) * evidence
        self.p_lost = prior * scouted / total if total > 0.0 else prior
        if scouted > 0.0:
            self._scout_weights = lik / lik.sum()
        return self.p_lost

    def _next_scouts(self, factors: np.ndarray) -> None:
        """Resample the scouts by their last weights, a share _SCOUT_RESEED of them afresh."""
        m = self.config.lost_samples
        fresh = round(m * _SCOUT_RESEED)
        keep = low_variance_indices(self._scout_weights, m - fresh, self.rng)
        rx, ry, rt = self._fresh_scouts(fresh, factors)
        self.scouts = tuple(np.concatenate([a[keep], r]) for a, r in zip(self.scouts, (rx, ry, rt)))
        self._scout_weights = np.full(m, 1.0 / m)

    def _fresh_scouts(self, n: int, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n poses drawn from this reading's likelihood over the free space: n * scout_candidates
        uniform poses, resampled by the reading's likelihood (sampling-importance-resampling,
        the sensor-model draw of Mixture MCL, Thrun, Fox, Burgard and Dellaert 2001), uniform
        ones if none of them explains it. A lost robot's pose then needs one candidate in the
        basin of its likelihood among n * scout_candidates, not one scout among n: in a
        building that basin is a tiny share of the free poses (docs/experiments.md)."""
        k = self.config.scout_candidates
        cx, cy, ct = self.free_space.sample(n * k, self.rng)
        if k == 1:
            return cx, cy, ct
        lik = self._weigh_poses(cx, cy, ct, factors)[1]
        total = float(lik.sum())
        pick = low_variance_indices(lik / total, n, self.rng) if total > 0.0 else np.arange(n)
        return cx[pick], cy[pick], ct[pick]

    def _resample(self, inject: float) -> None:
        """Low-variance resampling to a KLD-adaptive count, a share ``inject`` of it drawn from
        the scouts (the lost hypothesis' posterior), which p_lost then hands over."""
        rng = self.rng
        cfg = self.config
        trial = rng.permutation(low_variance_indices(self.weights, cfg.max_particles, rng))
        n = adaptive_count(self.x[trial], self.y[trial], self.theta[trial], cfg)
        n_random = int(rng.binomial(n, inject)) if inject > 0.0 else 0
        keep = low_variance_indices(self.weights, n - n_random, rng) if n > n_random else np.empty(0, np.int64)
        x, y, theta = self.x[keep], self.y[keep], self.theta[keep]
        if n_random:
            pick = low_variance_indices(self._scout_weights, n_random, rng)
            x, y, theta = (np.concatenate([a, b[pick]]) for a, b in zip((x, y, theta), self.scouts))
        self.p_lost = 0.0
        estimate = self._estimate
        self._set(x, y, theta, np.full(n, 1.0 / n))
        self._estimate = estimate
        self.resamples += 1
        self.injected += n_random

    @property
    def degenerate(self) -> bool:
        """True when the last correct found the reading impossible for every particle."""
        return self.last_correction is not None and self.last_correction.degenerate

    # -- estimates -----------------------------------------------------------------------

    def estimate(self, *, radius_m: float = NEIGHBOURHOOD_M, radius_rad: float = NEIGHBOURHOOD_RAD) -> PoseEstimate:
        """Mean and covariance of the particles near the heaviest mode, as the grid's estimate.

        Candidate modes: up to _MODE_CANDIDATES of the heaviest bins of radius_m x radius_m x
        radius_rad holding at least a tenth of the heaviest's weight (a mode on a bin edge
        splits over several), each unless its weighted mean lies in a window already found; from
        each, a few mean-shift steps over the particles within radius_m (in x and y) and
        radius_rad of the mean. The estimate is the window holding the most weight; mass is
        that weight.
        """
        if self._estimate is not None:
            return self._estimate
        x, y, t, w = self.x, self.y, self.theta, self.weights
        keys = kld_bin_keys(x, y, t, radius_m, radius_rad)
        uniq, inverse = np.unique(keys, return_inverse=True)
        bin_mass = np.bincount(inverse, weights=w, minlength=len(uniq))
        def window(c: Pose) -> np.ndarray:
            return near_pose(x, y, t, c, radius_m, radius_rad)

        best, found = None, []
        order = np.argsort(-bin_mass, kind="stable")[:_MODE_CANDIDATES]
        for b in order[bin_mass[order] >= 0.1 * bin_mass[order[0]]]:
            near = inverse == b
            centre, cov = weighted_pose_stats(x[near], y[near], t[near], w[near] + 1e-300)
            if any(abs(centre.x - c.x) <= radius_m and abs(centre.y - c.y) <= radius_m
                   and abs(wrap_angles(np.array(centre.theta - c.theta))) <= radius_rad for c in found):
                continue
            for _ in range(_MEAN_SHIFT_STEPS):
                near = window(centre)
                centre, cov = weighted_pose_stats(x[near], y[near], t[near], w[near] + 1e-300)
            found.append(centre)
            mass = float(w[near].sum())
            if best is None or mass > best.mass:
                best = PoseEstimate(centre, cov, min(1.0, mass))
        self._estimate = best
        return best

    def best_pose(self) -> Pose:
        """The estimate's mean (a particle filter has no cells to take the centre of)."""
        return self.estimate().pose

    def quality(self, true_pose: Pose, *, near_m: float = NEAR_M, near_rad: float = NEAR_RAD,
                estimate: PoseEstimate | None = None) -> Quality:
        """The grid's quality figures (metrics.Quality) for the particles against the truth.

        error_m, error_rad: of best_pose(); estimate_error_m, estimate_error_rad: of
        ``estimate`` (default: estimate()); expected_distance_m and mass_near_truth: weighted
        over the particles; normalized_entropy: the entropy of the weights binned as KLD bins
        them, over log of the number of bins the robot can occupy.
        """
        best = self.best_pose()
        w = self.weights
        d = np.hypot(self.x - true_pose.x, self.y - true_pose.y)
        near = (d <= near_m) & (np.abs(wrap_angles(self.theta - true_pose.theta)) <= near_rad)
        keys = kld_bin_keys(self.x, self.y, self.theta, self.config.kld_bin_m, self.config.kld_bin_rad)
        _, inverse = np.unique(keys, return_inverse=True)
        p = np.bincount(inverse, weights=w)
        p = p[p > 0]
        entropy = float(-(p * np.log(p)).sum() / math.log(self._n_bins)) if self._n_bins > 1 else 0.0
        est = (estimate or self.estimate()).pose
        return Quality(error_m=best.distance_to(true_pose), error_rad=best.angle_to(true_pose),
                       expected_distance_m=float(w @ d), mass_near_truth=float(w[near].sum()),
                       normalized_entropy=min(1.0, entropy), estimate_error_m=est.distance_to(true_pose),
                       estimate_error_rad=est.angle_to(true_pose))

    def render_frame(self, *, update: int | None = None, step: int | None = None, previous_best: Pose | None = None,
                     delta: Pose | None = None, true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                     width_px: int = 400) -> np.ndarray:
        """One video frame of the particles and Pr(o|s) (particles_render.render_particle_frame).
        estimate is not read: the frame is drawn around estimate(), kept until the particles change."""
        from .particles_render import render_particle_frame  # it draws a ParticleFilter: imports this module
        return render_particle_frame(self, update=update, step=step, previous_best=previous_best, delta=delta,
                                     true_pose=true_pose, width_px=width_px)

    def nbytes(self) -> int:
        """Memory the filter's state holds: particles, last likelihoods, tables, rasters [bytes]."""
        arrays = [self.x, self.y, self.theta, self.weights, *self.scouts, self._scout_weights, self._walls,
                  self._buckets.starts, self._buckets.ids, self.free_space.free, self._log_lut]
        if self.weighed is not None:
            arrays += [self.weighed.x, self.weighed.y, self.weighed.theta, self.weighed.likelihood]
        return int(sum(a.nbytes for a in arrays))

    def __repr__(self) -> str:
        return (f"ParticleFilter({self.map.name!r}, n={self.n}, sensor={self.sensor.model}, "
                f"backend={self.backend!r})")


def filter_quality(filt, true_pose: Pose, *, estimate: PoseEstimate | None = None) -> Quality:
    """The quality figures of either filter's belief against the truth (``estimate``: the
    filter's own estimate(), if the caller has it already)."""
    return filt.quality(true_pose, estimate=estimate)
