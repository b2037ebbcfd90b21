"""Benchmark: encoding a run's belief frames, OpenCV's mp4v writer against PyAV's H.264 and VP9.

The frames are a real run's: a simulated run in the tutorial world (a filter update every
step, kidnapped halfway) is recorded, then replayed with the run's own frame renderer, and
every frame kept in memory. Each writer then encodes the same frames to a file, ``--repeat``
times (default 3); per writer: encode_ms_per_frame (wall, median over the repeats),
frames_per_s, cpu_ms_per_frame (the process's CPU time, every encoder thread's, which a busy
machine inflates less than the wall time), bytes and bytes_per_frame; ratios against mp4v in
the same run (fps_vs_mp4v above 1 is faster, cpu_vs_mp4v and bytes_vs_mp4v below 1 cheaper
and smaller). render_ms_per_frame is what drawing a frame costs,
for scale: a run's video costs rendering plus encoding per update.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from beliefbot.behaviors.brain import Hook
from beliefbot.behaviors.runs import RunConfig, frame_renderer, replay
from beliefbot.behaviors.runs import run as run_localization
from beliefbot.localization.video import VideoWriter

#: steps of the recorded run; with an update every step, as many frames plus one
STEPS = 60


class _Frames(Hook):
    """Keeps every update's frame and how long it took to draw."""

    def __init__(self):
        self.frames: list[np.ndarray] = []
        self.render_s: list[float] = []

    def on_update(self, brain, update) -> None:
        t0 = time.perf_counter()
        self.frames.append(frame_renderer(brain, update))
        self.render_s.append(time.perf_counter() - t0)


def run_frames(folder: Path, steps: int | None = None) -> _Frames:
    """A recorded run's frames (``steps`` steps, default STEPS), drawn by replaying its log."""
    steps = STEPS if steps is None else steps
    run_localization(RunConfig(steps=steps, update_every=1, seed=0, video=False, progress=False, kidnap_at=steps // 2),
        folder / "run")
    frames = _Frames()
    replay(folder / "run" / "log.jsonl", hooks=[frames])
    return frames


def write_mp4v(path: Path, frames: list[np.ndarray], fps: float) -> None:
    """The writer runs used before: OpenCV's MPEG-4 Part 2 (mp4v)."""
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w + w % 2, h + h % 2))
    for f in frames:
        writer.write(np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge"))
    writer.release()


def write_pyav(path: Path, frames: list[np.ndarray], fps: float) -> None:
    with VideoWriter(path, fps=fps) as video:
        for f in frames:
            video.write(f)


WRITERS = {"mp4v": ("mp4", write_mp4v), "h264": ("mp4", write_pyav), "vp9": ("webm", write_pyav)}


def run(args) -> dict:
    repeat = args.repeat or 3
    figures: dict = {}
    with tempfile.TemporaryDirectory(prefix="beliefbot-bench-video-") as tmp:
        folder = Path(tmp)
        frames = run_frames(folder)
        h, w = frames.frames[0].shape[:2]
        figures.update({"frames": len(frames.frames), "frame_size": f"{w}x{h}",
                        "render_ms_per_frame": 1e3 * statistics.median(frames.render_s)})
        for name, (suffix, write) in WRITERS.items():
            path = folder / f"{name}.{suffix}"
            seconds, cpu_seconds = [], []
            for _ in range(repeat):
                path.unlink(missing_ok=True)
                t0, c0 = time.perf_counter(), time.process_time()
                write(path, frames.frames, 5.0)
                seconds.append(time.perf_counter() - t0)
                cpu_seconds.append(time.process_time() - c0)
            per_frame = statistics.median(seconds) / len(frames.frames)
            size = path.stat().st_size
            figures.update({f"{name}_encode_ms_per_frame": 1e3 * per_frame, f"{name}_frames_per_s": 1 / per_frame,
                            f"{name}_cpu_ms_per_frame": 1e3 * statistics.median(cpu_seconds) / len(frames.frames),
                            f"{name}_bytes": size, f"{name}_bytes_per_frame": size / len(frames.frames)})
    for name in ("h264", "vp9"):
        figures[f"{name}_fps_vs_mp4v"] = figures[f"{name}_frames_per_s"] / figures["mp4v_frames_per_s"]
        figures[f"{name}_cpu_vs_mp4v"] = figures[f"{name}_cpu_ms_per_frame"] / figures["mp4v_cpu_ms_per_frame"]
        figures[f"{name}_bytes_vs_mp4v"] = figures[f"{name}_bytes"] / figures["mp4v_bytes"]
    return figures

