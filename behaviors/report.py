"""A run's report page: one HTML file beside the run's outputs, opened straight from the disk.

``write_report`` writes ``NAME.html`` and its figures ``NAME-error.png``, ``NAME-paths.png``,
``NAME-evidence.png``, ``NAME-sonar.png`` into a folder, from a run log (robot/log.py) and the
run's metrics (metrics.json's body: "updates" and "summary"). The page shows the belief video
inline, the summary line and table, the figures and the run's settings. Every link is
relative, so the folder can be moved, zipped or served as it is; every string that came from
a log or a metrics file is HTML-escaped.

``write_sweep_index`` writes a sweep folder's ``index.html``: its table, its figures and a
link to each run's report where the run kept its log.

Figures are drawn with matplotlib's Agg canvas (imported only here and in plots.py).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, fields
from html import escape
from pathlib import Path
from urllib.parse import quote

import numpy as np

from beliefbot.localization.video import video_codec
from beliefbot.maps import BeliefbotError, Map
from beliefbot.maps.files import write_bytes_atomic, write_text_atomic
from beliefbot.robot import LogError, RunLog, read_log

from .scoring import RunSummary
from .tables import html_table

#: the video a run folder may hold, in the order a report prefers them
VIDEO_NAMES = ("belief.mp4", "belief.webm")
#: codecs a browser's <video> plays, as FFmpeg names them
BROWSER_CODECS = ("h264", "vp9", "vp8", "av1")
#: a jump of the true pose between two steps longer than this [m] is a kidnapping, drawn as a
#: gap rather than a line across the map (a step moves a Pioneer well under 0.2 m)
KIDNAP_JUMP_M = 0.5


class ReportError(BeliefbotError):
    """A report that cannot be written: no log or metrics in the folder, or unreadable ones."""


@dataclass(frozen=True)
class ReportFiles:
    """What ``write_report`` wrote: the page, its figures by name, the video it links (or None)."""

    page: Path
    figures: dict[str, Path]
    video: Path | None


def read_metrics(path: str | Path) -> dict:
    """metrics.json's body, checked for the two fields a report reads."""
    path = Path(path)
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{path}: no such file; expected the run's metrics.json") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: cannot read the run's metrics ({exc})") from None
    if not (isinstance(body, dict) and isinstance(body.get("updates"), list)
            and isinstance(body.get("summary"), dict)
            and all(isinstance(u, dict) for u in body["updates"])):
        raise ReportError(f"{path}: expected an object with 'updates' (a list of objects) and 'summary'")
    return body


def read_run_dir(run_dir: str | Path) -> tuple[RunLog, dict]:
    """A run folder's log.jsonl and metrics.json, read and checked; one-line errors."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(f"{run_dir}: not a folder; expected a run folder (log.jsonl, metrics.json)")
    if not (run_dir / "log.jsonl").exists():
        raise ReportError(f"{run_dir}: no log.jsonl here; expected a run folder (log.jsonl, metrics.json)")
    try:
        log = read_log(run_dir / "log.jsonl")
    except LogError as exc:
        raise ReportError(str(exc)) from None
    return log, read_metrics(run_dir / "metrics.json")


# -- what the page says -----------------------------------------------------------------------------

def summary_line(summary: dict) -> str:
    """The run's one-line summary as ``beliefbot run`` prints it ("" if the metrics predate a field)."""
    names = {f.name for f in fields(RunSummary)}
    try:
        return RunSummary(**{k: v for k, v in summary.items() if k in names}).describe()
    except (TypeError, ValueError):
        return ""


def settings_rows(log: RunLog, settings: dict | None = None) -> list[tuple[str, str]]:
    """(name, value) rows of the run's settings: the log header's, with ``settings`` (a
    ReplaySettings.to_header()) over them where a replay chose others."""
    extra = {**log.header.extra, **{k: v for k, v in (settings or {}).items() if v is not None}}
    geometry = log.header.geometry
    rows = [("robot", log.header.robot),
            ("robot type", f"{geometry.name}: a ring of {geometry.n_sonars} sonars, radius {geometry.radius:.2f} m"),
            ("world", str(extra.get("world") or log.header.map_name))]
    grid = extra.get("grid")
    kind = extra.get("filter") or "grid"
    if kind == "mcl" and isinstance(extra.get("mcl"), dict):
        mcl = extra["mcl"]
        rows.append(("filter", f"mcl, {mcl.get('min_particles')}-{mcl.get('max_particles')} particles"))
    else:
        rows.append(("filter", kind))
    if isinstance(grid, list):
        rows.append(("grid", " x ".join(str(k) for k in grid)))
    model = extra.get("sensor_model")
    if isinstance(model, dict):
        text = str(model.get("model", "?"))
        if "sigma_m" in model:
            text += f", sigma {model['sigma_m']} m"
        rows.append(("sensor model", text))
    if extra.get("update_every") is not None:
        rows.append(("update every", f"{extra['update_every']} steps"))
    rows.append(("step", f"{log.header.step_duration_s:g} s"))
    rows.append(("steps recorded", str(len(log.steps))))
    rows.append(("seed", str(log.header.seed)))
    if extra.get("kidnap_at") is not None:
        rows.append(("kidnap", f"before step {extra['kidnap_at']}"))
    return rows


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return str(value)


