import json

from beliefbot.tools import bench_ranges
from beliefbot.tools.cli import main


def test_bench_ranges_agrees_with_pybullet_on_a_small_grid(capsys, monkeypatch):
    monkeypatch.setattr(bench_ranges, "SHAPE", (12, 10, 8))
    assert main(["bench", "ranges", "--json", "--repeat", "1"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["grid"] == "12x10x8" and figures["rays"] == 12 * 10 * 8 * 8
    assert figures["free_rays"] > 0
    assert figures["agree_2cm_fraction_free"] >= 0.99
    assert figures["reference_max_abs_diff_m"] < 1e-5
    assert figures["large_map_walls"] > 10_000
    for key in ("numba_compile_s", "numba_first_call_cached_s", "fast_s_median", "pybullet_s",
                "speedup_vs_pybullet", "large_map_buckets_s_median"):
        assert figures[key] > 0
