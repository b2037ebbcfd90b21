"""``beliefbot calibrate LOG...``: estimate the sonar noise; write a model file and a histogram."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from beliefbot.behaviors.calibrate import ROUNDS, calibrate_from_estimates, holdout, reading_pairs
from beliefbot.localization.calibration import (fit_beam, fit_gaussian, fit_range_beam, residual_histogram,
                                                residual_stats)
from beliefbot.localization.sensor import NAMED_MODELS, BeamSensor, save_sensor_model, sensor_model_from_spec
from beliefbot.maps.files import write_png

from .args import parse_grid, positive_int, probability


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="estimate the sonar noise from recorded runs; write a sensor model")
    p.add_argument("logs", nargs="+", metavar="LOG", help="run logs (log.jsonl)")
    p.add_argument("--model", choices=("range_beam", "beam", "gauss"), default="range_beam",
                   help="which model file to write: range_beam (default: the beam mixture per sonar and per "
                        "band of nominal range), beam (one mixture for all), gauss (per-sonar Gaussians)")
    p.add_argument("--grid", type=parse_grid, metavar="G",
                   help="pair readings with the nominal ranges of this grid's cells (K or NXxNYxNT), as the "
                        "filter on that grid sees them (default: the exact pose's)")
    p.add_argument("--no-truth", action="store_true",
                   help="ignore true poses in the logs: calibrate from the filter's confident estimates, as "
                        "on a real robot, refitting and replaying --rounds times")
    p.add_argument("--rounds", type=positive_int, default=ROUNDS, metavar="N",
                   help=f"--no-truth: replay-and-fit rounds (default {ROUNDS})")
    p.add_argument("--sensor-model", default="beam", metavar="|".join(NAMED_MODELS) + "|FILE",
                   help="--no-truth: the model of the first replay (default beam)")
    p.add_argument("--holdout", action="store_true",
                   help="--no-truth: fit on the first half of each log, and say how well the fitted model, beam "
                        "and the default explain the second halves (mean log evidence per update)")
    p.add_argument("--robust", action="store_true", help="gauss: median and MAD instead of mean and sd")
    p.add_argument("--out", metavar="FILE.json", help="model file (default: sensor-MODEL.json beside the first log)")
    p.add_argument("--histogram", metavar="FILE.png", help="residual histogram (default: residuals.png beside it)")
    p.add_argument("--world", metavar="NAME|PATH", help="the map (default: the one each log names)")
    p.add_argument("--min-confidence", type=probability, default=0.5, metavar="P",
                   help="runs without true poses: use updates with at least this much mass near the best pose")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.holdout:
        return _holdout(args)
    if args.no_truth:
        start = sensor_model_from_spec(args.sensor_model)
        pairs, _ = calibrate_from_estimates(args.logs, start, grid=args.grid, rounds=args.rounds, world=args.world,
                                            min_confidence=args.min_confidence)
    else:
        pairs = reading_pairs(args.logs, world=args.world, min_confidence=args.min_confidence, grid=args.grid)
    source = (f"{pairs.from_truth} readings at true poses" if pairs.from_truth else "") + (
        (", " if pairs.from_truth and pairs.from_estimates else "")
        + (f"{pairs.from_estimates} at confident estimates" if pairs.from_estimates else ""))
    print(f"calibrating from {source} ({len(args.logs)} log{'s' * (len(args.logs) > 1)})")
    print("sonar   echoes   bias cm   sd cm   robust bias   robust sd   no echo")
    for s in residual_stats(pairs.expected, pairs.observed, pairs.max_range):
        print(f"{s.sonar:5d} {s.n:8d} {100 * s.bias_m:9.2f} {100 * s.sigma_m:7.2f} {100 * s.robust_bias_m:13.2f}"
              f" {100 * s.robust_sigma_m:11.2f} {s.no_echo:9.1%}")
    beam = fit_beam(pairs.expected, pairs.observed, pairs.max_range)
    m = beam.model
    print(f"beam mixture (EM, {beam.iterations} iterations): z_hit {m.z_hit:.3f}  z_short {m.z_short:.3f}  "
          f"z_max {m.z_max:.3f}  z_rand {m.z_rand:.3f}  sigma_hit {100 * m.sigma_hit_m:.2f} cm  "
          f"lambda_short {m.lambda_short_per_m:.2f} /m  bias {100 * m.bias_m:+.2f} cm")
    folder = Path(args.logs[0]).parent
    out = Path(args.out) if args.out else folder / f"sensor-{args.model}.json"
    if args.model == "gauss":
        model = fit_gaussian(pairs.expected, pairs.observed, pairs.max_range, robust=args.robust)
        print("gauss model: " + json.dumps(model.to_dict()))
    elif args.model == "range_beam":
        fit = fit_range_beam(pairs.expected, pairs.observed, pairs.max_range, bearings_rad=pairs.bearings_rad)
        model = fit.model
        edges = list(model.band_edges_m) + [None]
        print("range_beam: per band of nominal range, over sonars (min..max); * = some sonars took the band's "
              "pooled fit")
        print("band m      readings  z_hit       z_max       z_short     sigma_hit cm   bias cm")
        for j, lo in enumerate(edges):
            hi = edges[j + 1] if j + 1 < len(edges) and edges[j + 1] is not None else pairs.max_range
            name = "no wall" if lo is None else f"{lo:.1f}-{hi:.1f}"
            bands = [bands[j] for bands in model.sonars]

            def span(key, scale=1.0):
                values = [scale * getattr(b, key) for b in bands]
                return f"{min(values):.3g}..{max(values):.3g}"
            print(f"{name:10s} {int(fit.counts[:, j].sum()):9d}  {span('z_hit'):11s} {span('z_max'):11s} "
                  f"{span('z_short'):11s} {span('sigma_hit_m', 100):14s} {span('bias_m', 100)}"
                  + (" *" if fit.pooled[:, j].any() else ""))
    else:
        model = beam.model
    save_sensor_model(out, model)
    histogram = Path(args.histogram) if args.histogram else folder / "residuals.png"
    write_png(histogram, residual_histogram(pairs.expected, pairs.observed, pairs.max_range))
    print(f"wrote {out} (use it with --sensor-model {out}) and {histogram}")
    return 0


def _holdout(args: argparse.Namespace) -> int:
    if not args.no_truth:
        print("beliefbot: --holdout goes with --no-truth (a calibration from the filter's estimates)",
              file=sys.stderr)
        return 2
    start = sensor_model_from_spec(args.sensor_model)
    with tempfile.TemporaryDirectory(prefix="beliefbot-holdout-") as folder:
        result = holdout(args.logs, start, {"beam": BeamSensor(), "default": None}, folder, grid=args.grid,
                         rounds=args.rounds, world=args.world, min_confidence=args.min_confidence)
    e = result.evidence
    print(f"fitted on the first halves ({result.readings} readings at confident estimates, {args.rounds} rounds "
          f"from {args.sensor_model}); mean log evidence per update on the second halves: fitted {e['fitted']:.2f}, "
          f"beam {e['beam']:.2f}, default {e['default']:.2f}")
    out = Path(args.out) if args.out else Path(args.logs[0]).parent / "sensor-range_beam-first-half.json"
    save_sensor_model(out, result.model)
    print(f"wrote {out} (the first halves' model)")
    return 0
