"""Small diagnosis models for the generic estimator: the lab's copier and a ventilated patient.

Each model comes with scenarios: a prior, then a sequence of actions and observations, that
``run_scenario`` feeds to the estimator while printing the belief after every update.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import NamedTuple, TextIO

from .estimator import StateEstimator

# -- the copier (the lab's numbers, exactly) -------------------------------------------------

COPIER_STATES = ("good", "bad")
COPIER_ACTIONS = ("step",)  # one more copy is made
COPIER_OBSERVATIONS = ("perfect", "smudged", "black")
COPIER_PRIOR = {"good": 0.9, "bad": 0.1}
#: Pr(next state | state) after each copy
COPIER_TRANSITION = {"good": {"good": 0.7, "bad": 0.3}, "bad": {"good": 0.1, "bad": 0.9}}
#: Pr(copy | state)
COPIER_OBSERVATION = {"good": {"perfect": 0.8, "smudged": 0.1, "black": 0.1},
                      "bad": {"perfect": 0.1, "smudged": 0.7, "black": 0.2}}


def copier() -> StateEstimator:
    """The copy machine, good or bad, with the prior Pr(good) = 0.9 set."""
    est = StateEstimator(COPIER_STATES, COPIER_ACTIONS, COPIER_OBSERVATIONS,
                         lambda s, a, s_next: COPIER_TRANSITION[s][s_next],
                         lambda s, o: COPIER_OBSERVATION[s][o])
    est.set_prior(COPIER_PRIOR)
    return est


# -- the ventilated patient ------------------------------------------------------------------

PATIENT_STATES = ("free", "colonized", "pneumonia")  # pneumonia includes being colonized

#: Pr(state) before any reading, for a patient who has been on a ventilator for some days
PATIENT_PRIOR = {
    "free": 0.60,       # most ventilated patients carry no bacteria in the airway on a given day
    "colonized": 0.30,  # colonization of the airway is common after a few days of ventilation
    "pneumonia": 0.10,  # ventilator-associated pneumonia: roughly one patient in ten
}

#: Pr(symptom is abnormal | state), for each of the three yes/no readings
SYMPTOMS = {
    "temperature": {  # abnormal temperature (fever, or too low)
        "free": 0.10,       # fevers have other causes in intensive care: drugs, lines, surgery
        "colonized": 0.10,  # bacteria sitting in the airway without infecting it cause no fever
        "pneumonia": 0.80,  # an infection of the lung usually shows as fever
    },
    "blood_gas": {  # abnormal arterial blood gas
        "free": 0.30,       # being on a ventilator at all makes abnormal gases common
        "colonized": 0.30,  # colonization alone does not change gas exchange
        "pneumonia": 0.85,  # infected lung exchanges gas poorly, on top of the ventilator's effect
    },
    "sputum": {  # bacteria found in the sputum sample (the "abnormal" reading)
        "free": 0.05,       # only a contaminated sample shows bacteria that are not there
        "colonized": 0.85,  # a sample usually catches bacteria that are there
        "pneumonia": 0.90,  # pneumonia means more bacteria, so a sample misses them less often
    },
}

PATIENT_ASSUMPTIONS = """\
- The patient's state does not change over the readings (taken hours apart on one day); the
  model has no actions.
- Given the state, the three readings are independent of each other, and each set of readings
  is independent of the earlier ones.
- The numbers are illustrative, not clinical: they encode only which way each reading points."""


class Symptoms(NamedTuple):
    """One set of readings: True where the reading is abnormal (bacteria found, for sputum)."""

    temperature: bool
    blood_gas: bool
    sputum: bool

    def __str__(self) -> str:
        return ", ".join((f"temperature {'abnormal' if self.temperature else 'normal'}",
                          f"blood gas {'abnormal' if self.blood_gas else 'normal'}",
                          "bacteria in sputum" if self.sputum else "no bacteria in sputum"))


#: the eight combinations of the three readings
PATIENT_OBSERVATIONS = tuple(Symptoms(*c) for c in itertools.product((False, True), repeat=3))


def symptoms_probability(state: str, symptoms: Symptoms) -> float:
    """Pr(symptoms | state): the product of the three readings' probabilities."""
    p = 1.0
    for name, abnormal in symptoms._asdict().items():
        q = SYMPTOMS[name][state]
        p *= q if abnormal else 1.0 - q
    return p


