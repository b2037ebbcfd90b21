"""The odometry motion model of the grid filter, as separable 1-D kernels over the pose grid.

An odometry delta (forward, left, turn) measured in the robot's frame at the previous update
moves every cell the same way relative to its own heading: in heading slice theta_k the
world-frame displacement is the delta's translation rotated by theta_k, then the heading
turns by the delta's rotation. The actual motion is a noisy version of that, with Gaussian
noise in translation and rotation that grows with the motion, plus a small probability that
the robot jumped anywhere (which is how a kidnapped robot gets found again).

Each axis' kernel is an exact fractional shift (linear interpolation between the two nearest
cells, so a motion of a third of a cell moves a third of the mass one cell on and the mean
moves by exactly a third of a cell) convolved with a symmetric discrete Gaussian whose
variance tops the interpolation's own f(1-f) up to the model's variance. The mean of every
kernel is exactly the commanded shift; its variance is max(sigma^2, f(1-f)) in cells^2.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numba
import numpy as np

from beliefbot.maps import Pose

from .errors import LocalizationError
from .grid import PoseGrid

# A discrete Gaussian of at most this variance [cells^2] is the exact 3-tap [v/2, 1-v, v/2];
# a wider one is a sampled Gaussian truncated at this many sigmas and renormalised.
_THREE_TAP_MAX_VARIANCE = 0.5
_TRUNCATE_SIGMAS = 3.0


@dataclass(frozen=True)
class MotionModel:
    """Noise of the odometry motion model; every parameter is a standard deviation.

    trans_per_m: translation noise per metre travelled [m/m].
    trans_per_rad: translation noise per radian turned [m/rad].
    rot_per_rad: rotation noise per radian turned [rad/rad].
    rot_per_m: rotation noise per metre travelled [rad/m].
    sigma_xy_floor_m, sigma_theta_floor_rad: noise even when the robot did not move (wheel
        slip, odometry quantisation, and what a pose inside one cell can be); they also keep
        repeated updates of a standing robot from pretending to more precision than the grid.
    jump_probability: chance per update that the robot ended up at a uniformly random
        occupiable cell regardless of odometry (kidnapping, gross slip); in [0, 1).

    Translation noise is isotropic: sigma_xy = hypot(floor, trans_per_m*d, trans_per_rad*|a|)
    and sigma_theta = hypot(floor, rot_per_rad*|a|, rot_per_m*d) for a motion of d metres
    and a radians (the variances add, as in Probabilistic Robotics' odometry model).
    """

    trans_per_m: float = 0.10
    trans_per_rad: float = 0.02
    rot_per_rad: float = 0.10
    rot_per_m: float = 0.05
    sigma_xy_floor_m: float = 0.02
    sigma_theta_floor_rad: float = math.radians(2.0)
    jump_probability: float = 0.002

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise LocalizationError(f"motion model: {f.name}={value!r}; expected a finite number")
            if value < 0:
                raise LocalizationError(f"motion model: {f.name}={value!r}; expected a value >= 0")
            object.__setattr__(self, f.name, float(value))
        if not self.jump_probability < 1.0:
            raise LocalizationError(f"motion model: jump_probability={self.jump_probability!r}; "
                                    "expected a probability below 1")

    def sigmas(self, delta: Pose) -> tuple[float, float]:
        """(sigma_xy [m], sigma_theta [rad]) of the noise for an odometry ``delta``."""
        d = math.hypot(delta.x, delta.y)
        a = abs(delta.theta)
        sigma_xy = math.hypot(self.sigma_xy_floor_m, self.trans_per_m * d, self.trans_per_rad * a)
        sigma_theta = math.hypot(self.sigma_theta_floor_rad, self.rot_per_rad * a, self.rot_per_m * d)
        return sigma_xy, sigma_theta

    def gap_motion(self, most: tuple[float, float]) -> tuple[Pose, float, float]:
        """A motion nobody saw, known only to lie between none and ``most`` = (forward [m],
        turn [rad]), signed (a lost link: the last command held until the robot stopped).

        Returns (mean delta [robot frame], sigma_xy [m], sigma_theta [rad]). Each of forward
        and turn is taken as uniform between 0 and its most: the mean is half of it, and its
        variance most^2 / 12 adds to the model's own noise for that mean motion. With nothing
        commanded (most = (0, 0)) this is the model's noise for a standing robot.
        """
        forward, turn = (float(m) for m in most)
        if not (math.isfinite(forward) and math.isfinite(turn)):
            raise LocalizationError(f"gap motion {most!r} is not finite")
        mean = Pose(forward / 2.0, 0.0, turn / 2.0)
        sigma_xy, sigma_theta = self.sigmas(mean)
        return (mean, math.hypot(sigma_xy, abs(forward) / math.sqrt(12.0)),
                math.hypot(sigma_theta, abs(turn) / math.sqrt(12.0)))

    def kernels(self, delta: Pose, grid: PoseGrid, sigmas: tuple[float, float] | None = None) -> MotionKernels:
        """The separable kernels that move a belief on ``grid`` by the odometry ``delta``, with
        the model's noise for it or, if given, ``sigmas`` = (sigma_xy [m], sigma_theta [rad])."""
        if not all(math.isfinite(v) for v in delta):
            raise LocalizationError(f"odometry delta {delta} is not finite")
        sigma_xy, sigma_theta = self.sigmas(delta) if sigmas is None else sigmas
        c, s = np.cos(grid.thetas), np.sin(grid.thetas)
        x_base, x_weights = shift_kernels((c * delta.x - s * delta.y) / grid.dx, (sigma_xy / grid.dx) ** 2)
        y_base, y_weights = shift_kernels((s * delta.x + c * delta.y) / grid.dy, (sigma_xy / grid.dy) ** 2)
        t_base, t_weights = shift_kernels(np.array([delta.theta / grid.dtheta]), (sigma_theta / grid.dtheta) ** 2)
        t_base, t_weights = _fold_circular(int(t_base[0]), t_weights[0], grid.ntheta)
        return MotionKernels(x_base, x_weights, y_base, y_weights, t_base, t_weights, self.jump_probability)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "motion model") -> MotionModel:
        if not isinstance(data, dict):
            raise LocalizationError(f"{source}: expected an object of motion parameters")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise LocalizationError(f"{source}: unknown field '{unknown[0]}'; expected some of {sorted(known)}")
        return cls(**data)


