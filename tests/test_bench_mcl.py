"""Smoke test of `beliefbot bench mcl`: it runs, prints every figure, and they are sane; the
ratios are the bench's to measure, not the suite's to recompute."""

import json
import math

from beliefbot.maps import PIONEER_3DX
from beliefbot.tools import bench_mcl
from beliefbot.tools.cli import main


def test_bench_mcl_smoke_prints_sane_figures_for_both_implementations(capsys, monkeypatch):
    monkeypatch.setattr(bench_mcl, "CASES", (("tiny", "tutorial", PIONEER_3DX, 300),))
    assert main(["bench", "mcl", "--json", "--repeat", "3"]) == 0
    figures = json.loads(capsys.readouterr().out)
    keys = ("fast_weigh_ms", "fast_update_ms", "numpy_weigh_ms", "numpy_update_ms", "fast_weighs_per_s",
            "fast_updates_per_s", "weigh_speedup", "update_speedup", "same_bins")
    assert set(figures) == {f"tiny_{k}" for k in keys}
    assert all(math.isfinite(figures[f"tiny_{k}"]) and figures[f"tiny_{k}"] > 0 for k in keys)
    # both implementations cast the same ranges, but for the odd one on a bin edge
    assert figures["tiny_same_bins"] > 0.99


def test_the_sixteen_ray_ring_mirrors_the_front_one():
    ring = bench_mcl.sixteen_sonars()
    assert ring.n_sonars == 16
    for front, back in zip(PIONEER_3DX.sonars, reversed(ring.sonars[8:])):
        assert back.x == -front.x and back.y == front.y
