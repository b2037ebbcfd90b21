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

#: Pr(state a day later | state today): one step is one day on the ventilator, between two
#: sets of readings. Each row says, for a patient in that state today, where they are tomorrow.
PATIENT_TRANSITION = {
    "free": {
        "free": 0.80,       # most days the airway stays clean...
        "colonized": 0.17,  # ...but the tube lets bacteria in: colonization is common within days
        "pneumonia": 0.03,  # rarely a large aspiration goes straight to pneumonia within the day
    },
    "colonized": {
        "free": 0.05,       # with the tube still in, the airway seldom clears itself
        "colonized": 0.85,  # colonization usually persists
        "pneumonia": 0.10,  # colonizing bacteria invade the lung: the usual road to pneumonia
    },
    "pneumonia": {
        "free": 0.00,       # nobody is cured outright overnight: the bacteria stay in the airway
        "colonized": 0.10,  # some recover (antibiotics, their own defences) but stay colonized
        "pneumonia": 0.90,  # pneumonia lasts days
    },
}

PATIENT_TRANSITION_ASSUMPTIONS = """\
- One step is one day on the ventilator; the readings are taken once a day, after the step.
- The breathing tube lets bacteria into the airway: a free patient becomes colonized with
  0.17 a day (colonization is common within the first week), and rarely (0.03) goes straight
  to pneumonia (a large aspiration).
- Colonization is the usual road to pneumonia (0.10 a day); while the tube stays in, the
  airway seldom clears itself (0.05 a day back to free).
- Patients do recover on the ventilator, but from pneumonia only to colonized (0.10 a day):
  the bacteria stay in the airway, so nobody goes from pneumonia to free in one day.
- Tomorrow depends only on today (the Markov assumption): not on how long the patient has
  been colonized or ill."""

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

PATIENT_SENSOR_ASSUMPTIONS = """\
- Given the state, the three readings are independent of each other, and each day's readings
  are independent of the earlier days' readings.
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

PATIENT_OBSERVATIONS_WHY = (
    f"{len(PATIENT_OBSERVATIONS)} possible observations: each of the 3 readings is normal or abnormal,\n"
    f"2 x 2 x 2 = {2 ** 3}; one day's three readings together are one observation, so the model\n"
    f"gives each of the {len(PATIENT_OBSERVATIONS)} combinations a probability in each state.")


def symptoms_probability(state: str, symptoms: Symptoms) -> float:
    """Pr(symptoms | state): the product of the three readings' probabilities."""
    p = 1.0
    for name, abnormal in symptoms._asdict().items():
        q = SYMPTOMS[name][state]
        p *= q if abnormal else 1.0 - q
    return p


def patient(start: str = "free") -> StateEstimator:
    """The ventilated patient: free, colonized or pneumonia, certain of ``start`` (the lab starts
    certain that the patient is free of bacteria). It has no actions: ``update_action()`` lets a
    day pass through PATIENT_TRANSITION."""
    est = StateEstimator(PATIENT_STATES, (), PATIENT_OBSERVATIONS,
                         lambda s, _, s_next: PATIENT_TRANSITION[s][s_next], symptoms_probability)
    est.set_certain(start)
    return est


# -- scenarios -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Event:
    """One update: ``kind`` is "act" or "observe"; ``text`` says in words what happened.

    ``value`` is the action or observation; for a model without actions, an "act" event's value
    is None (time passes)."""

    kind: str
    value: Hashable
    text: str


@dataclass(frozen=True)
class Scenario:
    title: str
    model: str  # the model in words, with its numbers
    build: Callable[[], StateEstimator]  # a fresh estimator with the scenario's prior set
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


def _table(title: str, rows: dict[str, dict[str, float]]) -> list[str]:
    lines = [f"{title:<22}" + "".join(f"{s:>11}" for s in PATIENT_STATES)]
    lines += [f"{name.replace('_', ' '):<22}" + "".join(f"{probs[s]:>11.2f}" for s in PATIENT_STATES)
              for name, probs in rows.items()]
    return lines


def _patient_model() -> str:
    return "\n".join([
        "How the state changes from one day to the next (a row: today; a column: tomorrow):",
        *_table("Pr(tomorrow | today)", PATIENT_TRANSITION),
        "Assumptions:", PATIENT_TRANSITION_ASSUMPTIONS, "",
        "What each day's readings say:",
        *_table("Pr(abnormal | state)", SYMPTOMS),
        "Assumptions:", PATIENT_SENSOR_ASSUMPTIONS, "",
        PATIENT_OBSERVATIONS_WHY])


_A_DAY_PASSES = Event("act", None, "a day passes on the ventilator")


def _day(temperature: bool, blood_gas: bool, sputum: bool) -> tuple[Event, Event]:
    s = Symptoms(temperature, blood_gas, sputum)
    return _A_DAY_PASSES, Event("observe", s, f"readings: {s}")


PATIENT_SCENARIOS = {
    # bacteria with poor gas exchange, then a fever joins them and stays: an infection taking hold
    "infection": Scenario(
        "Ventilated patient, readings that look like an infection", _patient_model(), patient,
        (*_day(False, True, True), *_day(True, True, True), *_day(True, True, True))),
    # abnormal gases (the ventilator does that) and one fever, but the sputum stays clean
    "spurious": Scenario(
        "Ventilated patient, abnormal readings that are probably not an infection", _patient_model(), patient,
        (*_day(False, True, False), *_day(True, True, False), *_day(False, True, False))),
}


def run_scenario(scenario: Scenario, *, verbose: bool = True, stream: TextIO | None = None,
                 show_model: bool = True) -> list[dict]:
    """Feed ``scenario``'s events to a fresh estimator; return the belief (state -> probability)
    before the first event and after each one, printing each to ``stream`` (default sys.stdout),
    after the model in words unless ``show_model`` is False."""
    out = sys.stdout if stream is None else stream

    def say(text: str) -> None:
        if verbose:
            out.write(text + "\n")

    est = scenario.build()
    say(f"{scenario.title}\n\n" + (f"{scenario.model}\n\n" if show_model else "")
        + f"Belief before anything happens:\n{est}")
    beliefs = [est.belief]
    for k, event in enumerate(scenario.events, 1):
        before = est.log_evidence
        if event.kind == "act":
            est.update_action(event.value)  # None: a model without actions, time passes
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
