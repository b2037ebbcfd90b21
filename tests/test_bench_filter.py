"""Smoke tests of `beliefbot bench filter`: it runs, prints every figure, and they are sane
(finite, positive, shares within [0, 1], the counts those of the grid and ring asked for); the
ratios are the bench's to measure, not the suite's to recompute."""

import json
import math

from beliefbot.maps import load_map
from beliefbot.tools import bench_filter
from beliefbot.tools.cli import main
from beliefbot.tools.floorplan import write_building_map


def test_bench_filter_smoke_prints_sane_figures(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path))
    monkeypatch.setattr(bench_filter, "CASES", (("12x10x8", "tutorial", (12, 10, 8)),))
    assert main(["bench", "filter", "--json", "--repeat", "3"]) == 0
    figures = json.loads(capsys.readouterr().out)
    for key in ("probe_ms", "full_ms", "full_ratio", "tracking_ms", "tracking_ratio", "numpy_ms", "numpy_ratio",
                "refit_ms", "refit_ratio", "refit_one_start_ms", "refit_starts_ratio", "peak_rss_mb"):
        assert math.isfinite(figures[f"12x10x8_{key}"]) and figures[f"12x10x8_{key}"] > 0, key
    assert figures["12x10x8_cells"] == 12 * 10 * 8 and figures["12x10x8_sonars"] == 8
    assert 0 <= figures["12x10x8_selective_share"] <= 1


def test_bench_filter_smoke_on_a_map_file_with_8_and_16_sonars_and_a_whole_run(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path))
    path = write_building_map(tmp_path / "floor.map", width_m=9.0, height_m=9.0, walls=3000, seed=1)
    assert len(load_map(str(path)).walls) > 2000
    assert main(["bench", "filter", "--json", "--repeat", "3", "--map", str(path), "--grid", "30x30x12",
                 "--run-steps", "3"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["grid"] == "30x30x12"
    assert figures["s8_sonars"] == 8 and figures["s16_sonars"] == 16
    for key in ("s8_full_ratio", "s16_full_ratio", "sixteen_over_eight"):
        assert math.isfinite(figures[key]) and figures[key] > 0, key
    assert figures["run_steps"] == 3 and figures["run_peak_rss_mb"] > figures["s8_peak_rss_mb"] / 4
