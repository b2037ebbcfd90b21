import io
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from beliefbot.localization import LocalizationError
from beliefbot.localization.discrete.estimator import (
    EstimatorError, ImpossibleObservation, ModelError, StateEstimator, UnknownValueError)

# The lab's copy machine, written out here from the reference rather than imported.
T_COPIER = {("good", "good"): 0.7, ("good", "bad"): 0.3, ("bad", "good"): 0.1, ("bad", "bad"): 0.9}
O_COPIER = {"good": {"perfect": 0.8, "smudged": 0.1, "black": 0.1},
            "bad": {"perfect": 0.1, "smudged": 0.7, "black": 0.2}}
OBS = ("perfect", "smudged", "black")


def still(sj, a, si):
    """The transition of a model without actions in which nothing changes."""
    return float(sj == si)


def copier(transition=None, observation=None, **options):
    transition = transition or (lambda sj, a, si: T_COPIER[sj, si])
    observation = observation or (lambda s, o: O_COPIER[s][o])
    return StateEstimator(("good", "bad"), ("step",), OBS, transition, observation, **options)


def test_copier_sequence_matches_the_reference():
    est = copier()
    est.set_prior({"good": 0.9, "bad": 0.1})
    seen = []
    for kind, value in [("o", "perfect"), ("a", "step"), ("o", "smudged"), ("a", "step"),
                        ("o", "perfect"), ("a", "step")]:
        est.update_observation(value) if kind == "o" else est.update_action(value)
        seen.append(est.belief["good"])
    assert_allclose(seen, [0.9863, 0.6918, 0.2428, 0.2457, 0.7226, 0.5336], atol=1e-4)
    # Pr(perfect) = 0.9 * 0.8 + 0.1 * 0.1 = 0.73 by hand, and the first posterior is 0.72 / 0.73
    est.set_prior({"good": 0.9, "bad": 0.1})
    est.update_observation("perfect")
    assert est.log_evidence == pytest.approx(math.log(0.73))
    assert est.belief["good"] == pytest.approx(0.72 / 0.73)
    assert est.most_likely() == "good"


def test_arrays_are_the_models_evaluated_once():
    calls = []

    def transition(sj, a, si):
        calls.append((sj, a, si))
        return T_COPIER[sj, si]

    est = copier(transition)
    assert len(calls) == 4
    assert est.T.shape == (1, 2, 2) and est.O.shape == (2, 3)
    assert_allclose(est.T[0], [[0.7, 0.3], [0.1, 0.9]])
    assert_allclose(est.O, [[0.8, 0.1, 0.1], [0.1, 0.7, 0.2]])
    est.update_action("step")
    est.update_observation("black")
    assert len(calls) == 4
    assert not est.T.flags.writeable and not est.O.flags.writeable
    same = StateEstimator.from_arrays(est.states, est.actions, est.observations, est.T, est.O)
    same.update_action("step")
    same.update_observation("black")
    assert_allclose(same.probabilities, est.probabilities)


def test_priors_and_readouts():
    est = StateEstimator(((0, 0), (0, 1), (1, 0)), (), ("a", "b"), still, lambda s, o: 0.5)
    assert est.belief == pytest.approx({(0, 0): 1 / 3, (0, 1): 1 / 3, (1, 0): 1 / 3})
    assert est.most_likely() == (0, 0)  # first on a tie
    est.set_certain((0, 1))
    assert est.belief == {(0, 0): 0.0, (0, 1): 1.0, (1, 0): 0.0}
    est.set_prior({(1, 0): 0.25, (0, 0): 0.75})
    assert_allclose(est.probabilities, [0.75, 0.0, 0.25])
    p = est.probabilities
    p[:] = 0
    assert_allclose(est.probabilities, [0.75, 0.0, 0.25])
    est.update_observation("a")
    assert est.log_evidence == pytest.approx(math.log(0.5))
    est.set_uniform()
    assert est.log_evidence == 0.0
    assert_allclose(est.probabilities, [1 / 3] * 3)


def test_impossible_observation_raises_and_leaves_the_belief():
    est = copier(observation=lambda s, o: {"good": {"perfect": 1.0}, "bad": {"black": 1.0}}[s].get(o, 0.0))
    est.set_certain("good")
    with pytest.raises(ImpossibleObservation, match=r"'black' has probability 0 .*\(only 'good'\); pass on_impossible='reset'"):
        est.update_observation("black")
    assert est.belief == {"good": 1.0, "bad": 0.0}
    assert not any(math.isnan(p) for p in est.belief.values())


def test_impossible_observation_can_restart_from_the_prior():
    est = copier(observation=lambda s, o: {"good": {"perfect": 1.0}, "bad": {"black": 1.0}}[s].get(o, 0.0),
                 on_impossible="reset")
    est.set_prior({"good": 0.6, "bad": 0.4})
    est.update_observation("perfect")
    assert est.belief == {"good": 1.0, "bad": 0.0}
    est.update_observation("black")  # impossible now; from the prior it means "bad"
    assert est.belief == {"good": 0.0, "bad": 1.0}
    assert est.restarts == 1
    assert est.log_evidence == pytest.approx(math.log(0.4))
    with pytest.raises(ImpossibleObservation, match="under every state the prior allows"):
        est.update_observation("smudged")