def _link(target: Path, folder: Path) -> str:
    """A relative URL from a page in ``folder`` to ``target``, escaped for an attribute."""
    return escape(quote(Path(os.path.relpath(target, folder)).as_posix()), quote=True)


# -- figures -----------------------------------------------------------------------------------------

def _figure(width_in: float, height_in: float, *, left=0.1, right=0.97, bottom=0.12, top=0.92, hspace=0.35):
    """A figure with fixed margins (fractions of its size): matplotlib's automatic layouts
    doubled the time of drawing a report's four figures, a second or more at the end of a run."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, hspace=hspace)
    return fig


def _values(updates: Sequence[dict], key: str) -> np.ndarray:
    """ndarray shape (len(updates),), float64: each update's ``key``, NaN where it has none."""
    return np.array([u[key] if isinstance(u.get(key), (int, float)) else np.nan for u in updates], float)


def _mark_kidnap(ax, summary: dict) -> None:
    if isinstance(summary.get("kidnap_update"), int):
        ax.axvline(summary["kidnap_update"] - 0.5, color="tab:red", linestyle=":", label="kidnapped")


def error_figure(updates: Sequence[dict], summary: dict):
    """The estimate's error (position and heading) and the belief's normalized entropy (or, with
    no truth to score against, the mass around the estimate) per update."""
    fig = _figure(7.5, 4.8, right=0.9, bottom=0.1, top=0.94)
    top, bottom = fig.subplots(2, 1, sharex=True)
    index = np.arange(len(updates))
    error_m, error_rad = _values(updates, "estimate_error_m"), _values(updates, "estimate_error_rad")
    if np.isfinite(error_m).any():
        top.plot(index, error_m, ".-", color="tab:blue", label="position [m]")
        heading = top.twinx()
        heading.plot(index, np.degrees(error_rad), ".-", color="tab:orange", alpha=0.7, label="heading [deg]")
        heading.set_ylabel("heading error [deg]", color="tab:orange")
        top.set_ylabel("position error [m]", color="tab:blue")
        top.set_title("error of the estimate", fontsize="medium")
    else:
        top.text(0.5, 0.5, "no true pose to score against", ha="center", va="center", transform=top.transAxes)
        top.set_title("error of the estimate: unknown", fontsize="medium")
    _mark_kidnap(top, summary)
    entropy = _values(updates, "normalized_entropy")
    if np.isfinite(entropy).any():
        bottom.plot(index, entropy, ".-", color="tab:purple")
        bottom.set_ylabel("normalized entropy")
        bottom.set_title("the belief's entropy (1: uniform, 0: one cell)", fontsize="medium")
    else:
        bottom.plot(index, _values(updates, "estimate_mass"), ".-", color="tab:purple")
        bottom.set_ylabel("mass near the estimate")
        bottom.set_title("the belief's concentration around its estimate", fontsize="medium")
    bottom.set_ylim(0.0, 1.05)
    _mark_kidnap(bottom, summary)
    bottom.set_xlabel("update")
    bottom.xaxis.get_major_locator().set_params(integer=True)
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    return fig


def _path_xy(xy: np.ndarray) -> np.ndarray:
    """xy: ndarray shape (N, 2), float64 [m], positions in order. The same with a NaN row
    inserted at each kidnap jump, so a line drawn through them breaks there."""
    if len(xy) < 2:
        return xy
    jumps = np.flatnonzero(np.hypot(*np.diff(xy, axis=0).T) > KIDNAP_JUMP_M) + 1
    return np.insert(xy, jumps, np.nan, axis=0)


