import io

import pytest
from numpy.testing import assert_allclose

from beliefbot.localization.discrete.diagnosis import (
    COPIER, PATIENT_OBSERVATIONS, PATIENT_SCENARIOS, PATIENT_STATES, PATIENT_TRANSITION, Symptoms, copier,
    patient, run_scenario, symptoms_probability)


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


def test_patient_transition_rows_sum_to_one():
    for state, row in PATIENT_TRANSITION.items():
        assert set(row) == set(PATIENT_STATES)
        assert sum(row.values()) == pytest.approx(1.0), state
        assert all(0.0 <= p <= 1.0 for p in row.values())
    est = patient()
    assert est.T.shape == (1, 3, 3)
    assert_allclose(est.T[0].sum(axis=1), 1.0)
    # the estimator holds the table as written: T[0, today, tomorrow]
    assert_allclose(est.T[0], [[PATIENT_TRANSITION[a][b] for b in PATIENT_STATES] for a in PATIENT_STATES])


def test_starting_certain_free_only_the_transition_moves_the_belief():
    for symptoms in PATIENT_OBSERVATIONS:
        est = patient()
        assert est.belief == {"free": 1.0, "colonized": 0.0, "pneumonia": 0.0}
        est.update_observation(symptoms)  # readings alone cannot move a certain belief
        assert est.belief == {"free": 1.0, "colonized": 0.0, "pneumonia": 0.0}
        est.update_action()  # a day passes: the belief becomes the free row of the table
        assert est.belief == pytest.approx({"free": 0.80, "colonized": 0.17, "pneumonia": 0.03})


def test_passive_step_shows_no_action_name():
    out = io.StringIO()
    run_scenario(PATIENT_SCENARIOS["spurious"], stream=out)
    text = out.getvalue()
    assert "None" not in text
    assert "1. a day passes on the ventilator\nBelief after the transition:" in text
    assert [e.value for e in PATIENT_SCENARIOS["spurious"].events[::2]] == [None] * 3


def _hand_first_two_days():
    """The infection sequence's first four updates worked out by hand (not with the model's code).

    Day 1, transition from certainty in free: the free row, (0.80, 0.17, 0.03).
    Day 1, readings temperature normal, blood gas abnormal, bacteria in sputum:
      Pr(readings | free)      = 0.9 * 0.30 * 0.05 = 0.0135
      Pr(readings | colonized) = 0.9 * 0.30 * 0.85 = 0.2295
      Pr(readings | pneumonia) = 0.2 * 0.85 * 0.90 = 0.153
      products 0.80 * 0.0135 = 0.0108, 0.17 * 0.2295 = 0.039015, 0.03 * 0.153 = 0.00459;
      Pr(readings) = 0.054405
    Day 2, transition: free' = 0.80 b_free + 0.05 b_col; col' = 0.17 b_free + 0.85 b_col + 0.10 b_pn;
      pn' = 0.03 b_free + 0.10 b_col + 0.90 b_pn.
    Day 2, readings all abnormal: free 0.1 * 0.3 * 0.05 = 0.0015, colonized 0.1 * 0.3 * 0.85
      = 0.0255, pneumonia 0.8 * 0.85 * 0.9 = 0.612.
    """
    day1_trans = [0.80, 0.17, 0.03]
    products = [0.0108, 0.039015, 0.00459]
    evidence1 = 0.054405
    day1_obs = [p / evidence1 for p in products]
    f, c, n = day1_obs
    day2_trans = [0.80 * f + 0.05 * c, 0.17 * f + 0.85 * c + 0.10 * n, 0.03 * f + 0.10 * c + 0.90 * n]
    products = [day2_trans[0] * 0.0015, day2_trans[1] * 0.0255, day2_trans[2] * 0.612]
    evidence2 = sum(products)
    day2_obs = [p / evidence2 for p in products]
    return [day1_trans, day1_obs, day2_trans, day2_obs], [evidence1, evidence2]


def test_printout_of_the_first_two_days_against_the_hand_computation():
    beliefs, evidence = _hand_first_two_days()
    out = io.StringIO()
    run_scenario(PATIENT_SCENARIOS["infection"], stream=out)
    text = out.getvalue()
    blocks = text.split("\n\n")
    start = blocks.index("Belief before anything happens:\n  free       1.0000  ####################\n"
                         "  colonized  0.0000\n  pneumonia  0.0000")
    for k, (block, hand) in enumerate(zip(blocks[start + 1:start + 5], beliefs)):
        lines = block.splitlines()
        printed = [float(line.split()[1]) for line in lines[2:5]]
        assert [line.split()[0] for line in lines[2:5]] == list(PATIENT_STATES)
        assert printed == [round(p, 4) for p in hand], (k, block)
    assert f"Pr(this, given the belief before it) = {evidence[0]:.4f}" in blocks[start + 2]
    assert f"Pr(this, given the belief before it) = {evidence[1]:.4f}" in blocks[start + 4]
    assert blocks[start + 1].startswith("1. a day passes on the ventilator\nBelief after the transition:")
    assert blocks[start + 2].startswith("2. readings: temperature normal, blood gas abnormal, bacteria in sputum")


def test_infection_readings_end_in_pneumonia_and_spurious_ones_in_free():
    infection = run_scenario(PATIENT_SCENARIOS["infection"], verbose=False)
    assert infection[0] == {"free": 1.0, "colonized": 0.0, "pneumonia": 0.0}
    assert max(infection[2], key=infection[2].get) == "colonized"  # bacteria without fever: colonized
    assert infection[-1]["pneumonia"] > 0.95                         # then fever joins in, twice
    spurious = run_scenario(PATIENT_SCENARIOS["spurious"], verbose=False)
    # clean sputum keeps pulling the belief back to free, whatever the gases and the one fever say
    assert all(max(b, key=b.get) == "free" for b in spurious)
    assert spurious[-1]["pneumonia"] < 0.05


def test_patient_printout_shows_the_model_and_why_eight_observations():
    out = io.StringIO()
    run_scenario(PATIENT_SCENARIOS["infection"], stream=out)
    text = out.getvalue()
    assert "Pr(tomorrow | today)         free  colonized  pneumonia" in text
    assert "colonized                    0.05       0.85       0.10" in text
    assert "blood gas                    0.30       0.30       0.85" in text
    assert text.count("Assumptions:") == 2
    assert "8 possible observations: each of the 3 readings is normal or abnormal" in text
    assert text.rstrip().splitlines()[-1].startswith("Most likely: pneumonia (")
    quiet = io.StringIO()
    run_scenario(PATIENT_SCENARIOS["infection"], stream=quiet, show_model=False)
    assert "Assumptions:" not in quiet.getvalue()
    assert quiet.getvalue() in text.replace(text[text.index("How the state"):text.index("Belief before")], "")
