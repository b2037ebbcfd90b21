"""Smoke tests of `beliefbot bench ranges`: on a small grid the command runs, prints every
figure, and the figures are sane (finite, positive, the fast table agreeing with PyBullet's
rays). The speed figures themselves are the bench's to measure, not the suite's to check."""

import json
import math

from beliefbot.tools import bench_ranges
from beliefbot.tools.cli import main


def test_bench_ranges_smoke_prints_sane_figures_and_agrees_with_pybullet(capsys, monkeypatch):
    monkeypatch.setattr(bench_ranges, "SHAPE", (12, 10, 8))
    assert main(["bench", "ranges", "--json", "--repeat", "1"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["grid"] == "12x10x8" and figures["rays"] == 12 * 10 * 8 * 8
    assert figures["free_rays"] > 0
    assert figures["agree_2cm_fraction_free"] >= 0.99
    assert figures["reference_max_abs_diff_m"] < 1e-5
    assert figures["large_map_walls"] > 10_000
    for key in ("numba_compile_s", "numba_first_call_cached_s", "fast_s_median", "pybullet_s",
                "speedup_vs_pybullet", "large_map_strips_s_median"):
        assert math.isfinite(figures[key]) and figures[key] > 0, key


def test_bench_ranges_smoke_on_a_map_file_samples_pybullet(capsys, tmp_path, monkeypatch):
    from beliefbot.tools.floorplan import write_building_map
    monkeypatch.setattr(bench_ranges, "SAMPLED_RAYS", 3000)
    path = write_building_map(tmp_path / "floor.map", width_m=9.0, height_m=9.0, walls=3000, seed=1)
    assert main(["bench", "ranges", "--json", "--repeat", "1", "--map", str(path), "--grid", "30x30x12"]) == 0
    f = json.loads(capsys.readouterr().out)
    assert f["grid"] == "30x30x12" and f["rays"] == 30 * 30 * 12 * 8 and f["walls"] > 2000
    assert f["pybullet_sampled_rays"] == 3000
    assert f["agree_2cm_fraction_free"] >= 0.99 and f["free_rays_sampled"] > 1000
    for key in ("probe_ms", "pybullet_s_sampled", "pybullet_s_scaled", "speedup_vs_pybullet", "fast_s_median",
                "bins_s_median", "bins_over_fast"):
        assert math.isfinite(f[key]) and f[key] > 0, key
    # all 3000 sampled rays stand for more than themselves
    assert f["pybullet_s_scaled"] > f["pybullet_s_sampled"]
