import json

from beliefbot.tools import bench_video
from beliefbot.tools.cli import main


def test_bench_video_encodes_a_runs_frames_with_each_writer_and_gives_the_ratios(capsys, monkeypatch):
    monkeypatch.setattr(bench_video, "STEPS", 4)
    assert main(["bench", "video", "--json", "--repeat", "1"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["frames"] == 4 + 1  # an update every step, the settle step's first
    w, h = (int(v) for v in figures["frame_size"].split("x"))
    assert w > 600 and h > 300
    for name in ("mp4v", "h264", "vp9"):
        assert figures[f"{name}_bytes"] > 1000
        assert figures[f"{name}_bytes_per_frame"] == figures[f"{name}_bytes"] / 5
        assert abs(figures[f"{name}_frames_per_s"] * figures[f"{name}_encode_ms_per_frame"] - 1e3) < 1e-6
    for name in ("h264", "vp9"):
        assert figures[f"{name}_fps_vs_mp4v"] == figures[f"{name}_frames_per_s"] / figures["mp4v_frames_per_s"]
        assert figures[f"{name}_bytes_vs_mp4v"] == figures[f"{name}_bytes"] / figures["mp4v_bytes"]
        assert figures[f"{name}_cpu_vs_mp4v"] == figures[f"{name}_cpu_ms_per_frame"] / figures["mp4v_cpu_ms_per_frame"]
    assert figures["render_ms_per_frame"] > 0