def patient() -> StateEstimator:
    """The ventilated patient: free, colonized or pneumonia, with PATIENT_PRIOR set."""
    est = StateEstimator(PATIENT_STATES, (), PATIENT_OBSERVATIONS, lambda s, a, s_next: 0.0,
                         symptoms_probability)
    est.set_prior(PATIENT_PRIOR)
    return est


# -- scenarios -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Event:
    """One update: ``kind`` is "act" or "observe"; ``text`` says in words what happened."""

    kind: str
    value: Hashable
    text: str


@dataclass(frozen=True)
class Scenario:
    title: str
    model: str  # the model in words, with its numbers
    build: Callable[[], StateEstimator]
    events: tuple[Event, ...]


def _copier_model() -> str:
    t, o = COPIER_TRANSITION, COPIER_OBSERVATION
    return "\n".join([
        f"Before any copy: Pr(good) = {COPIER_PRIOR['good']}, Pr(bad) = {COPIER_PRIOR['bad']}.",
        *(f"A {s} machine makes a perfect copy with {o[s]['perfect']}, smudged {o[s]['smudged']}, "
          f"black {o[s]['black']}." for s in COPIER_STATES),
        *(f"After each copy a {s} machine is good with {t[s]['good']}, bad with {t[s]['bad']}."
          for s in COPIER_STATES)])


def _copy(kind: str) -> Event:
    return Event("observe", kind, f"the copy came out {kind}")


_NEXT_COPY = Event("act", "step", "the machine makes another copy (it may wear out)")

COPIER = Scenario(
    "The copy machine: is it good or bad?", _copier_model(), copier,
    (_copy("perfect"), _NEXT_COPY, _copy("smudged"), _NEXT_COPY, _copy("perfect"), _NEXT_COPY))


def _patient_model() -> str:
    rows = [f"{'Pr(abnormal | state)':<22}" + "".join(f"{s:>11}" for s in PATIENT_STATES)]
    for name, probs in SYMPTOMS.items():
        rows.append(f"{name.replace('_', ' '):<22}" + "".join(f"{probs[s]:>11.2f}" for s in PATIENT_STATES))
    prior = ", ".join(f"Pr({s}) = {p}" for s, p in PATIENT_PRIOR.items())
    return f"Before any reading: {prior}.\n" + "\n".join(rows) + "\nAssumptions:\n" + PATIENT_ASSUMPTIONS


def _reading(temperature: bool, blood_gas: bool, sputum: bool) -> Event:
    s = Symptoms(temperature, blood_gas, sputum)
    return Event("observe", s, f"readings: {s}")


PATIENT_SCENARIOS = {
    # bacteria with poor gas exchange, then a fever joins them and stays: an infection taking hold
    "infection": Scenario(
        "Ventilated patient, readings that look like an infection", _patient_model(), patient,
        (_reading(False, True, True), _reading(True, True, True), _reading(True, True, True))),
    # abnormal gases (the ventilator) and one fever, but the sputum stays clean
    "spurious": Scenario(
        "Ventilated patient, abnormal readings that are probably not an infection", _patient_model(), patient,
        (_reading(False, True, False), _reading(True, True, False), _reading(False, True, False))),
}


def run_scenario(scenario: Scenario, *, verbose: bool = True, stream: TextIO | None = None) -> list[dict]:
    """Feed ``scenario``'s events to a fresh estimator; return the belief (state -> probability)
    before the first event and after each one, printing each to ``stream`` (default sys.stdout)."""
    out = sys.stdout if stream is None else stream

    def say(text: str) -> None:
        if verbose:
            out.write(text + "\n")

    est = scenario.build()
    say(f"{scenario.title}\n\n{scenario.model}\n\nBelief before anything happens:\n{est}")
    beliefs = [est.belief]
    for k, event in enumerate(scenario.events, 1):
        before = est.log_evidence
        if event.kind == "act":
            est.update_action(event.value)
            how = "Belief after the transition:"
        else:
            est.update_observation(event.value)
            how = (f"Pr(this, given the belief before it) = {math.exp(est.log_evidence - before):.4f}; "
                   "belief after the observation:")
        say(f"\n{k}. {event.text}\n{how}\n{est}")
        beliefs.append(est.belief)
    best = est.most_likely()
    say(f"\nMost likely: {best} ({est.belief[best]:.4f})")
    return beliefs
