import io

import pytest
from numpy.testing import assert_allclose

from beliefbot.localization.diagnosis import (
    COPIER, PATIENT_OBSERVATIONS, PATIENT_SCENARIOS, Symptoms, copier, patient, run_scenario,
    symptoms_probability)


def test_copier_scenario_reproduces_the_reference():
    beliefs = run_scenario(COPIER, verbose=False)
    good = [b["good"] for b in beliefs]
    # the prior, then after the first observation, the first step, ... as the reference lists them
    assert_allclose(good, [0.9, 0.9863, 0.6918, 0.2428, 0.2457, 0.7226, 0.5336], atol=1e-4)
    assert [e.kind for e in COPIER.events] == ["observe", "act"] * 3
    assert [e.value for e in COPIER.events[::2]] == ["perfect", "smudged", "perfect"]


def test_copier_model_is_the_reference():
    est = copier()
    assert est.belief == pytest.approx({"good": 0.9, "bad": 0.1})
    assert_allclose(est.T[0], [[0.7, 0.3], [0.1, 0.9]])
    assert_allclose(est.O, [[0.8, 0.1, 0.1], [0.1, 0.7, 0.2]])


def test_copier_printout_says_what_happened_and_the_belief():
    out = io.StringIO()
    run_scenario(COPIER, stream=out)
    text = out.getvalue()
    for line in ["A good machine makes a perfect copy with 0.8, smudged 0.1, black 0.1.",
                 "1. the copy came out perfect",
                 "Pr(this, given the belief before it) = 0.7300; belief after the observation:",
                 "  good  0.9863",
                 "2. the machine makes another copy (it may wear out)",
                 "Belief after the transition:",
                 "  good  0.6918", "  good  0.2428", "  good  0.2457", "  good  0.7226", "  good  0.5336",
                 "Most likely: good (0.5336)"]:
        assert line in text
    assert text.index("0.9863") < text.index("0.6918") < text.index("0.2428") < text.index("0.5336")


def test_patient_observation_model_by_hand():
    assert len(PATIENT_OBSERVATIONS) == 8 == len(set(PATIENT_OBSERVATIONS))
    # free: temperature abnormal 0.10, blood gas normal 1 - 0.30, bacteria in sputum 0.05
    assert symptoms_probability("free", Symptoms(True, False, True)) == pytest.approx(0.1 * 0.7 * 0.05)
    assert symptoms_probability("pneumonia", Symptoms(True, True, True)) == pytest.approx(0.8 * 0.85 * 0.9)
    est = patient()
    assert est.actions == ()
    assert_allclose(est.O.sum(axis=1), 1.0)
    assert str(Symptoms(False, True, False)) == "temperature normal, blood gas abnormal, no bacteria in sputum"


def test_spurious_readings_first_update_by_hand():
    # prior .6/.3/.1; temperature normal, blood gas abnormal, no bacteria:
    # free .9*.3*.95 = .2565, colonized .9*.3*.15 = .0405, pneumonia .2*.85*.1 = .017
    w = [0.6 * 0.2565, 0.3 * 0.0405, 0.1 * 0.017]
    beliefs = run_scenario(PATIENT_SCENARIOS["spurious"], verbose=False)
    assert_allclose(list(beliefs[1].values()), [x / sum(w) for x in w])
    assert max(beliefs[-1], key=beliefs[-1].get) == "free"


def test_infection_readings_end_in_pneumonia():
    # (normal, abnormal, bacteria): free .9*.3*.05, colonized .9*.3*.85, pneumonia .2*.85*.9;
    # then twice (abnormal, abnormal, bacteria): free .1*.3*.05, colonized .1*.3*.85, pneumonia .8*.85*.9
    w = [0.6 * 0.0135 * 0.0015 ** 2, 0.3 * 0.2295 * 0.0255 ** 2, 0.1 * 0.153 * 0.612 ** 2]
    beliefs = run_scenario(PATIENT_SCENARIOS["infection"], verbose=False)
    assert_allclose(list(beliefs[-1].values()), [x / sum(w) for x in w])
    assert beliefs[0] == pytest.approx({"free": 0.6, "colonized": 0.3, "pneumonia": 0.1})
    assert beliefs[1]["colonized"] > 0.5        # bacteria with abnormal gas: colonized first
    assert beliefs[-1]["pneumonia"] > 0.95      # then fever joins in, twice
    assert [b["pneumonia"] for b in beliefs] == sorted(b["pneumonia"] for b in beliefs)


def test_patient_printout_shows_the_model_and_each_reading():
    out = io.StringIO()
    run_scenario(PATIENT_SCENARIOS["infection"], stream=out)
    text = out.getvalue()
    assert "Pr(free) = 0.6, Pr(colonized) = 0.3, Pr(pneumonia) = 0.1" in text
    assert "blood gas                    0.30       0.30       0.85" in text
    assert "Assumptions:" in text
    assert "1. readings: temperature normal, blood gas abnormal, bacteria in sputum" in text
    assert text.rstrip().endswith("Most likely: pneumonia (0.9922)")  # 0.1*.153*.612**2 / total, above
