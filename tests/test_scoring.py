import math

from beliefbot.behaviors.scoring import first_held, summarize

GOOD, BAD = (0.1, 0.1), (1.0, 0.1)
WRONG_WAY = (0.1, math.radians(40))


def test_first_held_needs_consecutive_updates():
    ok = [False, True, False, True, True, True, False]
    assert first_held(ok, 0, hold=3) == 3
    assert first_held(ok, 0, hold=4) is None
    assert first_held([False, True, True], 0, hold=3) == 1  # holds to the end of the run


def test_summary_of_a_kidnapped_run_by_hand():
    errors = [BAD, BAD, GOOD, BAD, GOOD, GOOD, GOOD, GOOD, BAD, BAD, WRONG_WAY, GOOD, GOOD, GOOD]
    s = summarize(errors, kidnap_update=8, degenerate_updates=1)
    assert s.converged_update == 4
    assert s.recovered_update == 11 and s.updates_to_recover == 3
    assert s.final_error_m == 0.1 and s.updates == 14
    assert "converged at update 4" in s.describe() and "recovered at update 11 (3 updates)" in s.describe()
    assert "impossible" in s.describe()


def test_summary_without_truth_or_convergence():
    assert summarize([None, None]).converged_update is None
    assert "no true pose" in summarize([None]).describe()
    s = summarize([BAD] * 5)
    assert s.converged_update is None and "never converged" in s.describe()


def test_tracking_figures_by_hand():
    # converged at 1; kidnapped before update 5; the 40 updates from 5 on are left out
    errors = [BAD, GOOD, (0.2, 0.0), GOOD, BAD] + [BAD] * 40 + [(0.05, 0.2), BAD, (0.4, 0.0)]
    s = summarize(errors, kidnap_update=5, log_evidence=[-3.0, -1.0])
    assert s.converged_update == 1
    # counted: updates 1-4 and 45-47: errors 0.1, 0.2, 0.1, 1.0, 0.05, 1.0, 0.4 m
    assert s.tracked_fraction == 4 / 7 and s.tracked_updates == 7
    assert s.median_tracking_error_m == 0.2
    assert s.median_tracking_error_rad == 0.1
    assert s.mean_log_evidence == -2.0
    assert "tracking: 57% of updates" in s.describe()


def test_a_run_that_ended_before_its_kidnapping_says_so():
    s = summarize([GOOD] * 6, ended_before_kidnap_step=250)
    assert s.kidnap_update is None
    text = s.describe()
    assert "ended before its kidnapping (planned before step 250)" in text
    assert "not recovered" not in text
