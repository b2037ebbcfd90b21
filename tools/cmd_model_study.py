"""``beliefbot experiment models|targets|calibration``: the sensor models compared on recorded logs, the
targets, and the calibration of the model shipped as ``calibrated``.

Both record the simulated logs they need once (under --logs, kept for the next time) and
compute everything else from the logs, so the tables are the same on any machine that has
the same logs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from tqdm import tqdm

from beliefbot.behaviors.model_study import (CALIBRATION_SEEDS, DEFAULT, DEFAULT_RING, RINGS, calibrate_shipped,
                                             default_checks, default_models, imported, models_table, record_logs, replay_models,
                                             study_scenarios, targets_table, twin_pose_report)
from beliefbot.behaviors.runs import DEFAULT_SENSOR_NAME, FILTERS
from beliefbot.localization.sensor import CALIBRATED_FILE, save_sensor_model

from .tables import print_table

NAMES = ("models", "targets", "calibration")
WORLDS = ("tutorial", "shannon", "office")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of these two experiments (the others ignore them)."""
    p.add_argument("--ring", metavar="NAME|QUERY",
                   help=f"models, targets, filters, selective: the simulated sonar ring, {' or '.join(RINGS)} or a sim: "
                        f"query string (default {DEFAULT_RING})")
    p.add_argument("--logs", metavar="DIR", help="models, targets, filters, selective: where the simulated logs are kept "
                   "(default runs/logs-RING; filters and selective: runs/filters)")
    p.add_argument("--worlds", metavar="W,W",
                   help=f"models, targets: worlds, comma-separated, of {', '.join(WORLDS)} (default all; models "
                        "with --imported: none for the imported logs alone); "
                        "filters, selective: worlds by name or map file (default tutorial, shannon, office)")
    p.add_argument("--imported", metavar="LOG,LOG",
                   help="models: logs recorded elsewhere (`beliefbot import`'s), scored beside the simulated "
                        "worlds on their map's default grid")
    p.add_argument("--filters", metavar="F,F", default="grid",
                   help=f"models: the filters to replay, of {', '.join(FILTERS)} (default grid)")
    p.add_argument("--model-out", metavar="FILE.json", default=CALIBRATED_FILE,
                   help=f"calibration: where to write the model (default {CALIBRATED_FILE}; copy it into "
                        "localization/ to ship it as --sensor-model calibrated)")


def _fmt(key: str, value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, float):
        return f"{value:.3g}" if math.isfinite(value) else str(value)
    return str(value)


def run(args: argparse.Namespace) -> int:
    args.ring = args.ring or DEFAULT_RING
    args.worlds = args.worlds or ",".join(WORLDS)
    # models --imported LOG --worlds none: the imported logs alone
    only_imported = args.name == "models" and args.worlds == "none" and bool(getattr(args, "imported", None))
    worlds = [] if only_imported else [w.strip() for w in args.worlds.split(",") if w.strip()]
    bad = [w for w in worlds if w not in WORLDS]
    if bad or not (worlds or only_imported):
        print(f"beliefbot: --worlds {args.worlds}: expected some of {', '.join(WORLDS)}", file=sys.stderr)
        return 2
    kinds = [k.strip() for k in (args.filters or "grid").split(",") if k.strip()]
    if not kinds or any(k not in FILTERS for k in kinds):
        print(f"beliefbot: --filters {args.filters}: expected some of {', '.join(FILTERS)}", file=sys.stderr)
        return 2
    extra = [Path(x.strip()) for x in (args.imported or "").split(",") if x.strip()]
    missing = [str(x) for x in extra if not x.is_file()]
    if missing:
        print(f"beliefbot: --imported {missing[0]}: no such log file", file=sys.stderr)
        return 2
    folder = Path(args.logs) if args.logs else Path("runs") / f"logs-{args.ring if args.ring in RINGS else 'custom'}"
    if args.name == "calibration":
        model = calibrate_shipped(folder, study_scenarios(worlds), ring=args.ring)
        save_sensor_model(args.model_out, model)
        print(f"wrote {args.model_out}: range_beam calibrated on seeds {CALIBRATION_SEEDS.start}.."
              f"{CALIBRATION_SEEDS.stop - 1} of {', '.join(worlds)} on the {args.ring} ring (logs in {folder})")
        return 0
    n_seeds = args.seeds or (20 if args.name == "targets" else 10)
    steps = None if args.steps == 500 else args.steps
    scenario_of = study_scenarios(worlds, steps=steps)
    seeds = range(n_seeds)
    logs = []
    with tqdm(total=len(worlds) * n_seeds, desc="recording logs", unit="run", disable=None, leave=False) as bar:
        for world in worlds:
            logs += record_logs(folder, scenario_of[world], seeds, ring=args.ring, progress=lambda _: bar.update(1))
    if args.name == "models" and extra:
        scenario_of = {**scenario_of, **imported(extra)}
        logs += extra
    models = default_models() if args.name == "models" else {DEFAULT_SENSOR_NAME: DEFAULT}
    grids = {w: sc.grid for w, sc in scenario_of.items()}
    kinds = kinds if args.name == "models" else ["grid"]
    # an import (no seed) through the particle filter: one replay per seed, as a world's logs are
    draws = len(models) * (len(logs) * len(kinds) + len(extra) * (n_seeds - 1) * ("mcl" in kinds))
    with tqdm(total=draws, desc=f"experiment {args.name}", unit="replay", disable=None, leave=False) as bar:
        outcomes = replay_models(logs, models, grids, filters=kinds, particle_seeds=n_seeds, workers=args.workers,
                                 progress=lambda _: bar.update(1))
    rows = models_table(outcomes, scenario_of)
    targets = targets_table(rows, scenario_of) if args.name == "targets" else None
    # the default against beam everywhere, against calibrated on the simulated worlds it was fitted for
    checks = default_checks(rows, {"beam": list(scenario_of), "calibrated": worlds}) if args.name == "models" else None
    if args.json:
        json.dump({"ring": args.ring, "logs": str(folder), "table": rows, "targets": targets,
                   "default_checks": checks}, sys.stdout)
        print()
        return 0
    print(f"sonar ring: {args.ring} ({RINGS.get(args.ring, args.ring) or 'the simulator default'}); "
          f"logs in {folder}; {n_seeds} seeds per world")
    print_table(rows, _fmt)
    if checks:
        print()
        print_table(checks, _fmt)
        print(f"\nthe default within a point of tracked share and 10% of median error of its rival in "
              f"{sum(c['met'] for c in checks)} of {len(checks)} comparisons, no worse at all in "
              f"{sum(c['strict'] for c in checks)}")
    if targets is not None:
        print()
        print_table(targets, _fmt)
        met = sum(t["met"] for t in targets)
        print(f"\n{met} of {len(targets)} targets met by the default model ({DEFAULT_SENSOR_NAME})")
        twin = twin_pose_report(folder, seeds, ring=args.ring)
        print(f"empty room ({len(seeds)} runs): {twin}")
    return 0
