import json

from beliefbot.tools import bench_live
from beliefbot.tools.cli import main


def test_bench_live_times_a_served_run_against_the_same_run_unserved(capsys, monkeypatch):
    monkeypatch.setattr(bench_live, "STEPS", 30)
    assert main(["bench", "live", "--json", "--repeat", "1"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["steps"] == 31 and figures["updates"] == 1 + 30 // bench_live.UPDATE_EVERY
    # the client in its own process fetched frames from the served run, at most one per update
    assert 1 <= figures["frames_served"] <= figures["updates"]
    assert figures["served_over_video"] == figures["served_run_s"] / figures["video_run_s"]
    assert figures["served_over_video_brain_cpu"] == figures["served_brain_cpu_s"] / figures["video_brain_cpu_s"]
    assert all(figures[k] > 0 for k in ("video_run_s", "served_run_s", "video_brain_cpu_s", "served_brain_cpu_s"))
