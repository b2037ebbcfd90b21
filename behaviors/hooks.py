"""Hooks for the brain loop: kidnapping, progress, metrics.json, the belief video."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from beliefbot.localization.video import VideoWriter
from beliefbot.maps import Map, Pose
from beliefbot.maps.files import write_png, write_text_atomic

from .brain import Brain, Hook, Update
from .scoring import RunSummary, summarize


class KidnapHook(Hook):
    """Before step ``at_step``, teleport the robot to a random free pose (or ``pose``) at
    least ``min_distance_m`` from where it is. Only a simulated robot can be kidnapped.
    """

    def __init__(self, at_step: int, map: Map, *, rng: np.random.Generator, clearance_m: float,
                 pose: Pose | None = None, min_distance_m: float = 1.5):
        self.at_step = at_step
        self.map = map
        self.rng = rng
        self.clearance_m = clearance_m
        self.pose = pose
        self.min_distance_m = min_distance_m
        #: the index of the first update after the kidnapping, once it happened
        self.kidnap_update: int | None = None
        self.kidnapped_to: Pose | None = None

    def before_step(self, brain: Brain, step: int) -> None:
        if step != self.at_step:
            return
        target = self.pose or self.map.random_free_pose(
            self.rng, self.clearance_m, away_from=brain.robot.true_pose(), min_distance_m=self.min_distance_m)
        brain.robot.kidnap(target)
        self.kidnapped_to = target
        self.kidnap_update = len(brain.updates)


class ProgressHook(Hook):
    """A progress bar over the steps, shown only on a terminal."""

    def __init__(self, total_steps: int, desc: str = "run"):
        self._bar = tqdm(total=total_steps + 1, desc=desc, unit="step", disable=None, leave=False)

    def before_step(self, brain: Brain, step: int) -> None:
        self._bar.update(1)

    def on_update(self, brain: Brain, update: Update) -> None:
        if update.quality is not None:
            self._bar.set_postfix_str(f"err {update.quality.estimate_error_m:.2f} m")

    def close(self, brain: Brain, error: BaseException | None) -> None:
        self._bar.close()


def update_record(update: Update) -> dict:
    """One entry of metrics.json's "updates": the best cell's pose, the estimate with its
    covariance and mass (PoseEstimate.to_dict), the truth and the quality figures."""
    record = {"update": update.index, "step": update.step, "best_pose": update.best_pose.to_list()}
    if update.estimate is not None:
        record.update(update.estimate.to_dict())
    record.update({"true_pose": None if update.true_pose is None else update.true_pose.to_list(),
                   "off_map": update.off_map, "degenerate": update.degenerate,
                   "log_evidence": update.log_evidence, "gaps": len(update.gaps)})
    if update.quality is not None:
        record.update(update.quality.to_dict())
    return record


def run_summary(brain: Brain, kidnap_update: int | None = None, *,
                ended_before_kidnap_step: int | None = None) -> RunSummary:
    """The run's summary, scoring the sub-cell estimate's errors."""
    errors = [None if u.quality is None else (u.quality.estimate_error_m, u.quality.estimate_error_rad)
              for u in brain.updates]
    evidence = [u.log_evidence for u in brain.updates if u.log_evidence is not None]
    off = [u.index for u in brain.updates if u.off_map]
    summary = summarize(errors, kidnap_update=kidnap_update,
                        degenerate_updates=sum(u.degenerate for u in brain.updates), log_evidence=evidence,
                        ended_before_kidnap_step=ended_before_kidnap_step)
    return replace(summary, off_map_updates=len(off), first_off_map_update=off[0] if off else None)


def gap_records(gaps) -> list[dict]:
    """metrics.json's "gaps": each lost link the run survived, as its log line says it."""
    return [{k: v for k, v in g.to_json().items() if k != "kind"} for g in gaps]


def describe_gaps(gaps) -> str:
    """The summary line's words on the gaps in the link: '' when there were none."""
    if not gaps:
        return ""
    total = sum(g.duration_s for g in gaps)
    return f"; {len(gaps)} gap{'s' if len(gaps) > 1 else ''} in the link ({total:.1f} s lost in all)"


