import json

from beliefbot.tools import bench_filter
from beliefbot.tools.cli import main


def test_bench_filter_prints_both_implementations_and_the_ratio(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path))
    monkeypatch.setattr(bench_filter, "CASES", (("12x10x8", (12, 10, 8), 2),))
    assert main(["bench", "filter", "--json", "--repeat", "3"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert set(figures) == {f"12x10x8_{k}" for k in ("fast_ms", "numpy_ms", "speedup", "chunks", "one_thread_ms",
                                                     "two_threads_ms", "belief_copy_ms")}
    assert figures["12x10x8_chunks"] == 1
    for key in ("fast_ms", "numpy_ms", "one_thread_ms", "two_threads_ms", "belief_copy_ms"):
        assert figures[f"12x10x8_{key}"] > 0
