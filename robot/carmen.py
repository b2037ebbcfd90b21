"""CARMEN logs (the Radish data sets' format) read as a sequence of steps, one per laser scan.

A CARMEN log is one message a line, whitespace-separated; ``#`` lines are comments. Read here:

- ``ODOM x y theta tv rv accel timestamp [host logger_timestamp]``: raw odometry (m, rad).
- ``FLASER n r1 ... rn x y theta odom_x odom_y odom_theta timestamp [host logger_timestamp]``:
  a front laser scan of ``n`` beams over 180 degrees from -90 degrees (right to left, one
  ``pi / (n - n % 2)`` apart: 180 or 181 beams are 1 degree apart), ranges in metres, with the
  laser's corrected pose. The laser sits ``robot_frontlaser_offset`` metres ahead of the robot's
  centre (a ``PARAM`` line; 0 if absent), so the robot's pose is the laser's moved back by it.
- ``ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1 ... rn
  n_remissions e1 ... laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv
  forward_safety side_safety turn_axis timestamp [host logger_timestamp]``: a scan with both the
  laser's and the robot's pose; ranges at or beyond ``max_range`` are no return.

Other messages (``NEFF``, ``RLASER``, ``TRUEPOS``, ...) are skipped.

Odometry. Lines are not in time order, so samples are sorted by timestamp and interpolated at
each scan's (headings along the shorter arc). Corrected logs (such as the Intel lab's) also
restart the ODOM stream from the corrected pose after each scan: the line right after a scan
repeats the scan's corrected pose, with a timestamp that is not a time (0, or a denormal), and
the ODOM lines after it continue from there. Such a line is dropped, and the segment of ODOM
after it is joined to the end of the segment before by a rigid transform, so that
``odometry`` is the raw odometry's own continuous path, drift and all, and not the
correction leaking into the motion the filter is given.
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beliefbot.maps import Pose, wrap_angles

from .errors import ForeignLogError
from .imports import ImportedStep, LaserScan

#: an ODOM line that matches the scan before it this closely (m, rad) re-anchors the odometry;
#: CARMEN writes poses to 6 significant digits, 1e-4 m at 10-99 m
_REANCHOR_TOLERANCE = 1e-3

_ODOM_FORM = "ODOM x y theta tv rv accel timestamp"
_FLASER_FORM = "FLASER n r1 ... rn x y theta odom_x odom_y odom_theta timestamp"
_ROBOTLASER_FORM = ("ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode n r1 ... rn "
                    "n_remissions ... laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv "
                    "forward_safety side_safety turn_axis timestamp")


@dataclass(frozen=True)
class CarmenScan:
    """A laser line: where it was in the file, its time [s], the scan and the corrected poses."""

    line: int
    t: float
    scan: LaserScan
    laser_pose: Pose
    robot_pose: Pose


@dataclass(frozen=True)
class CarmenLog:
    """A CARMEN log read whole.

    scans: laser scans, sorted by timestamp (stable). odometry_t: ndarray (n,) float64 seconds,
    sorted; odometry_poses: ndarray (n, 3) float64 [x m, y m, theta rad], the raw odometry at
    those times, re-anchoring undone. n_odom_lines: ODOM lines in the file; n_reanchors: those
    dropped as re-anchoring.
    """

    path: Path
    scans: list[CarmenScan]
    odometry_t: np.ndarray
    odometry_poses: np.ndarray
    n_odom_lines: int
    n_reanchors: int

    def odometry_at(self, t: np.ndarray) -> np.ndarray:
        """The raw odometry interpolated at times ``t`` (k,) [s]: ndarray (k, 3) float64."""
        return interpolate_poses(self.odometry_t, self.odometry_poses, t)

    def steps(self) -> Iterator[ImportedStep]:
        """One step per scan, in time order.

        ``command`` is the odometry's mean velocity since the scan before (forward along the
        earlier heading, heading change) over the time between them; (0, 0) for the first
        scan and where two scans share a timestamp. The ODOM lines' own tv and rv are not used:
        logs such as the Intel lab's carry zeros there while the robot moves.
        """
        times = np.array([s.t for s in self.scans])
        odometry = self.odometry_at(times)
        previous = None
        for scan, t, odo in zip(self.scans, times, odometry):
            pose = Pose(*odo)
            command = (0.0, 0.0)
            if previous is not None and t > previous[0]:
                moved = pose.relative_to(previous[1])
                dt = t - previous[0]
                command = (moved.x / dt, moved.theta / dt)
            yield ImportedStep(t=float(t), odometry=pose, true_pose=scan.robot_pose, command=command,
                               scan=scan.scan)
            previous = (t, pose)


def interpolate_poses(t: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses (n, 3) at sorted times ``t`` (n,) [s], linearly interpolated at ``at`` (k,) [s].

    Headings are unwrapped along the samples first, so each interval turns the shorter way.
    Times outside [t[0], t[-1]] take the end sample. Returns ndarray (k, 3) float64.
    """
    heading = poses[0, 2] + np.concatenate([[0.0], np.cumsum(wrap_angles(np.diff(poses[:, 2])))])
    out = np.empty((len(at), 3))
    out[:, 0] = np.interp(at, t, poses[:, 0])
    out[:, 1] = np.interp(at, t, poses[:, 1])
    out[:, 2] = wrap_angles(np.interp(at, t, heading))
    return out