def learnt_record(learner) -> dict | None:
    """metrics.json's "sensor_learnt": what an adaptive model's learner (None: a fixed model)
    learnt, from how many updates, which start is in use and every start's log Bayes factor
    against it (None where a start was ruled out, -inf)."""
    if learner is None:
        return None
    return {"updates": learner.learnt, "start": learner.chosen,
            "log_bayes_factors": [v if math.isfinite(v) else None for v in learner.log_evidence],
            "model": learner.mixture.to_dict()}


def describe_learnt(record: dict | None) -> str:
    """The summary line's words on what the sonar model learnt: '' for a fixed model."""
    if record is None:
        return ""
    factors = record["log_bayes_factors"]
    if len(factors) == 1:
        return f"; the sonar model learnt from {record['updates']} updates"
    others = ", ".join(f"start {k} {'ruled out' if v is None else f'{v:.1f}'}"
                       for k, v in enumerate(factors) if k != record["start"])
    return (f"; the sonar model learnt from {record['updates']} updates, in use: start {record['start']} "
            f"(log Bayes factors against it: {others})")


class MetricsHook(Hook):
    """Writes metrics.json when the run ends: every update's figures and a summary."""

    def __init__(self, path: str | Path, kidnap: KidnapHook | None = None, extra: dict | None = None,
                 hand_kidnaps: Callable[[], list[dict]] | None = None):
        self.path = Path(path)
        self.kidnap = kidnap
        self.extra = dict(extra or {})
        #: kidnappings someone asked for during the run (the live page), each
        #: {"before_step", "update", "pose"}: listed in the summary as "hand_kidnaps"
        self.hand_kidnaps = hand_kidnaps
        self.summary: RunSummary | None = None

    def close(self, brain: Brain, error: BaseException | None) -> None:
        kidnap_update = self.kidnap.kidnap_update if self.kidnap else None
        by_hand = self.hand_kidnaps() if self.hand_kidnaps else []
        if kidnap_update is None and by_hand:
            kidnap_update = by_hand[0]["update"]  # scored as the scripted kidnapping would be
        self.summary = run_summary(brain, kidnap_update)
        stopped_by = (brain.stopped_by if error is None else
                      ": ".join(filter(None, (type(error).__name__, str(error)))))
        body = {"updates": [update_record(u) for u in brain.updates],
                "summary": {**self.summary.to_dict(), "steps": brain.steps_taken,
                            "completed": error is None and brain.stopped_by is None,
                            "stopped_by": stopped_by, "gaps": gap_records(brain.gaps), **self.extra}}
        if self.kidnap and self.kidnap.kidnapped_to is not None:
            body["summary"]["kidnapped_to"] = self.kidnap.kidnapped_to.to_list()
        if by_hand:
            body["summary"]["hand_kidnaps"] = by_hand
        if brain.filter.learner is not None:
            body["summary"]["sensor_learnt"] = learnt_record(brain.filter.learner)
        write_text_atomic(self.path, json.dumps(body, indent=1, allow_nan=False) + "\n")


class FrameCache:
    """``render(brain, update)`` once per update for every hook that shows the frame (the
    video, the live page): called again with the same update, it returns the same image."""

    def __init__(self, render: Callable[[Brain, Update], np.ndarray]):
        self.render = render
        self._update: Update | None = None
        self._frame: np.ndarray | None = None

    def __call__(self, brain: Brain, update: Update) -> np.ndarray:
        if self._update is not update:
            self._frame, self._update = self.render(brain, update), update
        return self._frame


class VideoHook(Hook):
    """One frame per update into an mp4, and the last frame as a PNG, via ``render``.

    If the run stops early the frames so far are kept (metrics.json says the run did not
    complete); if rendering itself fails, the partial video is discarded.
    """

    def __init__(self, video_path: str | Path, png_path: str | Path | None,
                 render: Callable[[Brain, Update], np.ndarray], fps: float = 5.0):
        self.video = VideoWriter(video_path, fps=fps)
        self.png_path = None if png_path is None else Path(png_path)
        self.render = render
        self._last: np.ndarray | None = None

    def on_update(self, brain: Brain, update: Update) -> None:
        try:
            self._last = self.render(brain, update)
            self.video.write(self._last)
        except BaseException:
            self.video.abort()
            raise

    def close(self, brain: Brain, error: BaseException | None) -> None:
        self.video.close()
        if self.png_path is not None and self._last is not None:
            write_png(self.png_path, self._last)