def test_printout_names_each_state_and_its_probability():
    est = copier()
    est.set_prior({"good": 0.9, "bad": 0.1})
    assert str(est).splitlines() == ["  good  0.9000  ##################", "  bad   0.1000  ##"]
    out = io.StringIO()
    est.print_belief("the copier:", stream=out)
    assert out.getvalue() == "the copier:\n" + str(est) + "\n"


def test_printout_of_many_states_shows_the_most_likely():
    n = 50
    est = StateEstimator(tuple(range(n)), (), ("o",), still, lambda s, o: 1.0)
    est.set_prior({7: 0.5, 30: 0.3} | {s: 0.2 / 48 for s in range(n) if s not in (7, 30)})
    lines = est.format_belief(max_states=3).splitlines()
    assert [line.split()[0] for line in lines[:3]] == ["0", "7", "30"]
    assert lines[-1] == f"  ... 47 more states, together {0.2 / 48 * 47:.4f}"


# -- against brute-force Bayes over enumerated state sequences -------------------------------

def brute_force(prior, T, O, events):
    """Pr(final state, observations) summed over every state sequence, by explicit enumeration."""
    n = len(prior)
    steps = sum(1 for kind, _ in events if kind == "act")
    joint = [0.0] * n
    for path in itertools.product(range(n), repeat=steps + 1):
        w, t = prior[path[0]], 0
        for kind, value in events:
            if kind == "act":
                w *= T[value][path[t]][path[t + 1]]
                t += 1
            else:
                w *= O[path[t]][value]
        joint[path[-1]] += w
    return joint


@st.composite
def models(draw):
    n, n_actions, n_obs = draw(st.integers(1, 3)), draw(st.integers(0, 2)), draw(st.integers(1, 3))

    def distribution(k):
        w = draw(st.lists(st.integers(0, 4), min_size=k, max_size=k).filter(any))
        return [x / sum(w) for x in w]

    # a model without actions still has one transition: time passing
    T = [[distribution(n) for _ in range(n)] for _ in range(max(n_actions, 1))]
    O = [distribution(n_obs) for _ in range(n)]
    prior = distribution(n)
    event = st.tuples(st.just("observe"), st.integers(0, n_obs - 1)) | st.tuples(st.just("act"),
                                                                                st.integers(0, len(T) - 1))
    return prior, T, O, n_actions, draw(st.lists(event, max_size=5))


@settings(max_examples=80, deadline=None)
@given(models())
def test_random_models_agree_with_brute_force(model):
    prior, T, O, n_actions, events = model
    states = tuple(f"s{i}" for i in range(len(prior)))
    actions = tuple(range(n_actions))
    observations = tuple((k, "obs") for k in range(len(O[0])))
    est = StateEstimator(states, actions, observations,
                         lambda sj, a, si: T[0 if a is None else a][states.index(sj)][states.index(si)],
                         lambda s, o: O[states.index(s)][o[0]])
    est.set_prior(dict(zip(states, prior)))
    for k in range(len(events)):
        kind, value = events[k]
        joint = brute_force(prior, T, O, events[:k + 1])
        total = sum(joint)
        if total == 0:
            with pytest.raises(ImpossibleObservation):
                est.update_observation(observations[value])
            return
        if kind == "act":
            est.update_action(actions[value] if actions else None)
        else:
            est.update_observation(observations[value])
        assert est.probabilities.sum() == pytest.approx(1.0, abs=1e-12)
        assert_allclose(est.probabilities, np.array(joint) / total, atol=1e-12)
        assert est.log_evidence == pytest.approx(math.log(total), abs=1e-9)


# -- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize("transition, observation, message", [
    (lambda sj, a, si: 0.6 if (sj, si) == ("good", "good") else T_COPIER[sj, si], None,
     r"transition model: Pr\(next state \| 'good', 'step'\) sums to 0.9, expected 1 \(within 1e-09\)"),
    (None, lambda s, o: 0.5 if (s, o) == ("bad", "black") else O_COPIER[s][o],
     r"observation model: Pr\(observation \| 'bad'\) sums to 1.3"),
    (lambda sj, a, si: {"good": 1.1, "bad": -0.1}[si] if sj == "good" else T_COPIER[sj, si], None,
     r"T\('good', 'step', 'bad'\) = -0.1 is negative"),
    (None, lambda s, o: math.nan if o == "black" else O_COPIER[s][o],
     r"O\('good', 'black'\) = nan is not a finite probability"),
    (None, lambda s, o: math.inf if o == "black" else O_COPIER[s][o], r"= inf is not a finite probability"),
    (lambda sj, a, si: "often", None, r"T\('good', 'step', 'good'\) returned 'often', expected a probability"),
])
def test_invalid_models_name_the_row_or_entry(transition, observation, message):
    with pytest.raises(ModelError, match=message):
        copier(transition, observation)


