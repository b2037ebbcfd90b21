"""Scoring a run: when the estimate converged, when it recovered from a kidnapping."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

#: what "localized" means in the summaries and the experiments' targets
TOLERANCE_M = 0.3
TOLERANCE_RAD = math.radians(30.0)
#: how many consecutive updates must stay within the tolerance to count as converged
HOLD_UPDATES = 3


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

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        parts = []
        if self.final_error_m is None:
            parts.append(f"{self.updates} updates (no true pose to score against)")
        else:
            parts.append(f"{self.updates} updates; converged at update {self.converged_update}"
                         if self.converged_update is not None else f"{self.updates} updates; never converged")
            if self.kidnap_update is not None:
                parts.append(f"kidnapped before update {self.kidnap_update}, "
                             + (f"recovered at update {self.recovered_update} ({self.updates_to_recover} updates)"
                                if self.recovered_update is not None else "not recovered"))
            parts.append(f"final error {self.final_error_m:.2f} m, {math.degrees(self.final_error_rad):.0f} deg")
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


def summarize(errors: Sequence[tuple[float, float] | None], *, kidnap_update: int | None = None,
              degenerate_updates: int = 0) -> RunSummary:
    """Summarise per-update (error_m, error_rad) pairs (None where the truth is unknown)."""
    n = len(errors)
    if n == 0 or any(e is None for e in errors):
        return RunSummary(n, None, kidnap_update, None, None, None, None, None, degenerate_updates)
    ok = [within(m, r) for m, r in errors]
    end = kidnap_update if kidnap_update is not None else n
    converged = first_held(ok[:end], 0)
    recovered = None if kidnap_update is None else first_held(ok, kidnap_update)
    return RunSummary(
        updates=n, converged_update=converged, kidnap_update=kidnap_update, recovered_update=recovered,
        updates_to_recover=None if recovered is None else recovered - kidnap_update,
        final_error_m=errors[-1][0], final_error_rad=errors[-1][1],
        mean_error_m=sum(m for m, _ in errors) / n, degenerate_updates=degenerate_updates)
