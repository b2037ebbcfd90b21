"""A sonar model that learns its mixture during a run, from the filter's own belief (no truth).

``AdaptiveSensor`` starts from a beam mixture per band of nominal range (a RangeBeamSensor) and
re-estimates, in each band, the four weights (z_hit, z_short, z_max, z_rand), the hit's bias and
spread and the short readings' rate by expectation-maximisation, as Probabilistic Robotics
learns the beam model's parameters from data (Table 6.2), with the truth it assumes replaced by
the filter's posterior. After each correct whose belief is concentrated (the estimate's
neighbourhood holds at least ``min_mass`` of it), ``MixtureLearner.observe`` takes the cells of
that neighbourhood with their posterior weights (the particle filter: its particles there with
their weights from before the reading; mcl.ParticleFilter._learn says why) and, for every
sonar, each component's responsibility for the reading at each cell's nominal range:

    r_j(e, k) = c_j(e, k) / sum_j' c_j'(e, k)            c_j: component j's share (sensor.beam_components)

and adds them, weighted by the cell's share of the neighbourhood, to the band's sufficient
statistics: W (readings), R_j (responsibilities), H1 and H2 (the hit responsibilities times the
residual k - e and its square, in metres), S (the short responsibilities times the reading).
Every ``refit_every`` observed updates the M-step sets, with the starting mixture counting as
``prior_readings`` readings of each band (so a band the robot has hardly seen keeps it):

    z_j = (R_j + n0 z0_j) / (W + n0)
    bias = (H1 + n0 z0_hit bias0) / (R_hit + n0 z0_hit)
    sigma^2 = (H2 + n0 z0_hit (sigma0^2 + bias0^2)) / (R_hit + n0 z0_hit) - bias^2
    lambda = (R_short + n0 z0_short) / (S + n0 z0_short / lambda0)

and the filter's table is rebuilt from the new mixture. Nothing is learnt while the belief is
spread (the neighbourhood's cells disagree about what the reading should be), and a wrong but
concentrated belief (just after a kidnapping) teaches the model only what the prior and the
readings already counted let it: the statistics are the whole run's, so a few wrong updates are
a small share of them.

One thing the filter's own belief cannot teach well is a bias: with the sonars facing mostly
one way, a ring that reads every wall 8 cm short is explained nearly as well by a robot 8 cm
further on, so the learnt bias stays near wherever it started. The model may therefore start
from several mixtures (``base`` and the ``alternatives``; the default: the calibrated mixture,
whose biases are our simulator's, and the same mixture with none). The learner runs the EM
above for each start on the same cells, and weighs the starts as hypotheses by the evidence of
the readings it learns from, with equal prior odds (Bayesian model selection):

    log Z_h += log sum_m w_m p_h(o | m)       w_m: the cells' weights from before the reading

(the grid's posterior weights w_m ~ w'_m p_c(o | m) under the start c in use are undone by
dividing by p_c, which every start shares). The filter uses the table of one start, first the
base's, and takes another's once that one's Z_h beats the start in use by a Bayes factor of 100
(SWITCH_LOG_BAYES_FACTOR). Not at the first lead: the cells are where the belief under the start
in use put them, and that favours it (replays of simulated office runs with either start held in
use gave that start the better evidence). A start that wins on the other's belief, decisively,
explains the readings better; the bias changes with range and bearing, which no single shift of
the pose explains.

The model is a frozen spec, as every SensorModel (its JSON names the starting mixture and the
settings); the learning state is the filter's, in the MixtureLearner it asks for. A replay of a
log therefore learns the same mixture as the run did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from .sensor import (COMPONENTS, DEFAULT_BAND_EDGES_M, RANGE_BINS, BeamSensor, RangeBeamSensor, SensorModel,
                     SensorModelError, beam_components, components_log, range_step, sensor_model_from_dict)

#: the smallest weight a component keeps (so a mixture never rules a reading out) and the
#: bounds of the learnt hit spread [m] and short rate [1/m]
MIN_WEIGHT = 1e-3
MIN_SIGMA_M = 0.01
LAMBDA_RANGE_PER_M = (0.05, 50.0)
_HIT, _SHORT = COMPONENTS.index("hit"), COMPONENTS.index("short")
#: the log Bayes factor by which another start must beat the one in use, on the belief that one
#: shaped, for the filter to take its table: a factor of 100, "decisive" on Jeffreys' scale
SWITCH_LOG_BAYES_FACTOR = math.log(100.0)


@dataclass(frozen=True)
class AdaptiveSensor(SensorModel):
    """A RangeBeamSensor whose mixture the filter re-estimates from its own posterior during a
    run (module docstring).

    base: the starting mixture (a RangeBeamSensor; a BeamSensor is taken as the same mixture in
    every band of DEFAULT_BAND_EDGES_M). alternatives: other starting mixtures, each learnt
    beside the base and weighed against it by the readings' evidence (module docstring), with
    the base's bands and rows. prior_readings: how many readings the starting mixture
    counts as, in each band (> 0). min_mass: the share of the belief the estimate's
    neighbourhood must hold for an update to be learnt from, in (0, 1]. refit_every: the table
    is rebuilt after this many learnt updates (>= 1).
    """

    base: RangeBeamSensor
    prior_readings: float = 100.0
    min_mass: float = 0.5
    refit_every: int = 5
    alternatives: tuple[RangeBeamSensor, ...] = ()
    model: ClassVar[str] = "adaptive"

    def __post_init__(self) -> None:
        base = _mixture(self.base, "base")
        if not isinstance(self.alternatives, (list, tuple)):
            raise SensorModelError(f"sensor model: field 'alternatives' is {self.alternatives!r}; expected a list "
                                   "of beam mixtures")
        alternatives = tuple(_mixture(m, f"alternatives[{n}]") for n, m in enumerate(self.alternatives))
        for n, m in enumerate(alternatives):
            if m.band_edges_m != base.band_edges_m or len(m.sonars) != len(base.sonars):
                raise SensorModelError(f"sensor model: field 'alternatives[{n}]' has {len(m.sonars)} rows of bands "
                                       f"from {list(m.band_edges_m)} m; expected the base's {len(base.sonars)} "
                                       f"rows from {list(base.band_edges_m)} m")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "alternatives", alternatives)
        checks = (("prior_readings", self.prior_readings, lambda v: v > 0, "a positive number"),
                  ("min_mass", self.min_mass, lambda v: 0 < v <= 1, "a number in (0, 1]"),
                  ("refit_every", self.refit_every, lambda v: isinstance(v, int) and v >= 1, "an integer >= 1"))
        for name, value, ok, expected in checks:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or not ok(value):
                raise SensorModelError(f"sensor model: field '{name}' is {value!r}; expected {expected}")

    def log_lut(self, n_sonars: int, max_range: float) -> np.ndarray:
        """The starting mixture's table; the filter's learner replaces it as it learns."""
        return self.base.log_lut(n_sonars, max_range)

    def check_sonars(self, n_sonars: int, *, source: str = "sensor model") -> None:
        self.base.check_sonars(n_sonars, source=source)

    def for_ring(self, bearings_rad, *, source: str = "sensor model") -> AdaptiveSensor:
        base = self.base.for_ring(bearings_rad, source=source)
        alternatives = tuple(m.for_ring(bearings_rad, source=source) for m in self.alternatives)
        if base is self.base and all(a is b for a, b in zip(alternatives, self.alternatives)):
            return self
        return replace(self, base=base, alternatives=alternatives)

    @property
    def starts(self) -> tuple[RangeBeamSensor, ...]:
        """The starting mixtures the learner weighs: the base, then the alternatives."""
        return (self.base,) + self.alternatives

    def learner(self, n_sonars: int, max_range: float) -> MixtureLearner:
        """A fresh learner for a filter of ``n_sonars`` sonars up to ``max_range`` [m]."""
        return MixtureLearner(self, n_sonars, float(max_range))

    def to_dict(self) -> dict:
        out = {"model": self.model, "base": self.base.to_dict(), "prior_readings": self.prior_readings,
               "min_mass": self.min_mass, "refit_every": self.refit_every}
        if self.alternatives:
            out["alternatives"] = [m.to_dict() for m in self.alternatives]
        return out


def _mixture(model, field_name: str) -> RangeBeamSensor:
    """``model`` (a SensorModel or its JSON dict) as a RangeBeamSensor: a BeamSensor is the same
    mixture in every band of DEFAULT_BAND_EDGES_M; anything else is refused, naming the field."""
    if isinstance(model, dict):
        model = sensor_model_from_dict(model, source=f"sensor model: field '{field_name}'")
    if isinstance(model, BeamSensor):
        model = RangeBeamSensor(DEFAULT_BAND_EDGES_M, ((model,) * (len(DEFAULT_BAND_EDGES_M) + 1),))
    if not isinstance(model, RangeBeamSensor):
        raise SensorModelError(f"sensor model: field '{field_name}': a {model.model!r} model; expected a beam "
                               "mixture ('beam' or 'range_beam') to adapt")
    return model


@dataclass
class _Stats:
    """Sufficient statistics per (row, band): arrays (n_rows, n_bands), and R (n_rows, n_bands, 4)."""

    W: np.ndarray
    R: np.ndarray
    H1: np.ndarray
    H2: np.ndarray
    S: np.ndarray

    @classmethod
    def zeros(cls, rows: int, bands: int) -> _Stats:
        z = np.zeros((rows, bands))
        return cls(z.copy(), np.zeros((rows, bands, len(COMPONENTS))), z.copy(), z.copy(), z.copy())


class _Hypothesis:
    """One starting mixture's EM: its statistics, its current mixture and components per row,
    and the log evidence of the readings it has learnt from (up to a constant all share)."""

    def __init__(self, start: RangeBeamSensor, rows: int, bands: int):
        self.start = start
        self.stats = _Stats.zeros(rows, bands)
        self.log_evidence = 0.0
        self.mixture: RangeBeamSensor = start
        self.components = np.zeros(0)


@dataclass
class MixtureLearner:
    """The learning state of one filter's AdaptiveSensor: an EM per starting mixture (the
    base, then the alternatives), each with its statistics, its mixture and the evidence of
    the readings under it; the filter's table is the mixture of the start in use (the base's,
    until another beats it decisively: module docstring).

    One row of mixtures per sonar if the starting model has one per sonar, else one row that
    every sonar's readings teach. ``observe`` returns the new table when the mixture in use
    changes (a refit, or another start taking over), else None.
    """

    spec: AdaptiveSensor
    n_sonars: int
    max_range: float
    #: updates learnt from so far, and how many of them since the last refit
    learnt: int = 0
    _since: int = 0
    _hypotheses: list[_Hypothesis] = field(init=False)
    _chosen: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        base = self.spec.base
        base.check_sonars(self.n_sonars)
        self._rows = len(base.sonars)
        self._band_rows = base.band_rows(self.max_range)
        band = np.zeros(RANGE_BINS, dtype=np.intp)
        for j, (a, b) in enumerate(self._band_rows):
            band[a:b] = j
        self._band_of_bin = band
        self._step = range_step(self.max_range)
        self._hypotheses = [_Hypothesis(m, self._rows, len(self._band_rows)) for m in self.spec.starts]
        for h in self._hypotheses:
            h.components = self._components_of(h.start)

    @property
    def mixture(self) -> RangeBeamSensor:
        """The mixture in use: the chosen start's, as learnt so far."""
        return self._hypotheses[self._chosen].mixture

    @property
    def chosen(self) -> int:
        """Which start the mixture in use grew from: 0 the base, n the alternative n - 1."""
        return self._chosen

    @property
    def log_evidence(self) -> tuple[float, ...]:
        """Per start, the log evidence of the readings learnt from under its mixture, less the
        chosen one's (so the chosen start's is 0 and the others' are log Bayes factors)."""
        ref = self._hypotheses[self._chosen].log_evidence
        return tuple(h.log_evidence - ref for h in self._hypotheses)

    def _components_of(self, mixture: RangeBeamSensor) -> np.ndarray:
        """``mixture``'s four components per row: ndarray (rows, 4, 256, 256)."""
        comps = np.zeros((self._rows, len(COMPONENTS), RANGE_BINS, RANGE_BINS))
        for i, bands in enumerate(mixture.sonars):
            for j, rows in enumerate(self._band_rows):
                if rows[1] > rows[0]:
                    beam_components(bands[j], self.max_range, rows, comps[i])
        return comps

    def refit(self) -> np.ndarray:
        """The M-step of every start from its statistics so far; the new table in use
        (n_sonars, 256, 256)."""
        self._since = 0
        for h in self._hypotheses:
            h.mixture = self._refit(h)
            h.components = self._components_of(h.mixture)
        return self._table()

    def _table(self) -> np.ndarray:
        """The chosen start's table from its components: (n_sonars, 256, 256), read-only."""
        comps = self._hypotheses[self._chosen].components
        lut = np.empty((self._rows, RANGE_BINS, RANGE_BINS))
        for i in range(self._rows):
            components_log(comps[i], (0, RANGE_BINS), lut[i])
        lut = np.ascontiguousarray(np.broadcast_to(lut, (self.n_sonars,) + lut.shape[1:]))
        lut.setflags(write=False)
        return lut

    def observe(self, expected: np.ndarray, weights: np.ndarray, observed: np.ndarray, *,
                corrected: bool) -> np.ndarray | None:
        """Learn from one corrected update.

        expected: ndarray (m, n_sonars) uint8, the nominal range bins of the m cells (or
        particles) of the estimate's neighbourhood; weights: ndarray (m,), their mass (a share of
        the whole belief); corrected: True if the weights already hold this reading's
        likelihood under the table in use (the grid's posterior), False if they are from before
        it (the particles' predicted weights); observed: ndarray (n_sonars,) uint8, the
        reading's bins. Returns the new table (n_sonars, 256, 256) if the mixture in use
        changed, else None.
        """
        weights = np.asarray(weights, dtype=np.float64)
        mass = float(weights.sum())
        if not mass >= self.spec.min_mass:
            return None
        w = weights / mass
        e = np.asarray(expected, dtype=np.intp)
        k = np.asarray(observed, dtype=np.intp)
        log_lik = [self._learn(h, e, k, w) for h in self._hypotheses]
        if len(self._hypotheses) > 1:
            self._weigh(log_lik, w, corrected)
        self.learnt += 1
        self._since += 1
        chosen = self._chosen
        evidence = [h.log_evidence for h in self._hypotheses]
        best = int(np.argmax(evidence))
        if evidence[best] - evidence[chosen] > SWITCH_LOG_BAYES_FACTOR:
            self._chosen = best
        if self._since >= self.spec.refit_every:
            return self.refit()
        return self._table() if self._chosen != chosen else None

    def _learn(self, h: _Hypothesis, e: np.ndarray, k: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The E-step of one start: add the cells' responsibilities under its mixture to its
        statistics. Returns each cell's log likelihood of the reading under it: ndarray (m,)."""
        st = h.stats
        residual = (k[None, :] - e) * self._step                        # (m, n) metres
        log_lik = np.zeros(len(w))
        nb = st.W.shape[1]
        for i in range(self.n_sonars):
            row = 0 if self._rows == 1 else i
            c = h.components[row][:, e[:, i], k[i]]                      # (4, m)
            p = c.sum(axis=0)
            ok = p > 0
            with np.errstate(divide="ignore"):
                log_lik += np.log(p)
            resp = np.divide(c, p, out=np.zeros_like(c), where=ok)
            band = self._band_of_bin[e[:, i]]
            st.W[row] += np.bincount(band, weights=w, minlength=nb)
            for j in range(len(COMPONENTS)):
                st.R[row, :, j] += np.bincount(band, weights=w * resp[j], minlength=nb)
            hit = w * resp[_HIT]
            st.H1[row] += np.bincount(band, weights=hit * residual[:, i], minlength=nb)
            st.H2[row] += np.bincount(band, weights=hit * residual[:, i] ** 2, minlength=nb)
            st.S[row] += np.bincount(band, weights=w * resp[_SHORT] * (k[i] * self._step), minlength=nb)
        return log_lik

    def _weigh(self, log_lik: list[np.ndarray], w: np.ndarray, corrected: bool) -> None:
        """Add to each start's log evidence the log probability of the reading under it, over
        the neighbourhood: log sum_m w_m p_h(o | m) with the weights from before the reading.
        Corrected weights are w_m ~ before_m p_c(o | m) under the chosen start c, so for them
        log sum_m w_m p_h(o | m) / p_c(o | m) is the same sum less log p_c(o), which all
        starts share."""
        ref = log_lik[self._chosen] if corrected else 0.0
        with np.errstate(divide="ignore"):
            log_w = np.log(w)
        for h, ll in zip(self._hypotheses, log_lik):
            terms = log_w + ll - ref
            terms = terms[np.isfinite(terms)]
            h.log_evidence += float(np.logaddexp.reduce(terms)) if len(terms) else -math.inf

    def _refit(self, h: _Hypothesis) -> RangeBeamSensor:
        """The M-step of one start: each (row, band)'s mixture from its statistics and the prior."""
        st, n0, base = h.stats, float(self.spec.prior_readings), h.start
        rows = []
        for i in range(self._rows):
            bands = []
            for j, b0 in enumerate(base.sonars[i]):
                if st.W[i, j] == 0.0:  # nothing seen in this band: the start, as it was
                    bands.append(b0)
                    continue
                z0 = np.array([b0.z_rand, b0.z_hit, b0.z_short, b0.z_max])
                z = np.maximum((st.R[i, j] + n0 * z0) / (st.W[i, j] + n0), MIN_WEIGHT)
                z /= z.sum()
                a = st.R[i, j, _HIT] + n0 * b0.z_hit
                if a > 0:
                    bias = (st.H1[i, j] + n0 * b0.z_hit * b0.bias_m) / a
                    var = (st.H2[i, j] + n0 * b0.z_hit * (b0.sigma_hit_m ** 2 + b0.bias_m ** 2)) / a - bias ** 2
                    sigma = max(math.sqrt(max(var, 0.0)), MIN_SIGMA_M)
                else:
                    bias, sigma = b0.bias_m, b0.sigma_hit_m
                shorts = st.R[i, j, _SHORT] + n0 * b0.z_short
                mean_short = st.S[i, j] + n0 * b0.z_short / b0.lambda_short_per_m
                lam = b0.lambda_short_per_m if not (shorts > 0 and mean_short > 0) else \
                    float(np.clip(shorts / mean_short, *LAMBDA_RANGE_PER_M))
                bands.append(BeamSensor(z_hit=float(z[1]), z_short=float(z[2]), z_max=float(z[3]),
                                        z_rand=float(1.0 - z[1] - z[2] - z[3]), sigma_hit_m=sigma,
                                        lambda_short_per_m=lam, bias_m=float(bias)))
            rows.append(tuple(bands))
        return RangeBeamSensor(base.band_edges_m, tuple(rows), base.bearings_rad)