@dataclass(frozen=True, eq=False)
class MotionKernels:
    """One predict's kernels: mass at index i moves to i + base + j with weight weights[..., j].

    x_base, y_base: ndarray (ntheta,) int64 and x_weights, y_weights: ndarray (ntheta, K)
    float64, one kernel per heading slice (the slice's own displacement), each summing to 1.
    theta_base: int and theta_weights: ndarray (Kt,) float64, the heading kernel, circular,
    shared by every cell, Kt <= ntheta. jump_probability: the uniform-mixing weight.
    Mass moved off the grid in x or y is lost.
    """

    x_base: np.ndarray
    x_weights: np.ndarray
    y_base: np.ndarray
    y_weights: np.ndarray
    theta_base: int
    theta_weights: np.ndarray
    jump_probability: float

    @classmethod
    def identity(cls, grid: PoseGrid) -> MotionKernels:
        """Kernels that leave a belief exactly as it is (no motion, no noise, no jump)."""
        zeros = np.zeros(grid.ntheta, dtype=np.int64)
        ones = np.ones((grid.ntheta, 1))
        return cls(zeros, ones, zeros.copy(), ones.copy(), 0, np.ones(1), 0.0)


def shift_kernels(shifts: np.ndarray, variance: float) -> tuple[np.ndarray, np.ndarray]:
    """Kernels moving mass by fractional ``shifts`` [cells] with noise ``variance`` [cells^2].

    shifts: ndarray (n,). Returns base (n,) int64 and weights (n, K) float64: mass at i goes to
    i + base + j with weight weights[:, j]. Each kernel has mean exactly shifts (the linear
    interpolation to the two nearest cells) and variance max(variance, f(1-f)), f the
    fractional part, when the Gaussian part is the exact 3-tap kernel (variance <= 0.5); a
    wider one is a sampled Gaussian truncated at 3 sigma, whose variance is within a few
    percent of the target.
    """
    return _shift_kernels(np.ascontiguousarray(shifts, dtype=np.float64).reshape(-1), float(variance))


@numba.njit(cache=True)
def _shift_kernels(shifts, variance):
    """shift_kernels, compiled: an update makes three sets of them, and in numpy each took
    30-40 us of a selective update's few hundred."""
    n = shifts.shape[0]
    whole = np.floor(shifts)
    frac = shifts - whole
    v = np.maximum(variance - frac * (1.0 - frac), 0.0)
    radius = 1
    if n and v.max() > _THREE_TAP_MAX_VARIANCE:
        radius = max(1, math.ceil(_TRUNCATE_SIGMAS * math.sqrt(v.max())))
    # the symmetric part g, centred on column radius
    g = np.zeros((n, 2 * radius + 1))
    for i in range(n):
        if v[i] > _THREE_TAP_MAX_VARIANCE:
            reach = math.ceil(_TRUNCATE_SIGMAS * math.sqrt(v[i]))
            total = 0.0
            for j in range(2 * radius + 1):
                o = j - radius
                if abs(o) <= reach:
                    g[i, j] = math.exp(-o * o / (2.0 * v[i]))
                    total += g[i, j]
            for j in range(2 * radius + 1):
                g[i, j] /= total
        else:
            g[i, radius - 1] = g[i, radius + 1] = v[i] / 2.0
            g[i, radius] = 1.0 - v[i]
    weights = np.zeros((n, 2 * radius + 2))
    for i in range(n):
        for j in range(2 * radius + 1):
            weights[i, j] += (1.0 - frac[i]) * g[i, j]
            weights[i, j + 1] += frac[i] * g[i, j]
    return whole.astype(np.int64) - radius, weights


def _fold_circular(base: int, weights: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """A circular kernel wider than the axis, folded to at most ``n`` taps (same effect mod n)."""
    if len(weights) <= n:
        return base, weights
    folded = np.zeros(n)
    np.add.at(folded, np.arange(len(weights)) % n, weights)
    return base, folded
