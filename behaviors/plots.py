"""Pictures of a sweep's records: figures a person reads at a glance, as PNG bytes.

matplotlib draws them off-screen (its Agg canvas, through Figure objects: no pyplot state, no
window); it is imported only here, so running a sweep does not need it loaded. Writing the PNG
files is the caller's business.

- ``trace_figure``: a per-update figure (the error of the best pose [m], the mass near the
  truth) against the update, a panel per condition: the median over its runs and a band over
  the middle half of them (25th to 75th percentile).
- ``rates_figure``: per condition, the share of runs converged by update ``converge_by`` and
  recovered within ``recover_within`` updates of the kidnapping, with 95% Wilson intervals.
- ``update_time_figure``: the filter's update time (predict + correct) against the grid's number
  of cells, from timings.jsonl (records hold no times).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np

from .runs import DEFAULT_GRID
from .records import Record

#: z of a two-sided 95% interval
Z_95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion: every p whose score test at ``z``
    does not reject ``successes`` out of ``trials``. (0, 1) for no trials."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    # the interval holds p; at 0 and 1 rounding can leave it a hair outside (10 of 10: 1 - 1e-16)
    return min(max(0.0, centre - half), p), max(min(1.0, centre + half), p)


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def png_bytes(fig) -> bytes:
    """The figure as PNG (no timestamp or software name in it, so the same figure is the same file)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    out = io.BytesIO()
    fig.savefig(out, format="png", metadata={"Software": None})
    return out.getvalue()


def _groups(records: Sequence[Record]) -> dict[str, list[Record]]:
    groups: dict[str, list[Record]] = {r.condition: [] for r in records}
    for r in records:
        if r.status == "ok":
            groups[r.condition].append(r)
    return {k: v for k, v in groups.items() if v}


def trace_bands(runs: Sequence[Record], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(update, 25th percentile, median, 75th percentile) of ``key`` over ``runs``, per update
    index, over the runs that reached it; each ndarray (n_updates,) float64."""
    n = max(len(r.trace) for r in runs)
    values = np.full((len(runs), n), np.nan)
    for i, r in enumerate(runs):
        values[i, :len(r.trace)] = [t[key] for t in r.trace]
    lo, mid, hi = np.nanpercentile(values, [25, 50, 75], axis=0)
    return np.arange(n, dtype=np.float64), lo, mid, hi


def trace_figure(records: Sequence[Record], key: str, *, ylabel: str, log_scale: bool = False,
                 ylim: tuple[float, float] | None = None):
    """``key`` against the update: one panel per condition (three a row), its median (the line
    labelled with the condition) and the band over the middle half of its runs, over the
    other conditions' medians in grey for comparison; dotted, the kidnapping."""
    groups = {label: runs for label, runs in _groups(records).items()
              if all(t.get(key) is not None for r in runs for t in r.trace)}
    ncols = min(3, max(1, len(groups)))
    nrows = max(1, math.ceil(len(groups) / ncols))
    fig = _figure(3.4 * ncols + 0.6, 2.6 * nrows + 0.5)
    axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False).ravel()
    bands = {label: trace_bands(runs, key) for label, runs in groups.items()}
    colours = [f"C{i % 10}" for i in range(len(groups))]
    for ax, (label, (x, lo, mid, hi)), colour in zip(axes, bands.items(), colours):
        for other, (ox, _, omid, _) in bands.items():
            if other != label:
                ax.plot(ox, omid, color="0.75", linewidth=0.8, label="_other")
        ax.fill_between(x, lo, hi, color=colour, alpha=0.25, linewidth=0)
        ax.plot(x, mid, color=colour, linewidth=1.6, label=label)
        kidnaps = [r.summary.kidnap_update for r in groups[label] if r.summary.kidnap_update is not None]
        if kidnaps:
            ax.axvline(float(np.median(kidnaps)), color="0.3", linestyle=":", linewidth=1)
        ax.set_title(label, fontsize="medium")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(groups):]:
        ax.set_visible(False)
    if log_scale:
        axes[0].set_yscale("log")
    if ylim is not None:
        axes[0].set_ylim(*ylim)
    fig.supxlabel("filter update (dotted: the kidnapping)", fontsize="medium")
    fig.supylabel(ylabel, fontsize="medium")
    fig.suptitle("median and middle half of the runs; grey: the other conditions' medians", fontsize="medium")
    return fig