@pytest.mark.parametrize("states, actions, observations, message", [
    ((), ("step",), OBS, "states: at least one is needed"),
    (("good", "bad"), ("step",), (), "observations: at least one is needed"),
    (("good", "good"), ("step",), OBS, "states: 'good' appears more than once"),
    (("good", "bad"), ("step", "step"), OBS, "actions: 'step' appears more than once"),
    (("good", ["bad"]), ("step",), OBS, r"states: \['bad'\] is not hashable"),
])
def test_invalid_labels(states, actions, observations, message):
    with pytest.raises(ModelError, match=message):
        StateEstimator(states, actions, observations, lambda *_: 1.0, lambda *_: 1.0)


def test_arrays_of_the_wrong_shape():
    with pytest.raises(ModelError, match=r"T has shape \(2, 2\), expected \(1, 2, 2\) for 2 states, 1 actions"):
        StateEstimator.from_arrays(("a", "b"), ("x",), ("o",), np.eye(2), np.ones((2, 1)))
    with pytest.raises(ModelError, match=r"O has shape \(1, 2\), expected \(2, 1\)"):
        StateEstimator.from_arrays(("a", "b"), ("x",), ("o",), np.eye(2)[None], np.ones((1, 2)))
    with pytest.raises(ModelError, match="T and O must be arrays of probabilities"):
        StateEstimator.from_arrays(("a", "b"), ("x",), ("o",), [[[1, 0], [1]]], np.ones((2, 1)))


def test_unknown_values_are_named():
    est = copier()
    with pytest.raises(UnknownValueError, match="unknown action 'jump'; expected one of: 'step'"):
        est.update_action("jump")
    with pytest.raises(UnknownValueError, match="unknown observation 'blurry'; expected one of: 'perfect', 'smudged', 'black'"):
        est.update_observation("blurry")
    with pytest.raises(UnknownValueError, match="unknown state 'broken'"):
        est.set_certain("broken")
    with pytest.raises(UnknownValueError, match=r"unknown state \['good'\]"):
        est.set_certain(["good"])
    with pytest.raises(UnknownValueError, match="unknown state 'worn'"):
        est.set_prior({"good": 0.5, "worn": 0.5})
    no_actions = StateEstimator(("a",), (), ("o",), still, lambda *_: 1.0)
    with pytest.raises(UnknownValueError, match="unknown action 'wait'; expected one of: none"):
        no_actions.update_action("wait")
    with pytest.raises(UnknownValueError, match="unknown action None; expected one of: 'step'"):
        est.update_action()  # a model with actions takes no passive step


def test_a_model_without_actions_lets_time_pass():
    calls = []

    def transition(sj, a, si):
        calls.append(a)
        return {"up": {"up": 0.75, "down": 0.25}, "down": {"up": 0.5, "down": 0.5}}[sj][si]

    est = StateEstimator(("up", "down"), (), ("o",), transition, lambda *_: 1.0)
    assert set(calls) == {None} and len(calls) == 4  # one transition, asked once per pair
    assert est.T.shape == (1, 2, 2)
    est.set_certain("up")
    est.update_action()
    assert est.belief == pytest.approx({"up": 0.75, "down": 0.25})
    est.update_action()  # 0.75 * 0.75 + 0.25 * 0.5, 0.75 * 0.25 + 0.25 * 0.5
    assert est.belief == pytest.approx({"up": 0.6875, "down": 0.3125})
    with pytest.raises(ModelError, match=r"Pr\(next state \| 'up', no action\) sums to 0.9"):
        StateEstimator(("up", "down"), (), ("o",), lambda sj, a, si: 0.45, lambda *_: 1.0)
    with pytest.raises(ModelError, match=r"T has shape \(0, 2, 2\), expected \(1, 2, 2\)"):
        StateEstimator.from_arrays(("up", "down"), (), ("o",), np.zeros((0, 2, 2)), np.ones((2, 1)))


@pytest.mark.parametrize("prior, message", [
    ({"good": 0.5, "bad": 0.4}, r"prior sums to 0.9, expected 1"),
    ({"good": 1.5, "bad": -0.5}, r"prior Pr\('bad'\) = -0.5 is negative"),
    ({"good": math.nan, "bad": 0.5}, r"prior Pr\('good'\) = nan is not a finite probability"),
    ({"good": "most", "bad": 0.5}, r"prior Pr\('good'\) = 'most' is not a probability"),
])
def test_invalid_priors(prior, message):
    est = copier()
    with pytest.raises(ModelError, match=message):
        est.set_prior(prior)
    assert est.belief == {"good": 0.5, "bad": 0.5}


def test_on_impossible_must_be_known():
    with pytest.raises(EstimatorError, match=r"on_impossible='ignore': expected one of \('raise', 'reset'\)"):
        copier(on_impossible="ignore")


def test_errors_belong_to_the_localization_root():
    for cls in (EstimatorError, ModelError, UnknownValueError, ImpossibleObservation):
        assert issubclass(cls, LocalizationError)