def paths_figure(log: RunLog, updates: Sequence[dict], world: Map | None):
    """The map's walls, the true path (where known) and the estimates, from above."""
    fig = _figure(7.5, 6.0, bottom=0.09, top=0.94)
    ax = fig.subplots()
    if world is not None:
        walls = np.asarray(world.walls, float).reshape(-1, 4)
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(walls.reshape(-1, 2, 2), colors="0.35", linewidths=1.0))
        xmin, ymin, xmax, ymax = world.bounds
        ax.set_xlim(xmin - 0.1, xmax + 0.1)
        ax.set_ylim(ymin - 0.1, ymax + 0.1)
    truth = np.array([(s.true_pose.x, s.true_pose.y) for s in log.steps if s.true_pose is not None],
                     float).reshape(-1, 2)
    if len(truth):
        xy = _path_xy(truth)
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:green", linewidth=1.5, label="true path")
        ax.plot(truth[0, 0], truth[0, 1], "o", color="tab:green", label="true start")
    estimates = [u.get("estimate") or u.get("best_pose") for u in updates]
    estimates = [e for e in estimates if isinstance(e, list) and len(e) == 3]
    if estimates:
        xy = np.array([e[:2] for e in estimates], float)
        ax.plot(xy[:, 0], xy[:, 1], ".--", color="tab:blue", linewidth=0.8, markersize=5, label="estimates")
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color="tab:blue", label="last estimate")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"paths in {world.name if world is not None else log.header.map_name}"
                 + ("" if world is not None else " (map not found: no walls)"), fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    return fig


def evidence_figure(updates: Sequence[dict], summary: dict):
    """log Pr(reading | belief before it) per update."""
    fig = _figure(7.5, 3.0, left=0.11, bottom=0.17, top=0.89)
    ax = fig.subplots()
    ax.plot(np.arange(len(updates)), _values(updates, "log_evidence"), ".-", color="tab:brown")
    _mark_kidnap(ax, summary)
    ax.set_xlabel("update")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel("log evidence [nats]")
    ax.set_title("log Pr(reading | belief before it): low where the reading surprised the filter",
                 fontsize="medium")
    ax.grid(True, alpha=0.3)
    return fig


