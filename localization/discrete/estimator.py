"""A Bayes filter over any finite set of states, with actions and observations.

The lab's generic estimator: a transition model ``T(s_j, a, s_i) = Pr(S_{t+1} = s_i | S_t = s_j,
A_t = a)`` and an observation model ``O(s, o) = Pr(O = o | S = s)``, evaluated once into arrays,
then updated with vectorised numpy. States, actions and observations are any hashable values
(ints, strings, tuples). A model with no actions (a patient watched over time, say) still has
one transition, ``T(s_j, None, s_i)``: the change of state while time passes between two
observations, applied by ``update_action()`` with no action. The dense transition array suits
up to a few thousand states; the pose grid of the robot has its own filter.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import TextIO

import numpy as np

from ..errors import LocalizationError

log = logging.getLogger(__name__)

#: how far a row of probabilities may stray from summing to 1
SUM_TOLERANCE = 1e-9

ON_IMPOSSIBLE = ("raise", "reset")


class EstimatorError(LocalizationError):
    """Root of the estimator's errors."""


class ModelError(EstimatorError):
    """A transition model, observation model or prior that is not a probability distribution."""


class UnknownValueError(EstimatorError):
    """A state, action or observation that the estimator was not built with."""


class ImpossibleObservation(EstimatorError):
    """An observation with probability zero under every state the belief allows."""


def _show(value) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def check_probability_rows(p: np.ndarray, entry: Callable[[tuple[int, ...]], str],
                           row: Callable[[tuple[int, ...]], str], tol: float = SUM_TOLERANCE) -> None:
    """Raise ModelError unless every entry of ``p`` is finite and >= 0 and every last-axis row sums to 1.

    p: ndarray, shape (..., k). ``entry(index)`` names one entry and ``row(index[:-1])`` one
    row in the message, so that it says which probability is wrong.
    """
    for bad, what in ((~np.isfinite(p), "is not a finite probability"), (p < 0, "is negative")):
        where = np.argwhere(bad)
        if len(where):
            i = tuple(int(k) for k in where[0])
            raise ModelError(f"{entry(i)} = {float(p[i]):.12g} {what}")
    sums = p.sum(axis=-1)
    where = np.argwhere(np.abs(sums - 1.0) > tol)
    if len(where):
        i = tuple(int(k) for k in where[0])
        raise ModelError(f"{row(i)} sums to {sums[i]:.12g}, expected 1 (within {tol:g})")


def _labels(values: Sequence[Hashable], kind: str, *, allow_empty: bool = False) -> tuple:
    values = tuple(values)
    if not values and not allow_empty:
        raise ModelError(f"{kind}: at least one is needed")
    seen = set()
    for v in values:
        try:
            if v in seen:
                raise ModelError(f"{kind}: {_show(v)} appears more than once")
        except TypeError:
            raise ModelError(f"{kind}: {v!r} is not hashable") from None
        seen.add(v)
    return values


def _evaluate(model: Callable, args: Sequence[tuple], name: str) -> np.ndarray:
    values = np.empty(len(args), dtype=np.float64)
    for k, a in enumerate(args):
        v = model(*a)
        try:
            values[k] = float(v)
        except (TypeError, ValueError):
            raise ModelError(f"{name}({', '.join(_show(x) for x in a)}) returned {v!r}, "
                             "expected a probability") from None
    return values