def rates_figure(records: Sequence[Record], *, converge_by: int, recover_within: int):
    groups = _groups(records)
    fig = _figure(8.0, 1.8 + 0.5 * len(groups))
    ax = fig.subplots()
    labels = list(groups)
    y = np.arange(len(labels), dtype=np.float64)
    series = [(f"converged by update {converge_by}", -0.15,
               lambda r: True, lambda s: s.converged_update is not None and s.converged_update <= converge_by),
              (f"recovered within {recover_within} updates of the kidnapping", 0.15,
               lambda r: r.summary.kidnap_update is not None,
               lambda s: s.updates_to_recover is not None and s.updates_to_recover <= recover_within)]
    for name, offset, counts, hit in series:
        rows = []
        for i, label in enumerate(labels):
            runs = [r for r in groups[label] if counts(r)]
            if runs:
                k = sum(hit(r.summary) for r in runs)
                lo, hi = wilson_interval(k, len(runs))
                rows.append((y[i] + offset, k / len(runs), lo, hi, f"{k}/{len(runs)}"))
        if rows:
            ys, p, lo, hi, text = zip(*rows)
            p, lo, hi = np.array(p), np.array(lo), np.array(hi)
            bars = ax.errorbar(p, ys, xerr=[p - lo, hi - p], fmt="o", capsize=3, label=name)
            for yy, pp, t in zip(ys, hi, text):
                ax.annotate(t, (pp, yy), xytext=(4, -3), textcoords="offset points", fontsize="x-small",
                            color=bars.lines[0].get_color())
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xlim(0.0, 1.12)
    ax.set_xlabel("share of runs (bars: 95% Wilson interval)")
    ax.grid(True, axis="x", alpha=0.3)
    fig.legend(fontsize="small", loc="outside upper center", ncols=2)
    return fig


def update_times(records: Sequence[Record], timings: Sequence[dict]) -> dict[str, list[tuple[int, float]]]:
    """Per condition, (grid cells, seconds per filter update) of each run that ran to the end,
    from its last completed attempt in ``timings`` that timed its filter."""
    last = {t["run"]: t for t in timings if t.get("status") == "ok" and t.get("filter_update_s") is not None}
    out: dict[str, list[tuple[int, float]]] = {}
    for r in records:
        t = last.get(r.run_id)
        if r.status == "ok" and t is not None:
            cells = int(np.prod(r.config.get("grid", DEFAULT_GRID)))
            out.setdefault(r.condition, []).append((cells, t["filter_update_s"]))
    return out


def update_time_figure(records: Sequence[Record], timings: Sequence[dict]):
    fig = _figure(7.0, 4.5)
    ax = fig.subplots()
    for label, points in update_times(records, timings).items():
        cells = np.array([c for c, _ in points], dtype=np.float64)
        ms = np.array([s for _, s in points]) * 1e3
        sizes = np.unique(cells)
        line, = ax.plot(sizes, [np.median(ms[cells == c]) for c in sizes], marker="o", label=label)
        ax.scatter(cells, ms, s=8, color=line.get_color(), alpha=0.35)
    from matplotlib.ticker import FormatStrFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.set_xlabel("grid cells (nx * ny * ntheta)")
    ax.set_ylabel("predict + correct [ms]")
    ax.set_title("filter update time: each run's median (dots), their median", fontsize="medium")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def sweep_figures(records: Sequence[Record], timings: Sequence[dict], *, converge_by: int,
                  recover_within: int) -> dict[str, bytes]:
    """Every figure the records can fill, by file stem: error, mass, rates, update_time."""
    if not _groups(records):
        return {}
    figures = {"error": trace_figure(records, "estimate_error_m", ylabel="error of the estimate [m]", log_scale=True),
               "mass": trace_figure(records, "mass_near_truth", ylabel="mass within 0.25 m and 15 deg of the truth",
                                    ylim=(0.0, 1.0)),
               "rates": rates_figure(records, converge_by=converge_by, recover_within=recover_within)}
    if update_times(records, timings):
        figures["update_time"] = update_time_figure(records, timings)
    return {name: png_bytes(fig) for name, fig in figures.items()}