def sonar_figure(log: RunLog):
    """Every sonar's range over the run, one row per sonar (as many as the robot's ring has)."""
    n = log.header.geometry.n_sonars
    height_in = 1.6 + 0.18 * n
    fig = _figure(7.5, height_in, left=0.08, right=1.0, bottom=0.55 / height_in, top=1 - 0.35 / height_in)
    ax = fig.subplots()
    ranges = np.array([s.sonar for s in log.steps], float).reshape(-1, n)
    t = np.array([s.t for s in log.steps], float)
    if len(t):
        t0, t1 = t[0], max(t[-1], t[0] + log.header.step_duration_s)
        image = ax.imshow(ranges.T, aspect="auto", origin="lower", interpolation="nearest", cmap="viridis",
                          vmin=0.0, vmax=log.header.geometry.max_range, extent=(t0, t1, -0.5, n - 0.5))
        fig.colorbar(image, ax=ax, label="range [m]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("sonar")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.set_title(f"sonar readings ({n} sonars; {log.header.geometry.max_range:g} m: no echo)", fontsize="medium")
    return fig


# -- the page ----------------------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 64em; padding: 0 1em; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
.summary { font-size: 1.05em; background: #f3f3f3; padding: 0.6em 0.8em; border-radius: 4px; }
table { border-collapse: collapse; } td, th { padding: 0.2em 0.8em; border-bottom: 1px solid #ddd; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
video, img { max-width: 100%; height: auto; } figure { margin: 1em 0; }
.note { color: #a40; }
""".strip()


def _page(title: str, body: list[str]) -> str:
    return "\n".join(["<!doctype html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
                      '<meta name="viewport" content="width=device-width, initial-scale=1">',
                      f"<title>{escape(title)}</title>", f"<style>\n{_STYLE}\n</style>", "</head>", "<body>",
                      *body, "</body>", "</html>", ""])


def _table(rows: Sequence[tuple[str, str]]) -> str:
    return "<table>\n" + "\n".join(f"<tr><th>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in rows) + "\n</table>"


#: the figures of a report, by name: (caption, alt text)
FIGURES = {
    "error": "error of the estimate and the belief's entropy (or concentration) per update",
    "paths": "the true path and the estimates on the map",
    "evidence": "the log evidence of each update's reading",
    "sonar": "every sonar's readings over time",
}


def write_report(folder: str | Path, log: RunLog, metrics: dict, *, name: str = "report",
                 world: Map | None = None, video: Path | None = None, find_video: bool = True,
                 settings: dict | None = None, title: str | None = None) -> ReportFiles:
    """Write ``NAME.html`` and its figures into ``folder``; what was written.

    log: the run's log; metrics: metrics.json's body ("updates", "summary"); world: the map the
    paths are drawn on (None: paths without walls); video: the video to show (None: with
    ``find_video`` the first of VIDEO_NAMES in ``folder``, if any; else none); settings: a replay's settings over the log's.
    The figures are written before the page, each atomically, so the page never links a file
    that is not there.
    """
    folder = Path(folder)
    updates, summary = metrics["updates"], metrics["summary"]
    from .plots import png_bytes

    drawn = {"error": error_figure(updates, summary), "paths": paths_figure(log, updates, world),
             "evidence": evidence_figure(updates, summary), "sonar": sonar_figure(log)}
    figures = {}
    for key, fig in drawn.items():
        figures[key] = folder / f"{name}-{key}.png"
        write_bytes_atomic(figures[key], png_bytes(fig))
    if video is None and find_video:
        video = next((folder / v for v in VIDEO_NAMES if (folder / v).exists()), None)
    title = title or f"beliefbot run {folder.resolve().name}"
    body = [f"<h1>{escape(title)}</h1>"]
    line = summary_line(summary)
    if summary.get("completed") is False:
        line = "stopped early" + (f" ({summary['stopped_by']})" if summary.get("stopped_by") else "") + \
               (f"; {line}" if line else "")
    body.append(f'<p class="summary">{escape(line or "no summary")}</p>')
    if video is not None:
        codec = video_codec(video)
        body.append(f'<video src="{_link(video, folder)}" controls autoplay muted loop playsinline '
                    f'preload="auto"></video>')
        if codec not in BROWSER_CODECS:
            body.append(f'<p class="note">{escape(video.name)} is {escape(codec or "unreadable")}, which '
                        f"browsers do not play: <code>beliefbot replay LOG --video belief.mp4</code> "
                        f"renders it again as H.264.</p>")
        body.append(f'<p><a href="{_link(video, folder)}">{escape(video.name)}</a></p>')
    else:
        body.append("<p>No video (the run was made without one).</p>")
    body += ["<h2>Settings</h2>", _table(settings_rows(log, settings)), "<h2>Summary</h2>",
             _table([(k, _cell(v)) for k, v in summary.items() if v is not None]), "<h2>Figures</h2>"]
    for key, path in figures.items():
        body.append(f'<figure><img src="{_link(path, folder)}" alt="{escape(FIGURES[key], quote=True)}">'
                    f"<figcaption>{escape(FIGURES[key])}</figcaption></figure>")
    body.append(f'<p>From <a href="{_link(log.path, folder)}">{escape(log.path.name)}</a>'
                + (f" ({len(log.steps)} steps, the last line cut off)" if log.truncated else "") + ".</p>")
    page = folder / f"{name}.html"
    write_text_atomic(page, _page(title, body))
    return ReportFiles(page, figures, video)


def write_sweep_index(folder: str | Path, title: str, description: str, rows: Sequence[dict],
                      fmt, figures: Sequence[Path]) -> Path:
    """A sweep folder's index.html: its table (rows formatted by ``fmt(key, value)``), its
    figures, and each run's report in logs/RUN/report.html where one was written."""
    folder = Path(folder)
    body = [f"<h1>{escape(title)}</h1>"]
    if description:
        body.append(f"<p>{escape(description)}</p>")
    if rows:
        body.append(html_table(rows, fmt))
    if figures:
        body.append("<h2>Figures</h2>")
        body += [f'<figure><img src="{_link(p, folder)}" alt="{escape(p.stem, quote=True)}">'
                 f"<figcaption>{escape(p.stem)}</figcaption></figure>" for p in figures]
    reports = sorted((folder / "logs").glob("*/report.html")) if (folder / "logs").is_dir() else []
    if reports:
        body.append("<h2>Runs</h2>")
        body.append("<ul>\n" + "\n".join(f'<li><a href="{_link(p, folder)}">{escape(p.parent.name)}</a></li>'
                                         for p in reports) + "\n</ul>")
    links = [n for n in ("summary.md", "runs.csv") if (folder / n).exists()]
    if links:
        body.append("<p>" + ", ".join(f'<a href="{_link(folder / n, folder)}">{escape(n)}</a>' for n in links) + "</p>")
    page = folder / "index.html"
    write_text_atomic(page, _page(title, body))
    return page