class StateEstimator:
    """A discrete Bayes filter: a belief over ``states`` updated by actions and observations.

    transition: ``T(s_j, a, s_i)`` -> Pr(next state s_i | state s_j, action a).
    observation: ``O(s, o)`` -> Pr(observation o | state s).
    Both are called once per combination at construction and kept as arrays: ``T`` of shape
    (n_actions, n_states, n_states), ``T[a, j, i]``, and ``O`` of shape (n_states, n_obs),
    float64. ``actions`` may be empty for a model with none: its one transition, the passive
    step of time passing, is ``T(s_j, None, s_i)``, kept as ``T`` of shape (1, n_states,
    n_states) and applied by ``update_action()``. ``from_arrays`` takes the arrays directly.

    on_impossible: what ``update_observation`` does with an observation that has probability
    zero under every state the belief allows. ``"raise"`` (the default) raises
    ImpossibleObservation and leaves the belief as it was; ``"reset"`` restarts from the prior
    (the last one set) and folds the observation into it, counting the restart in
    ``restarts``; ``log_evidence`` then counts from the restart. The belief starts uniform.
    """

    def __init__(self, states: Sequence[Hashable], actions: Sequence[Hashable],
                 observations: Sequence[Hashable], transition: Callable[[Hashable, Hashable, Hashable], float],
                 observation: Callable[[Hashable, Hashable], float], *, on_impossible: str = "raise"):
        states = _labels(states, "states")
        actions = _labels(actions, "actions", allow_empty=True)
        observations = _labels(observations, "observations")
        steps = actions or (None,)
        T = _evaluate(transition, [(sj, a, si) for a in steps for sj in states for si in states], "T")
        O = _evaluate(observation, [(s, o) for s in states for o in observations], "O")
        self._setup(states, actions, observations,
                    T.reshape(len(steps), len(states), len(states)),
                    O.reshape(len(states), len(observations)), on_impossible)

    @classmethod
    def from_arrays(cls, states: Sequence[Hashable], actions: Sequence[Hashable],
                    observations: Sequence[Hashable], T: np.ndarray, O: np.ndarray, *,
                    on_impossible: str = "raise") -> StateEstimator:
        """An estimator from ``T`` (n_actions, n_states, n_states), ``T[a, j, i]`` = Pr(s_i | s_j, a),
        (1, n_states, n_states) for a model with no actions, and ``O`` (n_states, n_obs) = Pr(o | s);
        both are copied."""
        self = cls.__new__(cls)
        states = _labels(states, "states")
        actions = _labels(actions, "actions", allow_empty=True)
        observations = _labels(observations, "observations")
        try:
            T = np.array(T, dtype=np.float64)
            O = np.array(O, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"T and O must be arrays of probabilities ({exc})") from None
        for name, arr, shape in (("T", T, (max(len(actions), 1), len(states), len(states))),
                                 ("O", O, (len(states), len(observations)))):
            if arr.shape != shape:
                raise ModelError(f"{name} has shape {arr.shape}, expected {shape} for "
                                 f"{len(states)} states, {len(actions)} actions, {len(observations)} observations")
        self._setup(states, actions, observations, T, O, on_impossible)
        return self

    def _setup(self, states, actions, observations, T, O, on_impossible) -> None:
        if on_impossible not in ON_IMPOSSIBLE:
            raise EstimatorError(f"on_impossible={on_impossible!r}: expected one of {ON_IMPOSSIBLE}")
        s, o = (lambda i: _show(states[i])), (lambda i: _show(observations[i]))
        a = (lambda i: _show(actions[i])) if actions else (lambda i: "no action")
        check_probability_rows(
            T, lambda i: f"transition model: T({s(i[1])}, {a(i[0])}, {s(i[2])})",
            lambda i: f"transition model: Pr(next state | {s(i[1])}, {a(i[0])})")
        check_probability_rows(
            O, lambda i: f"observation model: O({s(i[0])}, {o(i[1])})",
            lambda i: f"observation model: Pr(observation | {s(i[0])})")
        self.states, self.actions, self.observations = states, actions, observations
        self._state_index = {v: k for k, v in enumerate(states)}
        self._action_index = {v: k for k, v in enumerate(actions)}
        self._obs_index = {v: k for k, v in enumerate(observations)}
        T.setflags(write=False)
        O.setflags(write=False)
        self.T, self.O = T, O
        self.on_impossible = on_impossible
        self.restarts = 0
        self.set_uniform()

    # -- the prior -------------------------------------------------------------------------

    def set_uniform(self) -> None:
        """Every state equally likely."""
        n = len(self.states)
        self._set_prior(np.full(n, 1.0 / n))

    def set_certain(self, state: Hashable) -> None:
        """All probability on ``state``."""
        p = np.zeros(len(self.states))
        p[self._index(self._state_index, state, "state", self.states)] = 1.0
        self._set_prior(p)

    def set_prior(self, prior: Mapping[Hashable, float]) -> None:
        """Any distribution: state -> probability; states left out get 0; must sum to 1."""
        p = np.zeros(len(self.states))
        for state, value in prior.items():
            try:
                p[self._index(self._state_index, state, "state", self.states)] = float(value)
            except (TypeError, ValueError):
                raise ModelError(f"prior Pr({_show(state)}) = {value!r} is not a probability") from None
        check_probability_rows(p, lambda i: f"prior Pr({_show(self.states[i[0]])})", lambda i: "prior")
        self._set_prior(p / p.sum())

    def _set_prior(self, p: np.ndarray) -> None:
        p.setflags(write=False)
        self._prior = p
        self._belief = p
        self.log_evidence = 0.0

    # -- updates ---------------------------------------------------------------------------

    def update_action(self, action: Hashable = None) -> None:
        """Predict: b'(s_i) = sum_j T(s_j, a, s_i) b(s_j).

        A model with no actions takes no ``action``: its one transition (time passing) applies.
        """
        if action is None and not self.actions:
            k = 0
        else:
            k = self._index(self._action_index, action, "action", self.actions)
        b = self._belief @ self.T[k]
        self._belief = b / b.sum()

    def update_observation(self, observation: Hashable) -> None:
        """Correct: b'(s) = O(s, o) b(s) / Pr(o), adding log Pr(o) to ``log_evidence``."""
        k = self._index(self._obs_index, observation, "observation", self.observations)
        likelihood = self.O[:, k]
        b = self._belief * likelihood
        z = b.sum()
        if not z > 0.0:
            if self.on_impossible == "raise":
                raise ImpossibleObservation(
                    f"observation {_show(observation)} has probability 0 under every state the belief "
                    f"allows ({self._support()}); pass on_impossible='reset' to restart from the prior")
            b = self._prior * likelihood
            z = b.sum()
            if not z > 0.0:
                raise ImpossibleObservation(
                    f"observation {_show(observation)} has probability 0 under every state the prior allows")
            self.restarts += 1
            self.log_evidence = 0.0
            log.info("observation %s impossible under the belief: restarted from the prior", _show(observation))
        self._belief = b / z
        self.log_evidence += math.log(z)

    def _index(self, index: dict, value, kind: str, known: tuple) -> int:
        try:
            return index[value]
        except (KeyError, TypeError):
            listed = ", ".join(_show(v) for v in known[:10]) + (", ..." if len(known) > 10 else "")
            raise UnknownValueError(f"unknown {kind} {_show(value)}; expected one of: {listed or 'none'}") from None

    def _support(self) -> str:
        held = [_show(self.states[i]) for i in np.flatnonzero(self._belief > 0)]
        return "only " + ", ".join(held[:5]) + (f" and {len(held) - 5} more" if len(held) > 5 else "")

    # -- reading the belief ----------------------------------------------------------------

    @property
    def probabilities(self) -> np.ndarray:
        """The belief as ndarray (n_states,), float64, in the order of ``states``; sums to 1."""
        return self._belief.copy()

    @property
    def belief(self) -> dict[Hashable, float]:
        """The belief as a dict state -> probability (a fresh copy)."""
        return {s: float(p) for s, p in zip(self.states, self._belief)}

    def most_likely(self) -> Hashable:
        """The state of highest probability (the first of ``states`` on a tie)."""
        return self.states[int(np.argmax(self._belief))]

    def format_belief(self, max_states: int = 20) -> str:
        """One line per state: its name, probability and a bar; past ``max_states`` only the most likely."""
        p = self._belief
        shown = np.arange(len(p))
        if len(p) > max_states:
            shown = np.sort(np.argsort(-p, kind="stable")[:max_states])
        names = [str(self.states[i]) for i in shown]
        width = max(len(n) for n in names)
        lines = [f"  {n:<{width}}  {p[i]:.4f}  {'#' * round(20 * p[i])}".rstrip()
                 for n, i in zip(names, shown)]
        if len(p) > len(shown):
            rest = 1.0 - float(p[shown].sum())
            lines.append(f"  ... {len(p) - len(shown)} more states, together {rest:.4f}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format_belief()

    def print_belief(self, title: str | None = None, stream: TextIO | None = None) -> None:
        """Write ``title`` (if any) and the belief to ``stream`` (default sys.stdout)."""
        stream = sys.stdout if stream is None else stream
        if title:
            stream.write(title + "\n")
        stream.write(self.format_belief() + "\n")
