"""The benchmarks page (docs/benchmarks.md), generated from stored ``beliefbot bench ... --json``
output as the lab workbook is generated from its commands.

Each stored bench is one JSON file under ``docs/bench/`` (``NAME.json``)::

    {"bench": "filter", "args": ["--map", "building"], "command": "beliefbot bench filter --json",
     "date": "2026-12-21T12:30:00+00:00", "seconds": 41.2,
     "machine": {"cpu": "AMD EPYC", "cores": 2, "load_average": [12.2, 14.3, 16.5]},
     "figures": {...what the bench printed...}}

``capture`` runs a bench in a fresh process and writes that file; ``render`` turns the stored
files into the page through ``ROWS``, which says for each row what it measures and which figures
make its figure and its baseline. The page is a pure function of the stored JSON, so
``check`` can compare the committed page with what ``render`` makes now.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from beliefbot.maps.errors import BeliefbotError
from beliefbot.maps.files import write_text_atomic

#: the command that regenerates the page from the stored JSON
REGENERATE = "beliefbot benchdoc"
FORMAT = "beliefbot-bench"


class BenchDocError(BeliefbotError):
    pass


def machine() -> dict:
    """The CPU model, the cores this process may use and the load average, now."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cores": cores, "load_average": [round(x, 2) for x in os.getloadavg()]}


def capture(key: str, folder: Path) -> Path:
    """Run the bench stored as ``key`` (a key of ``BENCHES``) in a fresh process, write
    ``folder/KEY.json`` atomically and return its path; a bench that fails writes nothing."""
    if key not in BENCHES:
        raise BenchDocError(f"unknown stored bench '{key}'; expected one of: {', '.join(BENCHES)}")
    argv = ["bench", *BENCHES[key], "--json"]
    before = machine()
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "beliefbot.tools.cli", *argv],
                          capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise BenchDocError(f"beliefbot {shlex.join(argv)} failed (exit {done.returncode}): {tail}")
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    after = machine()
    record = {"format": FORMAT, "bench": key, "command": "beliefbot " + shlex.join(argv),
              "date": started.isoformat(timespec="seconds"), "seconds": round(seconds, 1),
              "machine": {"cpu": before["cpu"], "cores": before["cores"],
                          "load_average_before": before["load_average"],
                          "load_average_after": after["load_average"]},
              "figures": figures}
    path = folder / f"{key}.json"
    write_text_atomic(path, json.dumps(record, indent=1) + "\n")
    return path


#: stored bench -> the arguments of ``beliefbot bench`` that make it
BENCHES: dict[str, list[str]] = {
    "maps": ["maps"],
    "estimator": ["estimator"],
    "p2os": ["p2os"],
    "mcl": ["mcl"],
    "sim": ["sim"],
    "filter": ["filter"],
    "ranges": ["ranges"],
    "video": ["video"],
    "live": ["live", "--repeat", "5"],
    "filter-building": ["filter", "--map", "building", "--run-steps", "60"],
    "ranges-building": ["ranges", "--map", "building"],
    "filter-building-5cm": ["filter", "--map", "building", "--grid", "480x1040x72", "--run-steps", "30"],
}

#: the building floor's benches, rerun only when named: minutes each on a loaded 2-core machine,
#: and the 5 cm grid's whole run holds about 1.6 GB
SLOW = ("filter-building", "ranges-building", "filter-building-5cm")
FAST = tuple(k for k in BENCHES if k not in SLOW)

Figures = Mapping[str, object]


@dataclass(frozen=True)
class Row:
    """One row of the page's table: ``figure`` and ``baseline`` format a stored bench's figures."""

    bench: str                              #: the key in BENCHES
    measures: str
    figure: Callable[[Figures], str]
    against: str                            #: what the baseline is, shown when not measured
    baseline: Callable[[Figures], str]


def _x(a: float, b: float) -> str:
    return f"**{a / b:.3g}x**"


