"""Sonar models, evaluated through one lookup table over quantised expected and observed ranges.

Ranges are quantised to RANGE_BINS = 256 bins over [0, max_range]: bin k holds readings within
half a step of k * step, step = max_range / 255 (about 2 cm for a 5 m sonar), so bin 255 is
the maximum range, a "no echo" reading. A model is a table ``log_lut(n_sonars, max_range)``,
ndarray (n_sonars, 256, 256) float64, [sonar, expected bin, observed bin] = log Pr(the reading
falls in the observed bin | the nominal range is the expected bin's centre), each row a proper
distribution over the 256 observed bins. The filter then costs the same per cell whatever the
model: eight table look-ups.

Models are stored as JSON: ``{"model": "gauss", "sigma_m": 0.5, "bias_m": [8 values]}``,
``{"model": "beam", "z_hit": ..., ...}`` or ``{"model": "range_beam", "band_edges_m": [...],
"sonars": [[{beam parameters} per band] per sonar]}``; see GaussianSensor, BeamSensor and
RangeBeamSensor. By name (``sensor_model_from_spec``): ``lab`` is the lab's Gaussian (sigma
0.5 m), ``beam`` Probabilistic Robotics' mixture with its textbook weights.
"""

from __future__ import annotations

import json
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import ClassVar

import numba
import numpy as np

from beliefbot.maps.files import write_text_atomic

from .errors import LocalizationError

RANGE_BINS = 256
#: log-probabilities in a table are at least this (1e-300), so no reading is ever -inf
LOG_FLOOR = math.log(1e-300)
#: per-reading factors below this are flushed to zero (denormals are slow and meaningless)
FACTOR_FLOOR = 1e-300


class SensorModelError(LocalizationError):
    """A sensor model with bad parameters, or a model file that cannot be read."""


def range_step(max_range: float) -> float:
    """The width of one range bin [m]."""
    return float(max_range) / (RANGE_BINS - 1)


def quantize_ranges(ranges: np.ndarray, max_range: float) -> np.ndarray:
    """Ranges [m], any shape, to bin indices: uint8, same shape; clipped to [0, max_range]."""
    r = np.clip(np.asarray(ranges, dtype=np.float64), 0.0, float(max_range))
    return np.rint(r / range_step(max_range)).astype(np.uint8)


