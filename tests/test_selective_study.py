import json

import numpy as np
import pytest

from beliefbot.behaviors.runs import ReplaySettings
from beliefbot.behaviors.filter_study import kidnap_update
from beliefbot.behaviors.scoring import summarize
from beliefbot.behaviors.selective_study import RESULTS_FILE, SelectiveReplay, study, table
from beliefbot.localization import GridFilter, PoseGrid
from beliefbot.localization.ranges import expected_range_bins
from beliefbot.maps import load_map
from beliefbot.robot import read_log
from beliefbot.tools.cli import main


def test_the_table_by_hand():
    rs = [SelectiveReplay("a", 0, 10, 5, 0.002, 3, 0.01, 2.0, 1.0, 1.0, 0.5, True, False, (0.1, 0.3), (0.2,)),
          SelectiveReplay("a", 1, 10, 1, 0.03, 7, 0.2, 2.0, 2.0, 0.8, None, True, True, (0.2,), ()),
          SelectiveReplay("b", 0, 20, 0, 0.0, 0, 0.0, 1.0, 1.5)]
    a, b = table(rs)
    assert a == {"world": "a", "runs": 2, "selective_share": pytest.approx(0.3), "selective_share_min": 0.1,
                 "selective_share_max": 0.5, "worst_tv": 0.03, "median_worst_tv": pytest.approx(0.016),
                 "over_001": 1, "apart_m": 0.2, "cpu_ratio": pytest.approx(3.0 / 4.0),
                 # a run that never converged (None) is left out of the tracked share
                 "tracked_full": pytest.approx(0.9), "tracked_selective": 0.5,
                 "recovered_full": 2, "recovered_selective": 1,
                 "error_full_m": 0.2, "error_selective_m": 0.2}
    assert b["over_001"] == 0 and b["cpu_ratio"] == 1.5 and b["selective_share"] == 0.0
    assert b["tracked_full"] is None and b["recovered_selective"] is None and b["error_full_m"] is None


def test_a_replayed_pair_is_the_two_filters_compared_update_by_update(tmp_path):
    results = study(tmp_path, worlds=["tutorial"], seeds=[2], steps=60, workers=1)
    assert json.loads((tmp_path / RESULTS_FILE).read_text())[0]["seed"] == 2
    r = results[0]
    # by hand: the same log through a full and a forced-selective filter, the largest TV
    log = read_log(tmp_path / "tutorial-seed2" / "log.jsonl")
    grid = PoseGrid(load_map("tutorial"), 50, 50, 36)  # 10 cm cells on the 5 m room, 36 headings
    bins = expected_range_bins(grid.map, grid, grid.geometry, progress=False)
    settings = ReplaySettings.from_header(log.header.extra, "log")
    full, sel = (GridFilter(grid, bins, motion=settings.motion, sensor=settings.sensor, selective=f) for f in (False, True))
    tvs, previous, errors = [], None, {full: [], sel: []}
    for rec in log.steps[::5]:
        for f in (full, sel):
            if previous is not None:
                f.predict(rec.odometry.relative_to(previous))
            f.correct(rec.sonar)
            p = f.estimate().pose
            errors[f].append((p.distance_to(rec.true_pose), p.angle_to(rec.true_pose)))
        previous = rec.odometry
        tvs.append(0.5 * np.abs(full.belief - sel.belief).sum())
    assert r.updates == len(tvs) == 13
    assert r.worst_tv == pytest.approx(max(tvs), abs=1e-12) and r.worst_tv_update == int(np.argmax(tvs))
    assert r.selective_updates == sel.selective_updates
    # against the truth: the same scoring as a run's (behaviors.scoring), for each filter
    kidnap = kidnap_update(log, len(tvs), 5)
    assert kidnap is not None  # the study's runs are kidnapped halfway
    for f, tracked, found in ((full, r.tracked_full, r.recovered_full), (sel, r.tracked_selective, r.recovered_selective)):
        s = summarize(errors[f], kidnap_update=kidnap)
        assert tracked == s.tracked_fraction
        assert found == (s.updates_to_recover is not None and s.updates_to_recover <= 40)
    # the command prints the table from the same logs (recorded above, not again)
    assert main(["experiment", "selective", "--worlds", "tutorial", "--seeds", "1", "--logs", str(tmp_path),
                 "--steps", "60", "--workers", "1", "--json"]) == 0


@pytest.fixture(scope="module")
def realistic_seed5(tmp_path_factory):
    """The study's tutorial seed 5 (`beliefbot run --steps 500 --seed 5` as shipped: the realistic
    ring, kidnapped at step 250), kept as a log in tests/data, replayed through both filters."""
    import gzip
    from pathlib import Path
    from beliefbot.behaviors.selective_study import replay_pair
    log = tmp_path_factory.mktemp("seed5") / "log.jsonl"
    log.write_bytes(gzip.decompress((Path(__file__).parent / "data" / "tutorial-realistic-seed5.jsonl.gz").read_bytes()))
    return replay_pair(log)


def test_on_the_realistic_ring_selective_updates_engage_and_both_filters_find_the_robot(realistic_seed5):
    r = realistic_seed5
    assert r.updates == 101 and r.selective_updates >= 10
    assert r.recovered_full and r.recovered_selective
    assert r.tracked_full >= 0.9 and r.tracked_selective >= 0.9


@pytest.mark.xfail(strict=True, reason="on the realistic ring selective updates do not always stay within total "
                                       "variation 0.01 of full ones (README: selective against full updates)")
def test_on_the_realistic_ring_selective_updates_stay_within_total_variation_001(realistic_seed5):
    # a look-alike place outside the window grows in the full filter and not in the selective one
    # until the next full update: here 0.0135 at update 99
    assert realistic_seed5.worst_tv <= 0.01, (realistic_seed5.worst_tv, realistic_seed5.worst_tv_update)