ROWS: tuple[Row, ...] = (
    Row("filter", "one predict + correct from the uniform belief, 100 x 100 x 72, tutorial",
        lambda f: f"{f['100x100x72_full_ms']:.3g} ms",
        "plain numpy; the memory probe (an in-place multiply of as many float64)",
        lambda f: f"numpy {f['100x100x72_numpy_ms']:.3g} ms: {_x(f['100x100x72_numpy_ms'], f['100x100x72_full_ms'])}; "
                  f"probe {f['100x100x72_probe_ms']:.3g} ms: {f['100x100x72_full_ratio']:.3g}x the probe"),
    Row("filter", "the same, 20 x 20 x 20",
        lambda f: f"{f['20x20x20_full_ms']:.3g} ms",
        "plain numpy",
        lambda f: f"{f['20x20x20_numpy_ms']:.3g} ms: {_x(f['20x20x20_numpy_ms'], f['20x20x20_full_ms'])}"),
    Row("filter", "the default sonar model's refit: both starts' mixtures of 8 sonars x 8 bands re-estimated "
        "and their components rebuilt, and the table of the one in use (`adaptive`, every 5 confident updates)",
        lambda f: f"{f['20x20x20_refit_ms']:.3g} ms",
        "a full predict + correct of 20 x 20 x 20, the same process",
        lambda f: f"{f['20x20x20_refit_ratio']:.3g}x that update"),
    Row("filter", "the same refit, against the default's base start alone (what the second start costs)",
        lambda f: f"{f['20x20x20_refit_ms']:.3g} ms",
        "the calibrated start's refit, alternating with it in the same process",
        lambda f: f"{f['20x20x20_refit_one_start_ms']:.3g} ms: {f['20x20x20_refit_starts_ratio']:.3g}x"),
    Row("ranges", "the expected-range table, 100 x 100 x 72 = 5.76 M rays, tutorial",
        lambda f: f"{f['fast_s_median']:.3g} s (numba compile once: {f['numba_compile_s']:.3g} s, then cached)",
        "PyBullet `rayTestBatch` on the simulator's own scene; the numpy reference",
        lambda f: f"PyBullet {f['pybullet_s']:.3g} s: **{f['speedup_vs_pybullet']:.3g}x**; numpy "
                  f"{f['numpy_reference_s']:.3g} s: {f['speedup_vs_numpy']:.3g}x ("
                  + ("identical values" if f['reference_max_abs_diff_m'] == 0 else
                     f"largest difference {f['reference_max_abs_diff_m']:.2g} m")
                  + f"); {100 * f['agree_2cm_fraction_free']:.3f}% of "
                  "free-cell rays within 2 cm of PyBullet"),
    Row("sim", "a wandering SimRobot in fixed-time steps, tutorial: realistic ring / gentle ring / "
               "realistic in paint (`surface=smooth`)",
        lambda f: f"**{f['simrobot_realtime_x']:.0f}x** / {f['simrobot_gentle_realtime_x']:.0f}x / "
                  f"{f['simrobot_smooth_realtime_x']:.0f}x real time",
        "the parts of a step: one sonar ring, a physics step",
        lambda f: f"one ring {f['sonar_ring_us'] / 1e3:.2g} ms realistic, {f['sonar_ring_gentle_us'] / 1e3:.2g} ms "
                  f"gentle; physics step {f['bare_physics_step_us']:.3g} us bare, {f['moving_physics_step_us']:.3g} "
                  f"us moving; emulator-style driving (a sonar every 40 ms) {f['pioneersim_realtime_x']:.0f}x real time"),
    Row("mcl", "casting 8 rays from 5,000 particles and weighing them, tutorial",
        lambda f: f"{f['tutorial_8rays_5000_fast_weigh_ms']:.3g} ms: {f['tutorial_8rays_5000_fast_weighs_per_s']:.0f} "
                  f"per second (a predict + correct with resampling {f['tutorial_8rays_5000_fast_update_ms']:.3g} ms)",
        "plain numpy (`ranges_at_poses` and indexing)",
        lambda f: f"{f['tutorial_8rays_5000_numpy_weigh_ms']:.3g} ms: "
                  f"**{f['tutorial_8rays_5000_weigh_speedup']:.3g}x**; "
                  f"{100 * f['tutorial_8rays_5000_same_bins']:.0f}% of rays in the same bins"),
    Row("mcl", "the same with 16 rays",
        lambda f: f"{f['tutorial_16rays_5000_fast_weigh_ms']:.3g} ms (update {f['tutorial_16rays_5000_fast_update_ms']:.3g} ms)",
        "plain numpy",
        lambda f: f"{f['tutorial_16rays_5000_numpy_weigh_ms']:.3g} ms: {f['tutorial_16rays_5000_weigh_speedup']:.3g}x"),
    Row("mcl", "8 rays, shannon (12 walls)",
        lambda f: f"{f['shannon_8rays_5000_fast_weigh_ms']:.3g} ms",
        "plain numpy",
        lambda f: f"{f['shannon_8rays_5000_numpy_weigh_ms']:.3g} ms: {f['shannon_8rays_5000_weigh_speedup']:.3g}x"),
    Row("video", "encoding the frames of a tutorial run as H.264 / VP9",
        lambda f: f"{f['h264_encode_ms_per_frame']:.3g} / {f['vp9_encode_ms_per_frame']:.3g} ms a frame "
                  f"({f['frames']} frames of {f['frame_size']}; rendering one: {f['render_ms_per_frame']:.3g} ms)",
        "OpenCV's MPEG-4 Part 2 writer (`mp4v`) on the same frames",
        lambda f: f"{f['mp4v_encode_ms_per_frame']:.3g} ms a frame; CPU per frame {f['h264_cpu_vs_mp4v']:.3g}x / "
                  f"{f['vp9_cpu_vs_mp4v']:.3g}x mp4v's, file size {f['h264_bytes_vs_mp4v']:.3g}x / "
                  f"{f['vp9_bytes_vs_mp4v']:.3g}x"),
    Row("live", "a tutorial run with video, served to a client polling as the page does",
        lambda f: f"brain thread's CPU time **{f['served_over_video_brain_cpu']:.3g}x**, wall time "
                  f"{f['served_over_video']:.3g}x ({f['frames_served']} of {f['updates']} frames fetched)",
        "the same run with video only, not served",
        lambda f: f"{f['video_brain_cpu_s']:.3g} s brain CPU, {f['video_run_s']:.3g} s wall"),
    Row("p2os", "the packet reader on a stream of 4,000 SIPs",
        lambda f: f"{f['reader_mb_per_s']:.3g} MB/s, {f['decode_us_per_sip']:.3g} us to decode a SIP",
        "a byte-at-a-time reader on the same stream",
        lambda f: f"{f['bytewise_mb_per_s']:.3g} MB/s: {f['reader_vs_bytewise_x']:.3g}x; "
                  f"{f['line_headroom_x']:.0f}x what a 115200-baud line carries"),
    Row("estimator", "one action + observation update, 400 states",
        lambda f: f"{f['update_us']:.3g} us",
        "the same update as Python loops",
        lambda f: f"{f['loop_update_us'] / 1e3:.3g} ms: **{f['speedup_vs_loop']:.0f}x**"),
    Row("maps", "loading a 40 x 40 m ARIA map with 50,000 points",
        lambda f: f"{f['aria_load_s_median']:.2g} s ({f['walls']:,} walls, {f['boxes']:,} boxes)",
        "none: an absolute time",
        lambda f: ""),
    Row("filter-building", "the synthetic 24 x 52 m floor (66,000 walls) on its default grid, each "
                           "configuration in a fresh process: a full predict + correct from the uniform belief (target: 3x the probe)",
        lambda f: f"{f['s8_full_ms']:.3g} ms (grid {f['grid']})",
        "the memory probe (an in-place multiply of as many float64)",
        lambda f: f"probe {f['s8_probe_ms']:.3g} ms: **{f['s8_full_ratio']:.3g}x** the probe"),
    Row("filter-building", "the same, tracking (selective updates; target: 0.2x the probe)",
        lambda f: f"{f['s8_tracking_ms']:.3g} ms ({100 * f['s8_selective_share']:.0f}% of the updates selective)",
        "the memory probe",
        lambda f: f"**{f['s8_tracking_ratio']:.3g}x** the probe; {f['s8_tracking_mean_ratio']:.3g}x on average "
                  "with the full updates"),
    Row("filter-building", "the same, the 16-sonar p3dx ring (target: 1.6x the 8-sonar update)",
        lambda f: f"full update {f['s16_full_ms']:.3g} ms",
        "the 8-sonar update, each against its own probe",
        lambda f: f"**{f['sixteen_over_eight']:.3g}x** the 8-sonar update"),
    Row("filter-building", "peak resident memory (targets: the filter 600 MB, a whole run 900 MB)",
        lambda f: f"filter {f['s8_peak_rss_mb']:.0f} MB (16 sonars {f['s16_peak_rss_mb']:.0f} MB); a whole "
                  f"`beliefbot run` of {f['run_steps']} steps {f['run_peak_rss_mb']:.0f} MB",
        "none: an absolute size",
        lambda f: ""),
    Row("ranges-building", "the expected-range table of that floor by the strip sweep (targets: 3 s, 50x PyBullet)",
        lambda f: f"**{f['fast_s_median']:.3g} s** ({f['fast_mrays_per_s']:.3g} M rays/s); the filter's bins: "
                  f"{f['bins_s_median']:.3g} s ({f['bins_over_fast']:.3g}x the table)",
        "PyBullet over sampled rays, scaled to the table",
        lambda f: f"{f['pybullet_s_scaled']:.3g} s: **{f['speedup_vs_pybullet']:.3g}x**; "
                  f"{100 * f['agree_2cm_fraction_free']:.3g}% of the sampled free-cell rays within 2 cm"),
    Row("filter-building-5cm", "the same floor at 5 cm, 480 x 1040 x 72 = 35.9 M cells: peak resident memory "
                               "(target: a whole run in 2 GB) and the full and tracking updates",
        lambda f: f"filter {f['s8_peak_rss_mb']:,.0f} MB (16 sonars {f['s16_peak_rss_mb']:,.0f} MB), a whole run "
                  f"{f['run_peak_rss_mb']:,.0f} MB; full update {f['s8_full_ms']:.3g} ms, tracking {f['s8_tracking_ms']:.3g} ms",
        "the memory probe",
        lambda f: f"full {f['s8_full_ratio']:.3g}x the probe, tracking {f['s8_tracking_ratio']:.3g}x"),
)