def _numbers(tokens: list[str], where: str, names: str) -> list[float]:
    values = []
    for token, name in zip(tokens, names.split()):
        try:
            value = float(token)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ForeignLogError(f"{where}: field '{name}' is {token!r}; expected a number")
        values.append(value)
    return values


def _count(tokens: list[str], n: int, where: str, form: str) -> None:
    if len(tokens) < n:
        raise ForeignLogError(f"{where}: {len(tokens)} fields; expected {form}")


def _read_lines(path: Path) -> list[str]:
    if not path.is_file():
        raise ForeignLogError(f"{path}: no such CARMEN log")
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
                return f.read().splitlines()
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except (OSError, EOFError, zlib.error) as exc:
        raise ForeignLogError(f"{path}: cannot read the CARMEN log ({exc})") from None


def read_carmen(path: str | Path) -> CarmenLog:
    """Read and check a CARMEN log: every ODOM, FLASER and ROBOTLASER1 line, errors naming
    file:line and the form expected."""
    path = Path(path)
    laser_offset_m = 0.0
    flaser_rows: list[tuple[int, float, np.ndarray, Pose]] = []
    scans: list[CarmenScan] = []
    segments: list[list[tuple[float, float, float, float]]] = [[]]
    reanchors: list[tuple[float, Pose]] = []   # (scan time, pose the next segment starts from)
    pending: tuple[float, Pose] | None = None  # the last scan's time and pose, until the next ODOM
    n_odom = 0
    for number, raw in enumerate(_read_lines(path), start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        kind, where = tokens[0], f"{path}:{number}"
        if kind == "PARAM" and len(tokens) >= 3 and tokens[1] == "robot_frontlaser_offset":
            (laser_offset_m,) = _numbers(tokens[2:3], where, "robot_frontlaser_offset")
        elif kind == "ODOM":
            n_odom += 1
            _count(tokens, 8, where, _ODOM_FORM)
            x, y, theta, _tv, _rv, _acc, t = _numbers(tokens[1:8], where, "x y theta tv rv accel timestamp")
            if pending is not None and _same_pose(pending[1], x, y, theta):
                reanchors.append((pending[0], Pose(x, y, theta)))
                segments.append([])
            else:
                segments[-1].append((t, x, y, theta))
            pending = None
        elif kind == "FLASER":
            _count(tokens, 2, where, _FLASER_FORM)
            n = _beam_count(tokens[1], where)
            _count(tokens, 2 + n + 7, where, _FLASER_FORM.replace(" n ", f" n={n} "))
            ranges = np.array(_numbers(tokens[2:2 + n], where, " ".join(f"r{i + 1}" for i in range(n))))
            x, y, theta, *_odom, t = _numbers(tokens[2 + n:2 + n + 7], where,
                                               "x y theta odom_x odom_y odom_theta timestamp")
            flaser_rows.append((number, t, ranges, Pose(x, y, theta)))
            pending = (t, flaser_rows[-1][3])
        elif kind == "ROBOTLASER1":
            scan = _robotlaser(tokens, where, number)
            scans.append(scan)
            pending = (scan.t, scan.robot_pose)
    robot_from_laser = Pose(laser_offset_m, 0.0, 0.0)
    for number, t, ranges, laser_pose in flaser_rows:
        n = len(ranges)
        resolution = math.pi / (n - n % 2)
        bearings = -0.5 * math.pi + resolution * np.arange(n)
        scans.append(CarmenScan(line=number, t=t, laser_pose=laser_pose,
                                robot_pose=laser_pose @ robot_from_laser.inverse(),
                                scan=LaserScan(bearings=bearings, ranges=ranges, resolution_rad=resolution,
                                               robot_from_laser=robot_from_laser)))
    if not scans:
        raise ForeignLogError(f"{path}: no FLASER or ROBOTLASER1 lines; expected laser scans")
    if n_odom - len(reanchors) == 0:
        raise ForeignLogError(f"{path}: no ODOM lines; expected the raw odometry")
    scans.sort(key=lambda s: s.t)
    odo_t, odo_poses = _join_segments(segments, reanchors)
    return CarmenLog(path=path, scans=scans, odometry_t=odo_t, odometry_poses=odo_poses,
                     n_odom_lines=n_odom, n_reanchors=len(reanchors))


def _same_pose(pose: Pose, x: float, y: float, theta: float) -> bool:
    return (abs(pose.x - x) <= _REANCHOR_TOLERANCE and abs(pose.y - y) <= _REANCHOR_TOLERANCE
            and abs(float(wrap_angles(pose.theta - theta))) <= _REANCHOR_TOLERANCE)


def _beam_count(token: str, where: str) -> int:
    try:
        n = int(token)
    except ValueError:
        n = 0
    if n < 2:
        raise ForeignLogError(f"{where}: beam count {token!r}; expected an integer of at least 2")
    return n


def _robotlaser(tokens: list[str], where: str, number: int) -> CarmenScan:
    _count(tokens, 9, where, _ROBOTLASER_FORM)
    start, _fov, resolution, max_range = _numbers(tokens[2:6], where, "start_angle fov resolution max_range")
    if not resolution > 0:
        raise ForeignLogError(f"{where}: field 'resolution' is {tokens[4]!r}; expected a positive angle [rad]")
    n = _beam_count(tokens[8], where)
    _count(tokens, 9 + n + 1, where, _ROBOTLASER_FORM)
    ranges = np.array(_numbers(tokens[9:9 + n], where, " ".join(f"r{i + 1}" for i in range(n))))
    try:
        n_rem = int(tokens[9 + n])
    except ValueError:
        n_rem = -1
    if n_rem < 0:
        raise ForeignLogError(f"{where}: field 'n_remissions' is {tokens[9 + n]!r}; expected a count")
    k = 10 + n + n_rem
    _count(tokens, k + 12, where, _ROBOTLASER_FORM)
    values = _numbers(tokens[k:k + 12], where, "laser_x laser_y laser_theta robot_x robot_y robot_theta "
                                               "tv rv forward_safety side_safety turn_axis timestamp")
    laser_pose, robot_pose, t = Pose(*values[0:3]), Pose(*values[3:6]), values[11]
    ranges = np.where(ranges >= max_range, np.inf, ranges)
    scan = LaserScan(bearings=start + resolution * np.arange(n), ranges=ranges, resolution_rad=resolution,
                     robot_from_laser=laser_pose.relative_to(robot_pose))
    return CarmenScan(line=number, t=t, scan=scan, laser_pose=laser_pose, robot_pose=robot_pose)


def _join_segments(segments: list[list[tuple[float, float, float, float]]],
                   reanchors: list[tuple[float, Pose]]) -> tuple[np.ndarray, np.ndarray]:
    """The ODOM samples of every segment in one frame, the first segment's: (t (n,), poses (n, 3)),
    sorted by time. Segment k + 1 starts at reanchors[k]'s pose, at the time where segment k's
    odometry (interpolated) is taken to continue."""
    frame = Pose(0.0, 0.0, 0.0)         # raw odometry frame from the current segment's frame
    times, poses = [], []
    for index, samples in enumerate(segments):
        rows = np.array(samples, dtype=np.float64).reshape(-1, 4)
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        if len(rows):
            times.append(rows[:, 0])
            poses.append(_apply(frame, rows[:, 1:]))
        if index < len(reanchors):
            t, start = reanchors[index]
            end = Pose(*interpolate_poses(rows[:, 0], rows[:, 1:], np.array([t]))[0]) if len(rows) else start
            frame = frame @ end @ start.inverse()
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(poses)[order]


def _apply(frame: Pose, poses: np.ndarray) -> np.ndarray:
    """``frame @ pose`` for every row of poses (n, 3): ndarray (n, 3) float64."""
    c, s = math.cos(frame.theta), math.sin(frame.theta)
    out = np.empty_like(poses)
    out[:, 0] = frame.x + c * poses[:, 0] - s * poses[:, 1]
    out[:, 1] = frame.y + s * poses[:, 0] + c * poses[:, 1]
    out[:, 2] = wrap_angles(frame.theta + poses[:, 2])
    return out
