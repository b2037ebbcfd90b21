"""Test instruments for the P2OS driver and emulator: a kinematic Pioneer, virtual time, and a
pyserial-like port whose far end is a P2OSServer (or a script)."""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from beliefbot.maps import Pose, robot_type
from beliefbot.robot.p2os import PacketReader, frame

CAPTURE = Path(__file__).parent / "data" / "p2os-capture.log"
#: the second real session: forward at 150 mm/s while turning at 20 deg/s, then stopping
TURNING_CAPTURE = Path(__file__).parent / "data" / "p2os-capture-turning.log"
_LINE = re.compile(r"(?P<t>[\d.]+) (?P<dir>C->S|S->C) len= *(?P<len>\d+) id=0x(?P<id>[0-9a-f]{2}) "
                   r"chk=(?P<chk>\w+) (?P<hex>[0-9a-f]+)")


def eventually(predicate, timeout_s: float = 5.0, what: str = "") -> None:
    """Wait in real time (polling every millisecond) until predicate() holds; fail after
    timeout_s, a generous dead line so that a loaded machine does not fail the test."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out after {timeout_s:g} s {what}".strip()
        time.sleep(0.001)


_ARIA_POSE = re.compile(r"#\s+(?:t=(?P<t>[\d.]+)|FINAL) pose=\((?P<x>[-\d.]+),(?P<y>[-\d.]+),"
                        r"(?P<th>[-\d.]+)\) vel=(?P<vel>[-\d.]+)(?: rotvel=(?P<rotvel>[-\d.]+))?")


def aria_poses(path: Path = TURNING_CAPTURE) -> list[dict]:
    """What ARIA printed in a capture's header: x, y [mm], th [deg], vel [mm/s], rotvel
    [deg/s] (None for the FINAL line), t [s after its connection] (None for FINAL)."""
    rows = []
    for line in path.read_text().splitlines():
        if m := _ARIA_POSE.match(line):
            rows.append({k: None if v is None else float(v) for k, v in m.groupdict().items()})
    return rows


@dataclass(frozen=True)
class Captured:
    """One frame of the reference capture: time [s], direction, count byte, packet id, bytes."""

    t: float
    direction: str
    count: int
    kind: int
    raw: bytes


def read_capture(path: Path = CAPTURE) -> list[Captured]:
    """Every frame of a capture; its '#' lines are notes."""
    rows = []
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        m = _LINE.fullmatch(line.strip())
        assert m and m["chk"] == "ok", line
        rows.append(Captured(float(m["t"]), m["dir"], int(m["len"]), int(m["id"], 16),
                             bytes.fromhex(m["hex"])))
    return rows


class KinematicBody:
    """A PioneerSim stand-in: a unicycle in a walled rectangle [0, width] x [0, height].

    Its geometry is a p3dx's (16 sonars) unless told otherwise, as the emulator's default type.

    Odometry is exact (the pose relative to where it was last reset); sonars are exact ranges
    to the walls along each sonar's axis, capped at max_range. A move that would bring the
    body within its radius of a wall stops at that distance and sets ``stalled``.
    """

    def __init__(self, width: float = 4.0, height: float = 3.0, start: Pose = Pose(1.0, 1.5, 0.0),
                 geometry=None, wheel_base_m: float = 0.357):
        self.width, self.height = width, height
        self.pose = start
        self.geometry = geometry or robot_type("p3dx").geometry
        self.wheel_base_m = wheel_base_m
        self.time_s = 0.0
        self.stalled = False
        self.fired: list[int] = []
        self._origin = start
        self._v = self._w = 0.0

    def set_velocity(self, forward_mps: float, rotate_radps: float) -> None:
        self._v, self._w = float(forward_mps), float(rotate_radps)

    def advance(self, dt_s: float) -> None:
        p, v, w = self.pose, self._v, self._w
        if abs(w) < 1e-12:
            moved = Pose(p.x + v * dt_s * math.cos(p.theta), p.y + v * dt_s * math.sin(p.theta),
                         p.theta)
        else:
            moved = p @ Pose(v / w * math.sin(w * dt_s), v / w * (1 - math.cos(w * dt_s)), w * dt_s)
        r = self.geometry.radius
        x, y = min(max(moved.x, r), self.width - r), min(max(moved.y, r), self.height - r)
        self.stalled = (x, y) != (moved.x, moved.y)
        self.pose = Pose(x, y, moved.theta)
        self.time_s += dt_s

    @property
    def stalled_wheels(self) -> tuple[bool, bool]:
        return self.stalled, self.stalled

    def velocity(self) -> tuple[float, float]:
        return (0.0, 0.0) if self.stalled else (self._v, self._w)

    def wheel_velocities(self) -> tuple[float, float]:
        v, w = self.velocity()
        return v - w * self.wheel_base_m / 2, v + w * self.wheel_base_m / 2

    def true_pose(self) -> Pose:
        return self.pose

    def odometry(self) -> Pose:
        return self.pose.relative_to(self._origin)

    def reset_odometry(self) -> None:
        self._origin = self.pose

    def fire_sonar(self, i: int) -> float:
        self.fired.append(i)
        s = self.pose @ self.geometry.sonars[i]
        c, sn = math.cos(s.theta), math.sin(s.theta)
        hits = []
        walls = ((0.0, s.x, c), (self.width, s.x, c), (0.0, s.y, sn), (self.height, s.y, sn))
        for wall, origin, direction in walls:
            if abs(direction) > 1e-12 and (t := (wall - origin) / direction) > 0:
                hits.append(t)
        return min(min(hits), self.geometry.max_range)

    def fire_sonars(self) -> np.ndarray:
        return np.array([self.fire_sonar(i) for i in range(self.geometry.n_sonars)])

    def close(self) -> None:
        pass


class VirtualClock:
    """Time that passes only when someone sleeps on it (thread-safe)."""

    def __init__(self, start: float = 1000.0):
        self._t = start
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, seconds: float) -> None:
        with self._lock:
            self._t += max(0.0, seconds)
        time.sleep(0)   # let the other threads run


class ServerPort:
    """A pyserial-like port whose far end is a P2OSServer, in virtual time.

    A read that finds nothing waits its timeout on the virtual clock (and a real 0.5 ms, so
    the threads take turns). Every frame written is kept with its virtual time in ``written``.
    """

    def __init__(self, server, clock: VirtualClock):
        self.server = server
        self.clock = clock
        self.timeout = None
        self.written: list[tuple[float, bytes]] = []
        self.is_open = True
        self.read_error: Exception | None = None
        self._inbox = bytearray()
        self._lock = threading.RLock()

    def _pump(self) -> None:
        with self._lock:
            now = self.clock.now()
            self.server.advance(now)
            self._inbox += self.server.take_output(now)

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self._inbox)

    def read(self, size: int = 1) -> bytes:
        if self.read_error is not None:
            raise self.read_error
        self._pump()
        if not self._inbox:
            self.clock.sleep(self.timeout or 0.05)
            time.sleep(0.0005)
            self._pump()
        with self._lock:
            data = bytes(self._inbox[:size])
            del self._inbox[:size]
        return data

    def write(self, data: bytes) -> int:
        assert self.is_open, "write to a closed port"
        with self._lock:
            now = self.clock.now()
            self.written.append((now, bytes(data)))
            self.server.receive(bytes(data), now)
        return len(data)

    def inject(self, data: bytes) -> None:
        """Bytes that reach the far end as if the client had sent them, not kept in
        ``written`` (a fault set up on the robot's side)."""
        with self._lock:
            self.server.receive(bytes(data), self.clock.now())

    def reset_input_buffer(self) -> None:
        self._pump()
        with self._lock:
            self._inbox.clear()

    def close(self) -> None:
        self.is_open = False

    def frames(self) -> list[bytes]:
        """Every whole frame written, in order."""
        reader = PacketReader()
        return [frame(p) for _, data in self.written for p in reader.feed(data)]