NOT_MEASURED = "not measured on this machine yet"
HEADER = ("| command | measures | figure | baseline in the same run |", "| --- | --- | --- | --- |")


def load(folder: Path) -> dict[str, dict]:
    """The stored benches under ``folder``, by key; a file that is not one is an error naming it."""
    stored: dict[str, dict] = {}
    for path in sorted(folder.glob("*.json")):
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise BenchDocError(f"{path}: not a stored bench ({e})") from None
        if not isinstance(record, dict) or record.get("format") != FORMAT:
            raise BenchDocError(f"{path}: not a stored bench (expected \"format\": \"{FORMAT}\")")
        key = record.get("bench")
        if key not in BENCHES or path.stem != key:
            raise BenchDocError(f"{path}: bench '{key}' is not one of {', '.join(BENCHES)} named as its file")
        for field in ("command", "date", "machine", "figures"):
            if field not in record:
                raise BenchDocError(f"{path}: no \"{field}\"")
        stored[key] = record
    return stored


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render(stored: Mapping[str, dict]) -> str:
    """The benchmarks page (Markdown) from the stored benches, by key: a pure function of them."""
    lines = [
        "# Benchmarks",
        "",
        f"<!-- generated by `{REGENERATE}` from docs/bench/*.json: do not edit by hand -->",
        "",
        "Speed is measured by `beliefbot bench NAME --json` (one JSON object of named figures), each "
        "figure against a baseline run in the same command, because a shared machine is noisy: a "
        "ratio to a baseline measured beside it says more than an absolute time. Each bench's output "
        "is stored with the machine and the date in `docs/bench/NAME.json`; this page is made from "
        f"those files by `{REGENERATE}` (`{REGENERATE} --run NAME,...` reruns benches first, "
        f"`--run fast` the quick ones; `{REGENERATE} --check` says whether the page is stale).",
        "",
        "## The machine",
        "",
    ]
    lines += ["| bench | date (UTC) | CPU | cores | 1-minute load average, start / end | seconds |",
              "| --- | --- | --- | --- | --- | --- |"]
    loaded = []
    for key in BENCHES:
        if key not in stored:
            continue
        r = stored[key]
        m = r["machine"]
        start, end = m["load_average_before"][0], m["load_average_after"][0]
        if start > m["cores"] or end > m["cores"]:
            loaded.append(f"`{key}`")
        lines.append(f"| `{key}` | {r['date'].replace('T', ' ').removesuffix('+00:00')} | {m['cpu']} | {m['cores']} "
                     f"| {start:.1f} / {end:.1f} | {r['seconds']:.0f} |")
    missing = [f"`{k}`" for k in BENCHES if k not in stored]
    lines.append("")
    if loaded:
        lines.append(f"**The machine was loaded** for {', '.join(loaded)}: a load average above its cores "
                     "means other work shared them, so absolute times are slower than on a quiet machine "
                     "and ratios to a baseline measured beside them say more.")
    if missing:
        lines.append(("" if not loaded else "\n") + f"{', '.join(missing)}: {NOT_MEASURED}.")
    lines += ["", "## The figures", "", *HEADER]
    for row in ROWS:
        command = "`beliefbot bench " + " ".join(BENCHES[row.bench]) + "`"
        record = stored.get(row.bench)
        if record is None:
            figure, baseline = NOT_MEASURED, row.against
        else:
            try:
                figure, measured = row.figure(record["figures"]), row.baseline(record["figures"])
            except KeyError as e:
                raise BenchDocError(f"docs/bench/{row.bench}.json: no figure {e} "
                                    f"(rerun: {REGENERATE} --run {row.bench})") from None
            baseline = f"{row.against}, {measured}" if measured else row.against
        lines.append(f"| {command} | {_cell(row.measures)} | {_cell(figure)} | {_cell(baseline)} |")
    return "\n".join(lines) + "\n"


def regenerate(page: Path, folder: Path) -> str:
    """Write ``page`` from the benches stored under ``folder``, atomically; return its text."""
    text = render(load(folder))
    write_text_atomic(page, text)
    return text


def stale(page: Path, folder: Path) -> bool:
    """Whether ``page`` differs from what ``render`` makes of the benches stored under ``folder``."""
    try:
        return page.read_text() != render(load(folder))
    except FileNotFoundError:
        return True