def reading_factors(log_lut: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-sonar likelihood factors of one quantised reading.

    log_lut: (n_sonars, 256, 256) from a model; observed: (n_sonars,) uint8 bins. Returns
    factors, ndarray (n_sonars, 256) float64, factors[i, e] = Pr(o_i | e) / max_e' Pr(o_i | e')
    in [0, 1] (values below 1e-300 flushed to 0), and log_peak = sum_i log max_e Pr(o_i | e), so
    that log Pr(o | cell) = log_peak + sum_i log factors[i, e_i(cell)].
    """
    factors = np.empty((len(observed), log_lut.shape[1]))
    return factors, float(_factors_into(log_lut, np.asarray(observed), FACTOR_FLOOR, factors))


@numba.njit(cache=True)
def _factors_into(log_lut, observed, floor, out):
    """reading_factors' arithmetic, compiled (a numpy version costs a tenth of a selective update):
    fills out and returns log_peak."""
    log_peak = 0.0
    for i in range(observed.shape[0]):
        column = log_lut[i, :, observed[i]]
        peak = column.max()
        log_peak += peak
        for e in range(column.shape[0]):
            f = math.exp(column[e] - peak)
            out[i, e] = f if f >= floor else 0.0
    return log_peak


class SensorModel(ABC):
    """A sonar model: the distribution of a reading given the nominal range."""

    model: ClassVar[str]

    @abstractmethod
    def log_lut(self, n_sonars: int, max_range: float) -> np.ndarray:
        """log Pr(observed bin | expected bin) per sonar: read-only (n_sonars, 256, 256) float64."""

    @abstractmethod
    def to_dict(self) -> dict:
        """The model as a JSON-ready dict with its "model" name."""

    @staticmethod
    def from_dict(data, *, source: str = "sensor model") -> SensorModel:
        """The model a ``to_dict()`` dict describes, whichever its kind."""
        return sensor_model_from_dict(data, source=source)

    def check_sonars(self, n_sonars: int, *, source: str = "sensor model") -> None:
        """Raise SensorModelError if a per-sonar parameter does not have ``n_sonars`` values."""

    def for_ring(self, bearings_rad, *, source: str = "sensor model") -> SensorModel:
        """The model serving a ring whose sonars point at ``bearings_rad`` (sequence, radians in
        the robot frame, one per sonar): this one if it serves any ring or has one entry per
        sonar; a model learnt on another ring maps each sonar to the mounting it knows."""
        return self

    def learner(self, n_sonars: int, max_range: float):
        """The state a filter keeps to re-estimate this model while it runs (adaptive.py's
        MixtureLearner), or None for a model that stays as it is (all but AdaptiveSensor)."""
        return None


def _per_sonar(value, name: str, *, positive: bool) -> float | tuple[float, ...]:
    """A scalar or a list of finite numbers, as a float or a tuple of floats."""
    items = value if isinstance(value, (list, tuple)) else [value]
    if len(items) == 0:
        raise SensorModelError(f"sensor model: field '{name}': expected a number or a non-empty list")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SensorModelError(f"sensor model: field '{name}': {v!r} is not a finite number")
        if positive and not v > 0:
            raise SensorModelError(f"sensor model: field '{name}': {v!r} must be positive")
        out.append(float(v))
    return tuple(out) if isinstance(value, (list, tuple)) else out[0]


def _broadcast(value, n: int) -> np.ndarray:
    return np.full(n, value, dtype=np.float64) if isinstance(value, float) else np.asarray(value, dtype=np.float64)


@dataclass(frozen=True)
class GaussianSensor(SensorModel):
    """The lab's sonar model: reading = nominal range + bias + N(0, sigma^2), clipped to [0, max].

    sigma_m [m] and bias_m [m]: one number for every sonar, or one per sonar (as a calibration
    from recorded readings gives them). Clipping means a reading beyond the maximum range reads
    as the maximum range, like a sonar with no echo; the lab's Gaussian is this model's
    density inside the range.
    """

    sigma_m: float | tuple[float, ...] = 0.5
    bias_m: float | tuple[float, ...] = 0.0
    model: ClassVar[str] = "gauss"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_m", _per_sonar(self.sigma_m, "sigma_m", positive=True))
        object.__setattr__(self, "bias_m", _per_sonar(self.bias_m, "bias_m", positive=False))

    def check_sonars(self, n_sonars: int, *, source: str = "sensor model") -> None:
        for name in ("sigma_m", "bias_m"):
            value = getattr(self, name)
            if isinstance(value, tuple) and len(value) != n_sonars:
                raise SensorModelError(f"{source}: field '{name}' has {len(value)} values; "
                                       f"the robot has {n_sonars} sonars")

    def log_lut(self, n_sonars: int, max_range: float) -> np.ndarray:
        self.check_sonars(n_sonars)
        return _cached_lut(self, n_sonars, float(max_range))

    def _build(self, n_sonars: int, max_range: float) -> np.ndarray:
        sigma = _broadcast(self.sigma_m, n_sonars)
        bias = _broadcast(self.bias_m, n_sonars)
        return _gauss_lut(sigma, bias, range_step(max_range))

    def to_dict(self) -> dict:
        return {"model": self.model, "sigma_m": _jsonable(self.sigma_m), "bias_m": _jsonable(self.bias_m)}


@dataclass(frozen=True)
class BeamSensor(SensorModel):
    """Probabilistic Robotics' beam model (Table 6.1): a mixture of four ways a reading arises.

    z_hit: the echo of the nominal wall, N(nominal + bias_m, sigma_hit_m^2) truncated to
        [0, max_range]; z_short: an unexpected obstacle in front, exponential with rate
        lambda_short_per_m [1/m] on [0, nominal]; z_max: no echo, the maximum range exactly;
        z_rand: anything, uniform on [0, max_range]. The weights must sum to 1.
    """

    z_hit: float = 0.75
    z_short: float = 0.10
    z_max: float = 0.10
    z_rand: float = 0.05
    sigma_hit_m: float = 0.15
    lambda_short_per_m: float = 1.0
    bias_m: float = 0.0
    model: ClassVar[str] = "beam"

    def __post_init__(self) -> None:
        for f in fields(self):
            positive = f.name in ("sigma_hit_m", "lambda_short_per_m")
            value = _per_sonar(getattr(self, f.name), f.name, positive=positive)
            if isinstance(value, tuple):
                raise SensorModelError(f"sensor model: field '{f.name}': expected one number")
            if f.name.startswith("z_") and value < 0:
                raise SensorModelError(f"sensor model: field '{f.name}': {value!r} must be >= 0")
            object.__setattr__(self, f.name, value)
        total = self.z_hit + self.z_short + self.z_max + self.z_rand
        if abs(total - 1.0) > 1e-6:
            raise SensorModelError(f"sensor model: beam weights z_hit + z_short + z_max + z_rand = "
                                   f"{total:.6g}; expected them to sum to 1")

    def log_lut(self, n_sonars: int, max_range: float) -> np.ndarray:
        return _cached_lut(self, n_sonars, float(max_range))

    def _build(self, n_sonars: int, max_range: float) -> np.ndarray:
        one = np.empty((RANGE_BINS, RANGE_BINS))
        beam_log_rows(self, max_range, (0, RANGE_BINS), one)
        return np.broadcast_to(one, (n_sonars,) + one.shape)

    def to_dict(self) -> dict:
        return {"model": self.model, **{f.name: getattr(self, f.name) for f in fields(self)}}


#: nominal ranges [m] where the bands of RangeBeamSensor start, by default; the calibration's
#: residuals change most at short range (the cone reads short near edges), so bands are finer there
DEFAULT_BAND_EDGES_M = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


@dataclass(frozen=True)
class RangeBeamSensor(SensorModel):
    """The beam mixture with its parameters per sonar and per band of nominal range.

    What a calibration from a real ring's logs needs: the hit noise and bias grow with range,
    the chance of no echo (a smooth wall met at a glancing angle, a wide beam through a door)
    and of a short reading (the cone's edge meeting a nearer corner) depend on how far the
    wall is and on where the sonar points. band_edges_m: increasing nominal ranges [m], the
    first 0, where each band starts; a band runs to the next edge (the last to the maximum
    range), and one more band holds the cells whose nominal reading is the maximum range
    itself (no wall within range). sonars: per sonar, one BeamSensor per band
    (len(band_edges_m) + 1 of them), each a full mixture on its own; a single row serves every
    sonar of any ring. bearings_rad: where the sonars it was fitted on point (radians, robot
    frame, one per row; None: not known), so that ``for_ring`` can serve another ring.
    """

    band_edges_m: tuple[float, ...]
    sonars: tuple[tuple[BeamSensor, ...], ...]
    bearings_rad: tuple[float, ...] | None = None
    model: ClassVar[str] = "range_beam"

    def __post_init__(self) -> None:
        edges = _per_sonar(list(self.band_edges_m), "band_edges_m", positive=False)
        if edges[0] != 0.0 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise SensorModelError("sensor model: field 'band_edges_m': expected increasing ranges "
                                   f"starting at 0, got {list(edges)}")
        object.__setattr__(self, "band_edges_m", edges)
        if not isinstance(self.sonars, (list, tuple)) or not self.sonars:
            raise SensorModelError("sensor model: field 'sonars': expected a list of per-band lists, one per sonar")
        rows = []
        for i, bands in enumerate(self.sonars):
            if not isinstance(bands, (list, tuple)) or len(bands) != len(edges) + 1:
                raise SensorModelError(f"sensor model: field 'sonars': sonar {i}: expected "
                                       f"{len(edges) + 1} bands (one per edge and the no-wall band)")
            rows.append(tuple(b if isinstance(b, BeamSensor) else
                              _beam_from_dict(b, f"sensor model: sonars[{i}][{j}]") for j, b in enumerate(bands)))
        object.__setattr__(self, "sonars", tuple(rows))
        if self.bearings_rad is not None:
            bearings = _per_sonar(list(self.bearings_rad), "bearings_rad", positive=False)
            if len(bearings) != len(rows):
                raise SensorModelError(f"sensor model: field 'bearings_rad' has {len(bearings)} values; "
                                       f"expected one per row of 'sonars' ({len(rows)})")
            object.__setattr__(self, "bearings_rad", bearings)

    def without_bias(self) -> RangeBeamSensor:
        """The same mixture with every band's hit centred on the nominal range (bias 0)."""
        return replace(self, sonars=tuple(tuple(replace(b, bias_m=0.0) for b in row) for row in self.sonars))

    def check_sonars(self, n_sonars: int, *, source: str = "sensor model") -> None:
        if len(self.sonars) not in (1, n_sonars):
            known = "" if self.bearings_rad is None else " (for_ring maps them to the ring's mountings)"
            raise SensorModelError(f"{source}: field 'sonars' has {len(self.sonars)} values; "
                                   f"the robot has {n_sonars} sonars{known}")

    def for_ring(self, bearings_rad, *, source: str = "sensor model") -> RangeBeamSensor:
        """Each of the ring's sonars gets the row of the fitted sonar mounted nearest to it, a
        sonar at the back taking the front one it mirrors (bearing pi - b: a rear sonar at
        -150 degrees meets walls as the front one at -30 does, up to the robot's length).
        Without known bearings only a ring of the fitted size, or a single pooled row, is served."""
        target = [float(b) for b in bearings_rad]
        if len(self.sonars) == 1 or (len(self.sonars) == len(target) and (
                self.bearings_rad is None or np.allclose(self.bearings_rad, target, atol=1e-6))):
            return self
        if self.bearings_rad is None:
            raise SensorModelError(f"{source}: fitted on {len(self.sonars)} sonars whose mountings it does not "
                                   f"record (no 'bearings_rad'); the robot has {len(target)} sonars: refit it "
                                   "on this ring with `beliefbot calibrate`")
        rows = [self.sonars[nearest_mounting(b, self.bearings_rad)] for b in target]
        return RangeBeamSensor(self.band_edges_m, tuple(rows), tuple(target))

    def band_of(self, nominal_m: np.ndarray, max_range: float) -> np.ndarray:
        """Band index of nominal ranges [m], any shape: int ndarray, the same shape."""
        nominal = np.asarray(nominal_m, dtype=np.float64)
        band = np.searchsorted(np.asarray(self.band_edges_m), nominal, side="right") - 1
        return np.where(nominal >= max_range - range_step(max_range) / 2, len(self.band_edges_m), band)

    def band_rows(self, max_range: float) -> list[tuple[int, int]]:
        """The expected bins of each band as (first, past the last): a band's bins are
        consecutive, since bands follow the nominal range; an empty band is (e, e)."""
        band = self.band_of(np.arange(RANGE_BINS) * range_step(max_range), max_range)
        starts = np.searchsorted(band, np.arange(len(self.band_edges_m) + 2))
        return [(int(a), int(b)) for a, b in zip(starts, starts[1:])]

    def log_lut(self, n_sonars: int, max_range: float) -> np.ndarray:
        self.check_sonars(n_sonars)
        return _cached_lut(self, n_sonars, float(max_range))

    def _build(self, n_sonars: int, max_range: float) -> np.ndarray:
        out = np.empty((len(self.sonars), RANGE_BINS, RANGE_BINS))
        scratch = np.zeros((len(COMPONENTS), RANGE_BINS, RANGE_BINS))
        for i, bands in enumerate(self.sonars):
            for j, rows in enumerate(self.band_rows(max_range)):
                if rows[1] > rows[0]:
                    beam_log_rows(bands[j], max_range, rows, out[i], scratch)
        # one pooled row serves every sonar
        return np.broadcast_to(out, (n_sonars,) + out.shape[1:]) if len(self.sonars) == 1 else out

    def to_dict(self) -> dict:
        out = {"model": self.model, "band_edges_m": list(self.band_edges_m),
               "sonars": [[{k: v for k, v in b.to_dict().items() if k != "model"} for b in bands]
                          for bands in self.sonars]}
        if self.bearings_rad is not None:
            out["bearings_rad"] = list(self.bearings_rad)
        return out


def nearest_mounting(bearing_rad: float, fitted_rad) -> int:
    """Index of the fitted bearing nearest to ``bearing_rad`` or to its front-back mirror
    (pi - bearing), the direct match winning a tie; all radians."""
    def gap(a: float, b: float) -> float:
        return abs(math.remainder(a - b, 2 * math.pi))
    costs = [(min(gap(bearing_rad, f), gap(math.pi - bearing_rad, f)), gap(bearing_rad, f))
             for f in fitted_rad]
    return min(range(len(costs)), key=costs.__getitem__)


def _beam_from_dict(data, source: str) -> BeamSensor:
    if not isinstance(data, dict):
        raise SensorModelError(f"{source}: expected an object of beam parameters")
    return sensor_model_from_dict({"model": "beam", **data}, source=source)


def _models() -> dict[str, type[SensorModel]]:
    """The model classes by their "model" name (the adaptive one lives beside the learner it
    makes, and imports this module)."""
    from .adaptive import AdaptiveSensor
    return {"gauss": GaussianSensor, "beam": BeamSensor, "range_beam": RangeBeamSensor,
            "adaptive": AdaptiveSensor}

#: the lab's sonar model: independent Gaussians, sigma 0.5 m
LAB_SENSOR = GaussianSensor(sigma_m=0.5)


def _jsonable(value):
    return list(value) if isinstance(value, tuple) else value


@lru_cache(maxsize=16)
def _cached_lut(model: SensorModel, n_sonars: int, max_range: float) -> np.ndarray:
    if not (math.isfinite(max_range) and max_range > 0):
        raise SensorModelError(f"sensor model: max_range {max_range!r} must be a positive number")
    lut = np.ascontiguousarray(model._build(n_sonars, max_range), dtype=np.float64)
    lut.setflags(write=False)
    return lut


def sensor_model_from_dict(data, *, source: str = "sensor model") -> SensorModel:
    """A model from its dict form; errors name ``source`` and the offending field."""
    if not isinstance(data, dict):
        raise SensorModelError(f"{source}: expected a JSON object with a \"model\" field")
    models = _models()
    if "model" not in data:
        raise SensorModelError(f"{source}: missing field 'model'; expected one of {sorted(models)}")
    name = data["model"]
    cls = models.get(name) if isinstance(name, str) else None
    if cls is None:
        raise SensorModelError(f"{source}: field 'model' is {name!r}; expected one of {sorted(models)}")
    known = {f.name for f in fields(cls)}
    params = {k: v for k, v in data.items() if k != "model"}
    unknown = sorted(set(params) - known)
    if unknown:
        raise SensorModelError(f"{source}: unknown field '{unknown[0]}' for model '{name}'; "
                               f"expected some of {sorted(known)}")
    try:
        if cls is RangeBeamSensor and params.get("bearings_rad") is not None and not isinstance(
                params["bearings_rad"], (list, tuple)):
            raise SensorModelError(f"{source}: field 'bearings_rad': expected a list of bearings [rad]")
        return cls(**params)
    except SensorModelError as exc:
        raise SensorModelError(str(exc).replace("sensor model", source, 1)) from None


def load_sensor_model(path: str | Path) -> SensorModel:
    """Read a sensor model JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SensorModelError(f"{path}: cannot read sensor model ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise SensorModelError(f"{path}: not a sensor model (not UTF-8 text); expected a JSON file") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SensorModelError(f"{path}: not JSON (line {exc.lineno}: {exc.msg})") from None
    return sensor_model_from_dict(data, source=str(path))


#: the models a command line may name instead of a file
NAMED_MODELS = ("lab", "gauss", "beam", "calibrated", "adaptive")
#: the model ``calibrated`` names: a RangeBeamSensor fitted by ``beliefbot calibrate`` to simulated
#: runs on the realistic ring (how it was made: README, "The sensor model")
CALIBRATED_FILE = "sensor_calibrated.json"


def sensor_model_from_spec(spec: str, *, sigma_m: float | None = None,
                           n_sonars: int | None = None) -> SensorModel:
    """What a command line names: "lab" (the lab's Gaussian, sigma 0.5 m), "gauss" (the same
    Gaussian with ``sigma_m``), "beam" (Probabilistic Robotics' defaults), "calibrated" (the
    shipped CALIBRATED_FILE), "adaptive" (that mixture re-estimated during the run by the
    filter, adaptive.AdaptiveSensor with its default settings, weighed against the same
    mixture without its biases), or the path of a model file
    (checked against ``n_sonars`` when given, the file named on error)."""
    if spec in ("lab", "gauss"):
        if spec == "lab" and sigma_m is not None:
            raise SensorModelError("--sigma goes with --sensor-model gauss; lab is sigma 0.5 m as the lab has it")
        return LAB_SENSOR if sigma_m is None else GaussianSensor(sigma_m=sigma_m)
    if sigma_m is not None:
        raise SensorModelError(f"--sigma goes with --sensor-model gauss, not {spec}")
    if spec == "beam":
        return BeamSensor()
    if spec == "calibrated":
        with resources.as_file(resources.files("beliefbot.localization") / CALIBRATED_FILE) as path:
            return load_sensor_model(path)
    if spec == "adaptive":
        from .adaptive import AdaptiveSensor
        calibrated = sensor_model_from_spec("calibrated")
        return AdaptiveSensor(calibrated, alternatives=(calibrated.without_bias(),))
    model = load_sensor_model(spec)
    if n_sonars is not None and (not isinstance(model, RangeBeamSensor) or model.bearings_rad is None):
        model.check_sonars(n_sonars, source=spec)
    return model


def save_sensor_model(path: str | Path, model: SensorModel) -> None:
    """Write ``model`` as JSON to ``path``, all or nothing."""
    write_text_atomic(path, json.dumps(model.to_dict(), indent=2) + "\n")


# -- the tables -------------------------------------------------------------------------------

@numba.njit(cache=True)
def _log_q(x: float) -> float:
    """log of the standard normal upper tail Q(x) = Pr(N(0,1) > x), for x >= 0, never -inf."""
    if x < 30.0:
        return math.log(0.5 * math.erfc(x / math.sqrt(2.0)))
    # asymptotic series (error below 1e-10 relative at x = 30)
    x2 = x * x
    return (-0.5 * x2 - math.log(x) - 0.5 * math.log(2.0 * math.pi)
            + math.log1p(-1.0 / x2 + 3.0 / (x2 * x2) - 15.0 / (x2 * x2 * x2)))


@numba.njit(cache=True)
def _log_normal_mass(a: float, b: float) -> float:
    """log Pr(a < N(0,1) < b) for a < b (either may be infinite), accurate far in the tails."""
    if a >= 0.0:
        lo, hi = a, b
    elif b <= 0.0:
        lo, hi = -b, -a
    else:  # the interval straddles 0: 1 - Q(-a) - Q(b), no cancellation
        return math.log(1.0 - 0.5 * math.erfc(-a / math.sqrt(2.0)) - 0.5 * math.erfc(b / math.sqrt(2.0)))
    # Q(lo) - Q(hi) with 0 <= lo < hi
    lq_lo = _log_q(lo)
    if hi == math.inf:
        return lq_lo
    d = _log_q(hi) - lq_lo
    return lq_lo + math.log(-math.expm1(d))


@numba.njit(cache=True)
def _bin_edges(step: float, k: int) -> tuple[float, float]:
    lo = 0.0 if k == 0 else (k - 0.5) * step
    hi = (RANGE_BINS - 1) * step if k == RANGE_BINS - 1 else (k + 0.5) * step
    return lo, hi


@numba.njit(cache=True)
def _gauss_lut(sigma: np.ndarray, bias: np.ndarray, step: float) -> np.ndarray:
    n = sigma.shape[0]
    out = np.empty((n, RANGE_BINS, RANGE_BINS))
    for i in range(n):
        for e in range(RANGE_BINS):
            mu = e * step + bias[i]
            for k in range(RANGE_BINS):
                lo, hi = _bin_edges(step, k)
                # clipped to [0, max]: the end bins take the tails
                a = -math.inf if k == 0 else (lo - mu) / sigma[i]
                b = math.inf if k == RANGE_BINS - 1 else (hi - mu) / sigma[i]
                out[i, e, k] = max(_log_normal_mass(a, b), LOG_FLOOR)
    return out


#: the beam mixture's components, in the order of the first axis of ``beam_components``' tables
COMPONENTS = ("rand", "hit", "short", "max")


def beam_components(beam: BeamSensor, max_range: float, rows: tuple[int, int] = (0, RANGE_BINS),
                    out: np.ndarray | None = None) -> np.ndarray:
    """Each component's share of Pr(observed bin | expected bin) under ``beam``: ndarray
    (4, 256, 256) float64 [component (COMPONENTS order), expected bin, observed bin], each
    already weighted by its z, so that they add up to the model's probability. Only the
    expected bins rows[0] <= e < rows[1] are filled (in ``out``, if given)."""
    if out is None:
        out = np.zeros((len(COMPONENTS), RANGE_BINS, RANGE_BINS))
    _beam_components_into(beam.z_hit, beam.z_short, beam.z_max, beam.z_rand, beam.sigma_hit_m,
                          beam.lambda_short_per_m, beam.bias_m, range_step(max_range), rows[0], rows[1], out)
    return out


@numba.njit(cache=True)
def _edge_log_mass(edge_x, edge_log_q, k):
    """``_log_normal_mass(edge_x[k], edge_x[k + 1])`` from the edges' log Q(|x|), the same bits."""
    a, b = edge_x[k], edge_x[k + 1]
    if a >= 0.0:
        return edge_log_q[k] + math.log(-math.expm1(edge_log_q[k + 1] - edge_log_q[k]))
    if b <= 0.0:
        return edge_log_q[k + 1] + math.log(-math.expm1(edge_log_q[k] - edge_log_q[k + 1]))
    return _log_normal_mass(a, b)


@numba.njit(cache=True)
def _beam_components_into(z_hit, z_short, z_max, z_rand, sigma, lam, bias, step, e_lo, e_hi, out):
    zmax_m = (RANGE_BINS - 1) * step
    # the smallest share the other components give a bin (the random one's, over the narrowest
    # bin, half a step), or the table's floor: a hit share under 1e-20 of it cannot change the
    # bin's sum, so the hit is only evaluated within ``reach`` sigmas of its mean (below)
    smallest = max(z_rand * 0.5 * step / zmax_m, FACTOR_FLOOR)
    # each bin's edges and exp(-lam * edge), the same for every expected bin
    lo_m = np.empty(RANGE_BINS)
    hi_m = np.empty(RANGE_BINS)
    decay_lo = np.empty(RANGE_BINS)
    decay_hi = np.empty(RANGE_BINS)
    edge_x = np.empty(RANGE_BINS + 1)
    edge_log_q = np.empty(RANGE_BINS + 1)
    for k in range(RANGE_BINS):
        lo_m[k], hi_m[k] = _bin_edges(step, k)
        decay_lo[k], decay_hi[k] = math.exp(-lam * lo_m[k]), math.exp(-lam * hi_m[k])
    for e in range(e_lo, e_hi):
        mu = e * step + bias
        nominal = e * step
        # the hit Gaussian is truncated to [0, max]: its mass there normalises it
        hit_total = math.exp(_log_normal_mass(-mu / sigma, (zmax_m - mu) / sigma))
        short_total = -math.expm1(-lam * nominal)
        decay_nominal = math.exp(-lam * nominal)
        k_lo, k_hi = RANGE_BINS, -1
        if hit_total > 0.0 and z_hit > 0.0:
            # Q(x) <= exp(-x^2 / 2) / 2, so beyond ``reach`` sigmas a bin's hit share is below
            # smallest * exp(-46) (1e-20 of it)
            target = math.log(smallest) - 46.0 - math.log(z_hit) + math.log(hit_total)
            k_lo, k_hi = 0, RANGE_BINS - 1
            if target < 0.0:
                reach = math.sqrt(-2.0 * target) * sigma
                k_lo = int(max(0.0, math.floor((mu - reach) / step - 0.5)))
                k_hi = int(min(RANGE_BINS - 1.0, math.ceil((mu + reach) / step + 0.5)))
        # log Q(|x|) at each edge x of the window, standardised: shared by the bins either side
        # (``_log_normal_mass``, bin by bin, would compute each twice)
        for k in range(k_lo, k_hi + 2):
            x = ((lo_m[k] if k < RANGE_BINS else hi_m[RANGE_BINS - 1]) - mu) / sigma
            edge_x[k], edge_log_q[k] = x, _log_q(abs(x))
        for k in range(RANGE_BINS):
            lo, hi = lo_m[k], hi_m[k]
            out[0, e, k] = z_rand * (hi - lo) / zmax_m
            out[1, e, k] = 0.0
            if k_lo <= k <= k_hi:
                out[1, e, k] = z_hit * math.exp(_edge_log_mass(edge_x, edge_log_q, k)) / hit_total
            out[2, e, k] = 0.0
            if nominal == 0.0:
                if k == 0:
                    out[2, e, k] = z_short
            elif lo < nominal:
                out[2, e, k] = z_short * (decay_lo[k] - (decay_hi[k] if hi < nominal else decay_nominal)) / short_total
            out[3, e, k] = z_max if k == RANGE_BINS - 1 else 0.0


@numba.njit(cache=True)
def _log_of_sum(components, e_lo, e_hi, out):
    """out[e, k] = log of the components' sum (in COMPONENTS order), at least LOG_FLOOR."""
    for e in range(e_lo, e_hi):
        for k in range(RANGE_BINS):
            p = components[0, e, k] + components[1, e, k] + components[2, e, k] + components[3, e, k]
            out[e, k] = max(math.log(p), LOG_FLOOR) if p > 0.0 else LOG_FLOOR


def components_log(components: np.ndarray, rows: tuple[int, int], out: np.ndarray) -> None:
    """Fill out[e, :] (a (256, 256) float64 table) with the log of the components' sum
    (``beam_components``' (4, 256, 256)), at least LOG_FLOOR, for rows[0] <= e < rows[1]."""
    _log_of_sum(components, rows[0], rows[1], out)


def beam_log_rows(beam: BeamSensor, max_range: float, rows: tuple[int, int], out: np.ndarray,
                  scratch: np.ndarray | None = None) -> None:
    """Fill out[e, :] (a (256, 256) float64 table) with log Pr(observed bin | e) under ``beam``
    for the expected bins rows[0] <= e < rows[1]; scratch: a (4, 256, 256) buffer to reuse."""
    components_log(beam_components(beam, max_range, rows, scratch), rows, out)
