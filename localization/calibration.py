"""Fitting the sonar model to recorded readings: per-sonar bias and sigma, the beam mixture by EM.

Inputs are paired arrays: expected (N, n_sonars), the nominal ranges at the poses the robot was
at, and observed (N, n_sonars), what it read there; metres, both clipped to [0, max_range].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numba
import numpy as np

from .errors import LocalizationError
from .sensor import DEFAULT_BAND_EDGES_M, BeamSensor, GaussianSensor, RangeBeamSensor, range_step

@numba.vectorize(["float64(float64)"], cache=True)
def _phi_cdf(x):
    """The standard normal CDF, elementwise."""
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


@dataclass(frozen=True)
class SonarStats:
    """Residuals (observed - expected) of one sonar over readings where both have an echo.

    bias_m, sigma_m: mean and standard deviation; robust_*: median and 1.4826 x MAD, which
    ignore the few readings that hit something else; no_echo: the fraction of readings at the
    maximum range where a wall was expected within it.
    """

    sonar: int
    n: int
    bias_m: float
    sigma_m: float
    robust_bias_m: float
    robust_sigma_m: float
    no_echo: float

    def to_dict(self) -> dict:
        return asdict(self)


def _check(expected: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.asarray(expected, dtype=np.float64)
    o = np.asarray(observed, dtype=np.float64)
    if e.shape != o.shape or e.ndim != 2:
        raise LocalizationError(f"calibration: expected and observed ranges must both be (N, n_sonars), "
                                f"got {e.shape} and {o.shape}")
    if len(e) == 0:
        raise LocalizationError("calibration: no readings to fit")
    return e, o


def echo_mask(expected: np.ndarray, observed: np.ndarray, max_range: float) -> np.ndarray:
    """Readings where a wall was expected within range and an echo came back."""
    near_max = max_range - range_step(max_range)
    return (expected < near_max) & (observed < near_max)


def residual_stats(expected: np.ndarray, observed: np.ndarray, max_range: float) -> list[SonarStats]:
    """Per-sonar residual statistics (see SonarStats)."""
    e, o = _check(expected, observed)
    mask = echo_mask(e, o, max_range)
    out = []
    for k in range(e.shape[1]):
        r = (o[:, k] - e[:, k])[mask[:, k]]
        wall_expected = e[:, k] < max_range - range_step(max_range)
        no_echo = float(np.mean(o[wall_expected, k] >= max_range - range_step(max_range))) if wall_expected.any() else 0.0
        if len(r) < 2:
            out.append(SonarStats(k, len(r), math.nan, math.nan, math.nan, math.nan, no_echo))
            continue
        median = float(np.median(r))
        out.append(SonarStats(k, len(r), float(r.mean()), float(r.std(ddof=1)), median,
                              float(1.4826 * np.median(np.abs(r - median))), no_echo))
    return out


def fit_gaussian(expected: np.ndarray, observed: np.ndarray, max_range: float, *,
                 robust: bool = False) -> GaussianSensor:
    """The lab's Gaussian with a bias and sigma per sonar, fitted to the echoes.

    Plain mean and standard deviation by default (the maximum-likelihood Gaussian, whose sigma
    also absorbs readings off other walls); ``robust`` uses median and MAD instead. A sonar with
    fewer than 2 echoes takes the figures of all sonars pooled.
    """
    stats = residual_stats(expected, observed, max_range)
    e, o = _check(expected, observed)
    pooled = (o - e)[echo_mask(e, o, max_range)]
    if len(pooled) < 2:
        raise LocalizationError("calibration: fewer than 2 echoes where a wall was expected; nothing to fit")
    floor = range_step(max_range) / 2
    if robust:
        centre = float(np.median(pooled))
        fallback = (centre, float(1.4826 * np.median(np.abs(pooled - centre))))
        per_sonar = [(s.robust_bias_m, s.robust_sigma_m) for s in stats]
    else:
        fallback = (float(pooled.mean()), float(pooled.std(ddof=1)))
        per_sonar = [(s.bias_m, s.sigma_m) for s in stats]
    # a sonar with too few echoes of its own (one that faces open space) gets the pooled figures
    fitted = [fallback if s.n < 2 else pair for s, pair in zip(stats, per_sonar)]
    return GaussianSensor(sigma_m=tuple(max(floor, sigma) for _, sigma in fitted),
                          bias_m=tuple(bias for bias, _ in fitted))


@dataclass(frozen=True)
class BeamFit:
    """The fitted beam model, with how EM got there."""

    model: BeamSensor
    iterations: int
    log_likelihood: float


def fit_beam(expected: np.ndarray, observed: np.ndarray, max_range: float, *,
             init: BeamSensor = BeamSensor(), iterations: int = 300, tol: float = 1e-7,
             min_weight: float = 0.01) -> BeamFit:
    """Maximum-likelihood beam mixture by EM (Probabilistic Robotics, table 6.2), over all sonars.

    Each reading's responsibility for the four components (hit, short, max, rand) is computed
    from the current weights and densities; the weights, the hit bias and sigma and the short
    rate are then their responsibility-weighted estimates. Densities are those of BeamSensor on
    [0, max_range], the max-range mass spread over the last range bin. Each weight is finally
    raised to at least ``min_weight`` (and all renormalised): a component the data never showed
    (no echo in a small room, say) still happens on a real robot, and a zero would make that
    reading all but impossible to the filter.
    """
    e, o = _check(expected, observed)
    zs, z = e.ravel(), np.clip(o.ravel(), 0.0, max_range)
    step = range_step(max_range)
    at_max = z >= max_range - step / 2
    w = np.array([init.z_hit, init.z_short, init.z_max, init.z_rand], dtype=np.float64)
    w = np.maximum(w, 1e-3)
    w /= w.sum()
    bias, sigma, lam = float(init.bias_m), float(init.sigma_hit_m), float(init.lambda_short_per_m)
    previous = -math.inf
    for it in range(1, iterations + 1):
        mu = zs + bias
        norm = np.maximum(_phi_cdf((max_range - mu) / sigma) - _phi_cdf(-mu / sigma), 1e-12)
        p_hit = np.exp(-0.5 * ((z - mu) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi) * norm)
        p_short = np.where(z <= zs, lam * np.exp(-lam * z) / np.maximum(1.0 - np.exp(-lam * zs), 1e-12), 0.0)
        p_max = np.where(at_max, 1.0 / step, 0.0)
        p_rand = np.full_like(z, 1.0 / max_range)
        parts = w[:, None] * np.stack([p_hit, p_short, p_max, p_rand])
        total = np.maximum(parts.sum(axis=0), 1e-300)
        loglik = float(np.log(total).sum())
        resp = parts / total
        w = resp.mean(axis=1)
        r_hit, r_short = resp[0], resp[1]
        if r_hit.sum() > 1e-9:
            bias = float((r_hit * (z - zs)).sum() / r_hit.sum())
            sigma = max(step / 2, math.sqrt(float((r_hit * (z - zs - bias) ** 2).sum() / r_hit.sum())))
        if r_short.sum() > 1e-9:
            lam = _truncated_exponential_rate(z, zs, r_short)
        if abs(loglik - previous) <= tol * abs(loglik):
            break
        previous = loglik
    low = w < min_weight
    w = np.where(low, min_weight, w * (1.0 - min_weight * low.sum()) / max(w[~low].sum(), 1e-300))
    model = BeamSensor(z_hit=float(w[0]), z_short=float(w[1]), z_max=float(w[2]),
                       z_rand=float(1.0 - w[0] - w[1] - w[2]), sigma_hit_m=sigma,
                       lambda_short_per_m=max(lam, 1e-6), bias_m=bias)
    return BeamFit(model=model, iterations=it, log_likelihood=loglik)


def _truncated_exponential_rate(z: np.ndarray, limit: np.ndarray, weight: np.ndarray) -> float:
    """Weighted MLE of lambda for exponentials truncated to [0, limit_i] (bisection on the score).

    score(lam) = sum w (1/lam - z - limit / (exp(lam limit) - 1)) falls with lam; Probabilistic
    Robotics' sum(w) / sum(w z) ignores the truncation and overestimates lambda.
    """
    w, z, limit = weight, z, np.maximum(limit, 1e-9)

    def score(lam: float) -> float:
        return float((w * (1.0 / lam - z - limit / np.expm1(np.minimum(lam * limit, 700.0)))).sum())

    lo, hi = 1e-4, 1e3
    if score(hi) > 0:
        return hi
    if score(lo) < 0:
        return lo
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if score(mid) > 0:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


#: readings a (sonar, band) needs to be fitted on its own; with fewer it takes its band's fit
#: over all sonars (and a band with fewer over all sonars takes the fit of every reading)
MIN_BAND_READINGS = 300


@dataclass(frozen=True)
class RangeBeamFit:
    """The fitted per-sonar, per-band beam mixture; counts: readings per [sonar, band], ndarray
    (n_sonars, n_bands) int, and which [sonar, band] took the pooled fit instead of its own."""

    model: RangeBeamSensor
    counts: np.ndarray
    pooled: np.ndarray


def fit_range_beam(expected: np.ndarray, observed: np.ndarray, max_range: float, *,
                   band_edges_m: tuple[float, ...] = DEFAULT_BAND_EDGES_M,
                   min_readings: int = MIN_BAND_READINGS,
                   bearings_rad: tuple[float, ...] | None = None) -> RangeBeamFit:
    """A RangeBeamSensor by EM (fit_beam) on each sonar's readings in each band of nominal range.

    A (sonar, band) with fewer than ``min_readings`` readings takes the band's fit over all
    sonars, and a band with fewer than that over all sonars the fit of every reading: a sonar
    that rarely sees a wall at 4 m still gets a model there, learnt from the others. Any number of
    sonars (a 16-sonar ring's rear ones are fitted as its front ones are); bearings_rad: where
    they point [rad, robot frame], recorded in the model so that it can serve another ring
    (RangeBeamSensor.for_ring).
    """
    e, o = _check(expected, observed)
    n_sonars = e.shape[1]
    shape = RangeBeamSensor(band_edges_m, tuple(((BeamSensor(),) * (len(band_edges_m) + 1),) * n_sonars))
    band = shape.band_of(e, max_range)
    n_bands = len(band_edges_m) + 1
    everything = fit_beam(e.reshape(-1, 1), o.reshape(-1, 1), max_range).model
    counts = np.zeros((n_sonars, n_bands), dtype=int)
    pooled = np.zeros((n_sonars, n_bands), dtype=bool)
    per_band = []
    for j in range(n_bands):
        inside = band == j
        per_band.append(fit_beam(e[inside].reshape(-1, 1), o[inside].reshape(-1, 1), max_range).model
                        if inside.sum() >= min_readings else everything)
    sonars = []
    for i in range(n_sonars):
        bands = []
        for j in range(n_bands):
            inside = band[:, i] == j
            counts[i, j] = int(inside.sum())
            pooled[i, j] = counts[i, j] < min_readings
            bands.append(per_band[j] if pooled[i, j] else
                         fit_beam(e[inside, i:i + 1], o[inside, i:i + 1], max_range).model)
        sonars.append(tuple(bands))
    return RangeBeamFit(RangeBeamSensor(tuple(band_edges_m), tuple(sonars), bearings_rad), counts, pooled)


def residual_histogram(expected: np.ndarray, observed: np.ndarray, max_range: float, *,
                       limit_m: float = 1.0, bins: int = 80, size: tuple[int, int] = (720, 360),
                       sigma_m: float | None = None) -> np.ndarray:
    """A histogram of the echoes' residuals (observed - expected) in [-limit_m, limit_m].

    Bars in blue; a red curve for the Gaussian with the residuals' mean and their standard
    deviation (or ``sigma_m``); the axis labelled in metres. Returns (H, W, 3) uint8 BGR.
    """
    e, o = _check(expected, observed)
    r = (o - e)[echo_mask(e, o, max_range)]
    width, height = size
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 50, 20, 30, 40
    counts, edges = np.histogram(r, bins=bins, range=(-limit_m, limit_m))
    peak = max(1, counts.max())
    plot_w, plot_h = width - left - right, height - top - bottom
    bar_w = plot_w / bins
    for i, c in enumerate(counts):
        x0 = int(left + i * bar_w)
        x1 = max(x0 + 1, int(left + (i + 1) * bar_w) - 1)
        y0 = int(top + plot_h * (1 - c / peak))
        cv2.rectangle(img, (x0, y0), (x1, top + plot_h), (200, 120, 40), -1)
    if len(r) > 1:
        bias, sigma = float(r.mean()), float(sigma_m if sigma_m else r.std())
        xs = np.linspace(-limit_m, limit_m, plot_w)
        density = np.exp(-0.5 * ((xs - bias) / max(sigma, 1e-6)) ** 2) / (max(sigma, 1e-6) * math.sqrt(2 * math.pi))
        expected_counts = density * len(r) * (edges[1] - edges[0])
        ys = top + plot_h * (1 - expected_counts / peak)
        pts = np.stack([left + np.arange(plot_w), np.clip(ys, top, top + plot_h)], axis=1).astype(np.int32)
        cv2.polylines(img, [pts], False, (40, 40, 220), 2, cv2.LINE_AA)
        label = f"{len(r)} echoes, mean {bias * 100:+.1f} cm, sd {sigma * 100:.1f} cm"
        cv2.putText(img, label, (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(img, (left, top + plot_h), (left + plot_w, top + plot_h), (0, 0, 0), 1)
    for tick in np.linspace(-limit_m, limit_m, 5):
        x = int(left + (tick + limit_m) / (2 * limit_m) * plot_w)
        cv2.line(img, (x, top + plot_h), (x, top + plot_h + 5), (0, 0, 0), 1)
        cv2.putText(img, f"{tick:+.1f} m" if tick else "0", (x - 20, top + plot_h + 22),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img
