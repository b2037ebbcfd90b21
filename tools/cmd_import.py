"""``beliefbot import carmen LOG[.gz] --out DIR``: a recording made elsewhere into a beliefbot log
and the map built from its own scans, so that ``beliefbot replay DIR/log.jsonl`` runs on it."""

from __future__ import annotations

import argparse
import math
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beliefbot.maps import LAB_TYPE, load_map, robot_type
from beliefbot.maps.files import OutputError
from beliefbot.maps.occupancy import build_occupancy, write_map_server
from beliefbot.robot.carmen import read_carmen
from beliefbot.robot.errors import ForeignLogError
from beliefbot.robot.imports import check_ring_visible, pseudo_sonar
from beliefbot.robot.log import LogHeader, LogWriter, StepRecord

from .args import checked, positive_float

#: map cell size [m]
MAP_RESOLUTION_M = 0.05
#: beams clear cells up to this range [m]; farther returns (through doors and windows, 1 degree
#: beams 35 cm apart at 20 m) mark nothing and clear only this far
MAP_MAX_RANGE_M = 20.0


def add_parser(sub) -> None:
    parser = sub.add_parser("import", help="convert a recording made elsewhere into a beliefbot log and map")
    formats = parser.add_subparsers(dest="import_format", metavar="FORMAT", required=True)
    p = formats.add_parser("carmen", help="a CARMEN log (FLASER/ROBOTLASER1 scans with corrected poses, ODOM)")
    p.add_argument("log", metavar="LOG", help="the CARMEN log (.log, or gzipped .log.gz)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="new (or empty) folder for log.jsonl and the map (NAME.yaml + NAME.pgm)")
    p.add_argument("--ring", default=LAB_TYPE, metavar="TYPE",
                   help=f"the robot type whose sonars the laser stands in for (default {LAB_TYPE})")
    p.add_argument("--beam-width", type=checked(float, lambda v: 0 < v < 180, "a cone width in degrees, 0-180"),
                   metavar="DEG", help="each sonar reads the nearest return within a cone this wide "
                                       "(default: the return on the sonar's axis)")
    p.add_argument("--map-resolution", type=positive_float, default=MAP_RESOLUTION_M, metavar="M",
                   help=f"map cell size in metres (default {MAP_RESOLUTION_M})")
    p.set_defaults(func=_carmen)


@dataclass(frozen=True)
class Imported:
    """What an import wrote: the log, the map file, and counts for the summary line."""

    log_path: Path
    map_path: Path
    n_steps: int
    n_odom_lines: int
    n_reanchors: int
    map_size_m: tuple[float, float]


def import_carmen(source: str | Path, out: str | Path, *, ring: str = LAB_TYPE, beam_width_deg: float | None = None,
                  map_resolution_m: float = MAP_RESOLUTION_M) -> Imported:
    """Convert a CARMEN log into ``out``/log.jsonl and ``out``/NAME.yaml + NAME.pgm (NAME: the
    log's file name without .log/.gz), all or nothing: written in a folder beside ``out`` and
    moved into place at the end."""
    source, out = Path(source), Path(out)
    kind = robot_type(ring)
    geometry = kind.geometry
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OutputError(f"{out}: already exists and is not an empty folder; expected a new folder for the import")
    carmen = read_carmen(source)
    check_ring_visible(carmen.scans[0].scan, geometry, kind.name)
    width_rad = 0.0 if beam_width_deg is None else math.radians(beam_width_deg)
    name = source.name.removesuffix(".gz").removesuffix(".log") or "carmen"

    # the map: every scan from its corrected laser pose
    laser_poses = np.array([s.laser_pose.to_list() for s in carmen.scans])
    n_beams = {len(s.scan.ranges) for s in carmen.scans}
    if len(n_beams) != 1:
        raise ForeignLogError(f"{source}: scans of {sorted(n_beams)} beams; expected one beam count")
    bearings = np.array([s.scan.bearings for s in carmen.scans])
    ranges = np.array([s.scan.ranges for s in carmen.scans])
    grid = build_occupancy(laser_poses[:, :2], laser_poses[:, 2:3] + bearings, ranges,
                           resolution_m=map_resolution_m, max_range_m=MAP_MAX_RANGE_M)

    steps = list(carmen.steps())
    times = np.array([s.t for s in steps])
    gaps = np.diff(times)
    step_duration_s = float(np.median(gaps[gaps > 0])) if np.any(gaps > 0) else 1.0

    out.parent.mkdir(parents=True, exist_ok=True)
    work = _new_folder_beside(out)
    try:
        map_file = work / f"{name}.yaml"
        write_map_server(map_file, grid, name=map_file.name)
        world = load_map(map_file)
        header = LogHeader(robot=f"carmen:{source.name}", map_name=map_file.name, map_hash=world.content_hash,
                           geometry=geometry, step_duration_s=step_duration_s, seed=None,
                           extra={"update_every": 1,
                                  "import": {"format": "carmen", "source": source.name, "ring": kind.name,
                                             "beam_width_deg": beam_width_deg}})
        with LogWriter(work / "log.jsonl", header) as writer:
            for step in steps:
                writer.write_step(StepRecord(t=step.t, command=step.command, odometry=step.odometry,
                                             sonar=pseudo_sonar(step.scan, geometry, width_rad), stalled=False,
                                             true_pose=step.true_pose))
        if out.exists():
            out.rmdir()
        work.rename(out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return Imported(log_path=out / "log.jsonl", map_path=out / map_file.name, n_steps=len(steps),
                    n_odom_lines=carmen.n_odom_lines, n_reanchors=carmen.n_reanchors,
                    map_size_m=(world.width, world.height))


def _new_folder_beside(out: Path) -> Path:
    """A new, uniquely named folder beside ``out`` (mode 0777 less the umask, as mkdir gives)."""
    for _ in range(100):
        work = out.parent / f".{out.name}.{secrets.token_hex(6)}.part"
        try:
            work.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"{out}: cannot write ({exc.strerror})") from None
        return work
    raise OutputError(f"{out}: cannot write (no free temporary name beside it)")


def _carmen(args: argparse.Namespace) -> int:
    done = import_carmen(args.log, args.out, ring=args.ring, beam_width_deg=args.beam_width,
                         map_resolution_m=args.map_resolution)
    w, h = done.map_size_m
    print(f"imported {done.n_steps} scans as steps ({done.n_odom_lines} ODOM lines, {done.n_reanchors} "
          f"re-anchorings undone) into {done.log_path}")
    print(f"wrote the map {done.map_path} ({w:.1f} x {h:.1f} m); replay with: beliefbot replay {done.log_path}")
    return 0
