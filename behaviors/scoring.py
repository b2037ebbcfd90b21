"""Scoring a run: when the estimate converged, when it recovered from a kidnapping, how well it
tracked in between. The errors scored are those of the sub-cell estimate (Quality.estimate_*)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass

#: what "localized" means in the summaries and the experiments' targets
TOLERANCE_M = 0.3
TOLERANCE_RAD = math.radians(30.0)
#: how many consecutive updates must stay within the tolerance to count as converged
HOLD_UPDATES = 3
#: the updates after a kidnapping left out of the tracking figures (the time allowed to recover)
RECOVER_WITHIN = 40


@dataclass(frozen=True)
class RunSummary:
    """A run in a few numbers; update indices count filter updates from 0, None if never."""

    updates: int
    converged_update: int | None
    kidnap_update: int | None
    recovered_update: int | None
    updates_to_recover: int | None
    final_error_m: float | None
    final_error_rad: float | None
    mean_error_m: float | None
    degenerate_updates: int
    #: the updates after converging, except the RECOVER_WITHIN after a kidnapping: the share
    #: within the tolerance, and the median estimate error [m], [rad] over them
    tracked_fraction: float | None = None
    tracked_updates: int = 0
    median_tracking_error_m: float | None = None
    median_tracking_error_rad: float | None = None
    #: mean over updates of log Pr(reading | belief before it) (natural log, range bins)
    mean_log_evidence: float | None = None
    #: the step a kidnapping was planned before, when the run ended before reaching it
    ended_before_kidnap_step: int | None = None
    #: updates at which the true pose was outside the map's bounds (where the grid cannot
    #: follow the robot), and the first of them
    off_map_updates: int = 0
    first_off_map_update: int | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        parts = []
        if self.final_error_m is None:
            parts.append(f"{self.updates} updates (no true pose to score against)")
        else:
            parts.append(f"{self.updates} updates; converged at update {self.converged_update}"
                         if self.converged_update is not None else f"{self.updates} updates; never converged")
            if self.ended_before_kidnap_step is not None:
                parts.append(f"the run ended before its kidnapping (planned before step "
                             f"{self.ended_before_kidnap_step})")
            if self.kidnap_update is not None:
                parts.append(f"kidnapped before update {self.kidnap_update}, "
                             + (f"recovered at update {self.recovered_update} ({self.updates_to_recover} updates)"
                                if self.recovered_update is not None else "not recovered"))
            if self.median_tracking_error_m is not None:
                parts.append(f"tracking: {self.tracked_fraction:.0%} of updates within "
                             f"{TOLERANCE_M} m and {math.degrees(TOLERANCE_RAD):.0f} deg, median error "
                             f"{100 * self.median_tracking_error_m:.1f} cm, "
                             f"{math.degrees(self.median_tracking_error_rad):.1f} deg")
            parts.append(f"final error {self.final_error_m:.2f} m, {math.degrees(self.final_error_rad):.0f} deg")
        if self.off_map_updates:
            parts.append(f"the robot left the map at update {self.first_off_map_update} and was outside it at "
                         f"{self.off_map_updates} updates, where the filter cannot follow it")
        if self.degenerate_updates:
            parts.append(f"{self.degenerate_updates} updates found the reading impossible everywhere")
        return "; ".join(parts)


def within(error_m: float, error_rad: float) -> bool:
    return error_m <= TOLERANCE_M and error_rad <= TOLERANCE_RAD


def first_held(ok: Sequence[bool], start: int, hold: int = HOLD_UPDATES) -> int | None:
    """First index >= start from which ok holds for ``hold`` updates (or to the end)."""
    for i in range(start, len(ok)):
        window = ok[i:i + hold]
        if all(window) and (len(window) == hold or i + len(window) == len(ok)):
            return i
    return None


def tracking_updates(n: int, converged: int | None, kidnap_update: int | None,
                     recover_within: int = RECOVER_WITHIN) -> list[int]:
    """The updates the tracking figures count: from convergence on, except the
    ``recover_within`` updates from a kidnapping on."""
    if converged is None:
        return []
    skip = range(0) if kidnap_update is None else range(kidnap_update, kidnap_update + recover_within)
    return [i for i in range(converged, n) if i not in skip]


def summarize(errors: Sequence[tuple[float, float] | None], *, kidnap_update: int | None = None,
              degenerate_updates: int = 0, log_evidence: Sequence[float] | None = None,
              ended_before_kidnap_step: int | None = None) -> RunSummary:
    """Summarise per-update (error_m, error_rad) pairs (None where the truth is unknown).

    log_evidence: per update, log Pr(reading | belief), for the mean; ended_before_kidnap_step:
    a kidnapping that was planned but not reached (then kidnap_update must be None)."""
    n = len(errors)
    mean_log_evidence = float(statistics.fmean(log_evidence)) if log_evidence else None
    if n == 0 or any(e is None for e in errors):
        return RunSummary(n, None, kidnap_update, None, None, None, None, None, degenerate_updates,
                          mean_log_evidence=mean_log_evidence, ended_before_kidnap_step=ended_before_kidnap_step)
    ok = [within(m, r) for m, r in errors]
    end = kidnap_update if kidnap_update is not None else n
    converged = first_held(ok[:end], 0)
    recovered = None if kidnap_update is None else first_held(ok, kidnap_update)
    tracked = tracking_updates(n, converged, kidnap_update)
    return RunSummary(
        updates=n, converged_update=converged, kidnap_update=kidnap_update, recovered_update=recovered,
        updates_to_recover=None if recovered is None else recovered - kidnap_update,
        final_error_m=errors[-1][0], final_error_rad=errors[-1][1],
        mean_error_m=sum(m for m, _ in errors) / n, degenerate_updates=degenerate_updates,
        tracked_fraction=sum(ok[i] for i in tracked) / len(tracked) if tracked else None,
        tracked_updates=len(tracked),
        median_tracking_error_m=statistics.median(errors[i][0] for i in tracked) if tracked else None,
        median_tracking_error_rad=statistics.median(errors[i][1] for i in tracked) if tracked else None,
        mean_log_evidence=mean_log_evidence, ended_before_kidnap_step=ended_before_kidnap_step)
