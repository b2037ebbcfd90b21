"""The Pioneer emulator: P2OS served from a simulated Pioneer, on a pseudo-terminal or TCP.

Three parts, layered like robot/p2os.py:

- ``P2OSServer``: the robot's side of the protocol over a PioneerSim-like body, without any
  I/O: client bytes and the time go in, robot bytes come out. It is a robot of one type
  (maps.robot_type, a p3dx by default): its SYNC2 names, CONFIGpac, conversion factors and
  sonar ring. It answers the sync, OPEN, CLOSE, PULSE, ENABLE, VEL, RVEL, VEL2, SETO, STOP,
  E_STOP, SONAR, SETV/SETRV/SETA/SETRA and CONFIG (with a CONFIGpac laid out like AMRISim's),
  ignores other commands, streams a SIP every 100 ms with the sonars fired since the last one
  (every 40 ms one sonar of each ring of eight, in ring order, the rings side by side as the
  firmware fires its sonar arrays), and stops the robot when its 2 s watchdog hears nothing.
- ``PtyLink`` and ``TcpLink``: a pseudo-terminal whose path a client opens as a serial port,
  or a TCP port (8101, as Pioneer simulators use).
- ``Emulator``: runs a server on a link in real time, in one background thread.
- ``serve``: the usual assembly of the three: a PioneerSim in a map, seeded, on a link.

The two links differ as a serial cable and the manufacturer's simulator do. On the pty the
robot does not notice a client going away: it stays open and streaming (its watchdog stops
it moving), and the next client's sync finds it open, which the driver's recovery path
handles. On TCP each connection is a session of its own, as AMRISim's: a new connection
finds a fresh robot (not synced, motors off, SIP odometry from (0, 0, 0); the body stays where
it is in the world), a dropped one, with or without CLOSE, stops the robot at once and
disables its motors, after everything the client sent has been obeyed; one client at a time
(a second is refused), and a client silent for the watchdog time is taken for gone. Faults
are named, seeded and off by default (``Faults``).

The body is any object with PioneerSim's methods: ``set_velocity``, ``advance``,
``odometry``, ``reset_odometry``, ``velocity``, ``wheel_velocities``, ``stalled_wheels``,
``fire_sonar``. The P2OS limits (SETV, SETA, ...) shape the velocity the server asks of the
body; the body may ramp it further (PioneerSim's DriveModel), as real motors lag their
controller, and the SIPs report what the body did.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import select
import threading
from collections import OrderedDict, deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Map, Pose, RobotType, robot_type
from beliefbot.maps.robots import SONARS_PER_RING
from beliefbot.robot.p2os import (
    STOPPED_ROT_VEL_RADPS, STOPPED_VEL_MPS, SYNC0, SYNC1, SYNC2, Cmd, ConfigPacket,
    ConversionFactors, P2OSError, PacketReader, RobotIdentity, Sip, SipIO, SonarReading,
    decode_command, encode_config, encode_sip, encode_sync2, frame, position_units, split_vel2,
)
from beliefbot.robot.base import Clock, WallClock

from .errors import EmulatorError
from .links import PtyLink, TcpLink
from .odometry import OdometryModel
from .pioneer import DriveModel, PioneerSim
from .sonar import SonarModel

log = logging.getLogger(__name__)

#: the type an emulator is unless told otherwise: a p3dx with both rings, as AMRISim serves it
DEFAULT_TYPE = "p3dx"
DEFAULT_NAME = "beliefbot"
DEFAULT_IDENTITY = RobotIdentity(DEFAULT_NAME, "Pioneer", "p3dx")
#: ARIA's Vel2Divisor: VEL2 wheel speeds come in units of 20 mm/s
VEL2_DIVISOR_MM_S = 20
#: longest body step between two events [s]
_MAX_BODY_STEP_S = 0.02


@dataclass(frozen=True)
class Faults:
    """Faults the emulator injects into what the robot sends; all off by default.

    drop_byte_prob: each byte sent is lost with this probability. corrupt_checksum_prob: each
    packet goes out with a wrong checksum with this probability. sip_delay_s: every SIP leaves
    this much late. pause_sips_after_s: the SIP stream stops this long after OPEN (the robot
    keeps running). drop_connection_after_s: this long after each OPEN the link drops: TCP
    closes the client's socket (its session ends: the robot stops); a pty goes dead both ways
    for drop_connection_for_s (the robot goes on until its watchdog trips).
    drop_connection_count: at most this many such drops in all (None: one after every OPEN).
    """

    drop_byte_prob: float = 0.0
    corrupt_checksum_prob: float = 0.0
    sip_delay_s: float = 0.0
    pause_sips_after_s: float | None = None
    drop_connection_after_s: float | None = None
    drop_connection_for_s: float = 5.0
    drop_connection_count: int | None = None

    def __post_init__(self) -> None:
        for name in ("drop_byte_prob", "corrupt_checksum_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise EmulatorError(f"fault {name}={value!r}: expected a probability in [0, 1]")
        for name in ("sip_delay_s", "pause_sips_after_s", "drop_connection_after_s",
                     "drop_connection_for_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise EmulatorError(f"fault {name}={value!r}: expected seconds >= 0")
        count = self.drop_connection_count
        if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 0):
            raise EmulatorError(f"fault drop_connection_count={count!r}: expected an integer >= 0 or None")


#: the CONFIGpac fields whose values are this emulator's own, not AMRISim's: the robot's name,
#: its firmware string, the type's top speeds (AMRISim sends 9999) and a 1.5 m/s speed limit
#: (AMRISim's is 3 m/s)
OWN_CONFIG_FIELDS = ("name", "firmware_version", "rot_vel_top_deg_s", "trans_vel_top_mm_s",
                     "trans_vel_max_mm_s")


def default_config(robot: RobotType | None = None, name: str = DEFAULT_NAME) -> ConfigPacket:
    """A CONFIGpac laid out as AMRISim's in the reference capture, with its fields and its
    values but for OWN_CONFIG_FIELDS; class, subclass, top speeds and sonar rings (front, and
    rear when the type has a second ring) are the type's (default: a p3dx)."""
    robot = robot or robot_type(DEFAULT_TYPE)
    top_mm_s = round(robot.max_velocity_mps * 1000.0)
    top_deg_s = round(math.degrees(robot.max_rot_velocity_radps))
    names = [f.name for f in dataclasses.fields(ConfigPacket)]
    sent = names[3:names.index("powerbot_charge_threshold") + 1]   # AMRISim stops there
    values = dict.fromkeys(sent, 0)
    values.update(
        rot_vel_top_deg_s=top_deg_s, trans_vel_top_mm_s=top_mm_s, rot_accel_top_deg_s2=9999,
        trans_accel_top_mm_s2=9999, pwm_max=400, name=name, sip_cycle_ms=100,
        front_sonar=1, rear_sonar=1 if robot.n_rings > 1 else 0, watchdog_ms=2000,
        rot_vel_max_deg_s=min(150, top_deg_s), trans_vel_max_mm_s=min(1500, top_mm_s),
        rot_accel_deg_s2=100, rot_decel_deg_s2=100, trans_accel_mm_s2=300, trans_decel_mm_s2=300,
        reset_baud=2, firmware_version="beliefbot", lat_vel_top_mm_s=9999,
        lat_accel_top_mm_s2=9999)
    return ConfigPacket(robot.robot_class, robot.subclass, "SIM", **values)


@dataclass(frozen=True)
class EmulatorStatus:
    """A snapshot of the emulated robot.

    state: "sync0", "sync1", "sync2" (waiting for that SYNC), "ready" (synced, waiting for
    OPEN) or "open". velocity and target: (forward m/s, rotate rad/s) now and commanded.
    sessions_ended: clients gone on a link with sessions (TCP), each acted on.
    """

    time_s: float
    state: str
    motors_enabled: bool
    sonars_on: bool
    velocity: tuple[float, float]
    target: tuple[float, float]
    sips_sent: int
    commands: int
    unknown_commands: int
    watchdog_stops: int
    sips_paused: bool
    sessions_ended: int


def _ramp(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move current toward target at accel (speeding up) or decel (slowing or reversing)."""
    if current == target:
        return current
    speeding_up = abs(target) > abs(current) and current * target >= 0.0
    change = (accel if speeding_up else decel) * dt
    if abs(target - current) <= change:
        return target
    return current + math.copysign(change, target - current)


class P2OSServer:
    """The robot's side of P2OS over a PioneerSim-like body, with no I/O of its own.

    ``receive(data, now)`` takes client bytes, ``advance(now)`` runs the body, the sonars and
    the SIP stream up to ``now`` (seconds on any monotonic clock), ``take_output(now)`` hands
    over the bytes the robot sends. ``rng`` (a numpy Generator) drives the faults only: each
    fault draws from its own generator spawned from it, so that a seed fixes which bytes are
    lost and which packets are corrupted, however the output is taken in chunks.

    ``robot`` is the robot type (default: a p3dx, 16 sonars); the body's geometry, if it has
    one, must have the type's sonars. ``name`` is the robot's name in the SYNC2 reply and the
    CONFIGpac. A transport with sessions (TCP) calls ``start_session`` and ``end_session``.
    """

    def __init__(self, body, *, rng: np.random.Generator, robot: RobotType | None = None,
                 name: str = DEFAULT_NAME, config: ConfigPacket | None = None,
                 faults: Faults = Faults(), sip_period_s: float = 0.1,
                 sonar_period_s: float = 0.04, watchdog_s: float = 2.0):
        for label, value in (("sip_period_s", sip_period_s), ("sonar_period_s", sonar_period_s),
                             ("watchdog_s", watchdog_s)):
            if not (math.isfinite(value) and value > 0):
                raise EmulatorError(f"{label} must be a positive number of seconds, not {value!r}")
        self.body = body
        self.robot = robot or robot_type(DEFAULT_TYPE)
        body_geometry = getattr(body, "geometry", None)
        if body_geometry is not None and body_geometry.n_sonars != self.robot.n_sonars:
            raise EmulatorError(f"a {self.robot.name} has {self.robot.n_sonars} sonars; the body "
                                f"has {body_geometry.n_sonars}")
        self.identity = RobotIdentity(name, self.robot.robot_class, self.robot.subclass)
        self.factors = ConversionFactors.of(self.robot)
        self.faults = faults
        self._drop_rng, self._corrupt_rng = rng.spawn(2)
        self._config = config or default_config(self.robot, name)
        self._reset_limits()
        self.n_sonars = self.robot.n_sonars
        self.sip_period_s = sip_period_s
        self.sonar_period_s = sonar_period_s
        self.watchdog_s = watchdog_s
        self._reader = PacketReader()
        self._t: float | None = None
        self._state = "sync0"
        self._motors = False
        self._sonars_on = False
        self._v = self._w = 0.0
        self._target_v = self._target_w = 0.0
        self._opened_at = 0.0
        self._last_command_at = 0.0
        self._watchdog_tripped = False
        self._next_sip_at = self._next_sonar_at = 0.0
        self._ring_index = 0
        self._fired: OrderedDict[int, float] = OrderedDict()
        self._paused = False
        self._replies = bytearray()
        self._sips: deque[tuple[float, bytes]] = deque()
        self._sips_sent = self._commands = self._unknown = self._watchdog_stops = 0
        self._sessions_ended = 0

    # --- what the transport calls ----------------------------------------------------------

    def receive(self, data: bytes, now: float) -> None:
        """Client bytes, arrived at ``now``: run up to now, then obey every whole command."""
        self.advance(now)
        for payload in self._reader.feed(data):
            try:
                command = decode_command(payload)
            except P2OSError as exc:
                log.debug("emulator: skipped a malformed command: %s", exc)
                continue
            self._obey(command.number, command.arg)

    def advance(self, now: float) -> None:
        """Run the body, fire sonars and emit SIPs, in time order, up to ``now``."""
        if self._t is None:
            self._t = now
        while self._t < now:
            t_next = now
            if self._state == "open":
                t_next = min(t_next, self._next_sip_at)
                if self._sonars_on:
                    t_next = min(t_next, self._next_sonar_at)
            t_next = max(t_next, self._t)
            self._run_body(t_next - self._t)
            self._t = t_next
            if self._state != "open":
                continue
            if self._t - self._last_command_at > self.watchdog_s and not self._watchdog_tripped:
                self._watchdog_tripped = True
                self._watchdog_stops += 1
                self._target_v = self._target_w = 0.0
                log.info("emulator: watchdog: no command for %.1f s; stopping", self.watchdog_s)
            if self._sonars_on and self._next_sonar_at <= self._t:
                self._fire_next_sonar()
                self._next_sonar_at += self.sonar_period_s
            if self._next_sip_at <= self._t:
                self._emit_sip()
                self._next_sip_at += self.sip_period_s

    def take_output(self, now: float) -> bytes:
        """The bytes the robot sends by ``now``: replies, then the SIPs whose time has come."""
        out = bytearray(self._replies)
        self._replies.clear()
        while self._sips and self._sips[0][0] <= now:
            out += self._sips.popleft()[1]
        p = self.faults.drop_byte_prob
        if p > 0.0 and out:
            keep = self._drop_rng.random(len(out)) >= p
            out = bytearray(np.frombuffer(bytes(out), dtype=np.uint8)[keep].tobytes())
        return bytes(out)

    def start_session(self, now: float) -> None:
        """A new client on a link with sessions, at ``now``: a fresh robot for it, not synced,
        motors off, SIP odometry from (0, 0, 0), the CONFIGpac's speed and acceleration limits;
        the body stays where it is in the world."""
        self._end(now)
        self._reset_limits()
        self.body.reset_odometry()

    def end_session(self, why: str, now: float) -> None:
        """The client went away at ``now`` (call it after obeying all it sent): the robot is
        told to stop at once (the body's drive brakes it as motors do), its motors go off, and
        it waits for a new sync. Nothing left to send is kept."""
        if self._state == "open" or self._v or self._w:
            log.info("emulator: session ended (%s): robot stopped, motors off", why)
        self._end(now)
        self._sessions_ended += 1

    def _end(self, now: float) -> None:
        self.advance(now)
        self._close()
        self._replies.clear()
        self._reader.reset()

    def pause_sips(self) -> None:
        """Stop the SIP stream (the robot goes on running and firing its sonars)."""
        self._paused = True

    def resume_sips(self) -> None:
        self._paused = False

    @property
    def time_s(self) -> float:
        """The server's time: the ``now`` of the last advance."""
        return self._t or 0.0

    @property
    def opened_at(self) -> float | None:
        """When the robot was last opened (server time), or None while it is not open."""
        return self._opened_at if self._state == "open" else None

    def status(self) -> EmulatorStatus:
        return EmulatorStatus(
            time_s=self.time_s, state=self._state, motors_enabled=self._motors,
            sonars_on=self._sonars_on, velocity=(self._v, self._w),
            target=(self._target_v, self._target_w), sips_sent=self._sips_sent,
            commands=self._commands, unknown_commands=self._unknown,
            watchdog_stops=self._watchdog_stops, sips_paused=self._paused_now(),
            sessions_ended=self._sessions_ended)

    # --- the protocol -----------------------------------------------------------------------

    def _send(self, payload: bytes) -> bytes:
        raw = frame(payload)
        p = self.faults.corrupt_checksum_prob
        if p > 0.0 and self._corrupt_rng.random() < p:
            raw = raw[:-1] + bytes([raw[-1] ^ 0x5A])
        return raw

    def _reply(self, payload: bytes) -> None:
        self._replies += self._send(payload)

    def _obey(self, number: int, arg) -> None:
        if self._state != "open":
            self._sync_step(number)
            return
        self._commands += 1
        self._last_command_at = self._t
        self._watchdog_tripped = False
        value = arg if isinstance(arg, int) else None
        if number in (Cmd.PULSE, Cmd.OPEN):
            return
        if number == Cmd.CLOSE:
            self._close()
        elif number == Cmd.ENABLE and value is not None:
            self._motors = value != 0
            if not self._motors:
                self._halt()
        elif number == Cmd.SETO:
            self.body.reset_odometry()
        elif number == Cmd.SONAR and value is not None:
            on = value != 0
            if on and not self._sonars_on:
                self._next_sonar_at = self._t + self.sonar_period_s
            self._sonars_on = on
        elif number == Cmd.CONFIG:
            self._reply(encode_config(self._current_config()))
        elif number == Cmd.STOP:
            self._target_v = self._target_w = 0.0
        elif number == Cmd.E_STOP:
            self._halt()
        elif number in (Cmd.VEL, Cmd.RVEL, Cmd.VEL2) and value is not None:
            self._command_motion(number, value)
        elif number in (Cmd.SETV, Cmd.SETRV, Cmd.SETA, Cmd.SETRA) and value:
            self._set_limit(number, value)
        else:
            self._unknown += 1
            log.debug("emulator: ignored command %d (argument %r)", number, arg)

    def _sync_step(self, number: int) -> None:
        """Before OPEN: SYNC0, SYNC1, SYNC2 echoed in turn, then OPEN; anything else ignored."""
        if self._state == "ready" and number == Cmd.OPEN:
            self._open()
        elif number == SYNC0:
            self._reply(bytes([SYNC0]))
            self._state = "sync1"
        elif self._state == "sync1" and number == SYNC1:
            self._reply(bytes([SYNC1]))
            self._state = "sync2"
        elif self._state == "sync2" and number == SYNC2:
            self._reply(encode_sync2(self.identity))
            self._state = "ready"

    def _open(self) -> None:
        log.info("emulator: opened")
        self._state = "open"
        self._opened_at = self._last_command_at = self._t
        self._watchdog_tripped = False
        self._motors = False
        self._sonars_on = True
        self._paused = False
        self._fired.clear()
        self._ring_index = 0
        self._next_sip_at = self._t + self.sip_period_s
        self._next_sonar_at = self._t + self.sonar_period_s

    def _close(self) -> None:
        if self._state == "open":
            log.info("emulator: closed")
        self._state = "sync0"
        self._motors = False
        self._sonars_on = False
        self._paused = False
        self._halt()
        self._fired.clear()
        self._sips.clear()

    def _halt(self) -> None:
        self._v = self._w = self._target_v = self._target_w = 0.0
        self.body.set_velocity(0.0, 0.0)

    def _command_motion(self, number: int, value: int) -> None:
        if not self._motors:
            return
        if number == Cmd.VEL:
            self._target_v = float(np.clip(value / 1000.0, -self._max_v, self._max_v))
        elif number == Cmd.RVEL:
            self._target_w = float(np.clip(math.radians(value), -self._max_w, self._max_w))
        else:
            left, right = (VEL2_DIVISOR_MM_S * s for s in split_vel2(value))
            self._target_v = float(np.clip((left + right) / 2000.0, -self._max_v, self._max_v))
            turn = (right - left) / 2.0 * self.factors.diff
            self._target_w = float(np.clip(turn, -self._max_w, self._max_w))

    def _reset_limits(self) -> None:
        c = self._config
        self._max_v = c.trans_vel_max_mm_s / 1000.0
        self._max_w = math.radians(c.rot_vel_max_deg_s)
        self._accel, self._decel = c.trans_accel_mm_s2 / 1000.0, c.trans_decel_mm_s2 / 1000.0
        self._rot_accel = math.radians(c.rot_accel_deg_s2)
        self._rot_decel = math.radians(c.rot_decel_deg_s2)

    def _set_limit(self, number: int, value: int) -> None:
        c = self._config
        if number == Cmd.SETV and value > 0:
            self._max_v = min(value, c.trans_vel_top_mm_s) / 1000.0
        elif number == Cmd.SETRV and value > 0:
            self._max_w = math.radians(min(value, c.rot_vel_top_deg_s))
        elif number == Cmd.SETA:
            accel = min(abs(value), c.trans_accel_top_mm_s2) / 1000.0
            if value > 0:
                self._accel = accel
            else:
                self._decel = accel
        elif number == Cmd.SETRA:
            accel = math.radians(min(abs(value), c.rot_accel_top_deg_s2))
            if value > 0:
                self._rot_accel = accel
            else:
                self._rot_decel = accel

    def _current_config(self) -> ConfigPacket:
        return dataclasses.replace(
            self._config, trans_vel_max_mm_s=round(self._max_v * 1000.0),
            rot_vel_max_deg_s=round(math.degrees(self._max_w)),
            trans_accel_mm_s2=round(self._accel * 1000.0),
            trans_decel_mm_s2=round(self._decel * 1000.0),
            rot_accel_deg_s2=round(math.degrees(self._rot_accel)),
            rot_decel_deg_s2=round(math.degrees(self._rot_decel)),
            watchdog_ms=round(self.watchdog_s * 1000.0),
            sip_cycle_ms=round(self.sip_period_s * 1000.0))

    # --- the body, the sonars, the SIPs -------------------------------------------------------

    def _run_body(self, dt: float) -> None:
        while dt > 0.0:
            h = min(dt, _MAX_BODY_STEP_S)
            self._v = _ramp(self._v, self._target_v, self._accel, self._decel, h)
            self._w = _ramp(self._w, self._target_w, self._rot_accel, self._rot_decel, h)
            self.body.set_velocity(self._v, self._w)
            self.body.advance(h)
            dt -= h

    def _fire_next_sonar(self) -> None:
        """Sonar k of every ring of eight at once (k, k + 8, ...), then k + 1 next time."""
        k = self._ring_index
        for i in range(k, self.n_sonars, SONARS_PER_RING):
            self._fired[i] = float(self.body.fire_sonar(i))
            self._fired.move_to_end(i)
        self._ring_index = (k + 1) % min(self.n_sonars, SONARS_PER_RING)

    def _paused_now(self) -> bool:
        after, opened_at = self.faults.pause_sips_after_s, self.opened_at
        scheduled = after is not None and opened_at is not None and self.time_s - opened_at >= after
        return self._paused or scheduled

    def _emit_sip(self) -> None:
        if self._paused_now():
            return
        odometry = self.body.odometry()
        left, right = self.body.wheel_velocities()
        v, w = self.body.velocity()
        left_stalled, right_stalled = self.body.stalled_wheels
        sonars = tuple(SonarReading(i, r) for i, r in self._fired.items())
        self._fired.clear()
        sip = Sip(
            moving=abs(v) > STOPPED_VEL_MPS or abs(w) > STOPPED_ROT_VEL_RADPS,
            x_raw=position_units(odometry.x, self.factors),
            y_raw=position_units(odometry.y, self.factors),
            theta=odometry.theta, left_mps=float(left), right_mps=float(right), battery_v=13.0,
            stall_bumpers=(0x0001 if left_stalled else 0) | (0x0100 if right_stalled else 0),
            control=odometry.theta,
            flags=(0x01 if self._motors else 0) | (0x1E if self._sonars_on else 0), compass_deg=0,
            sonars=sonars, io=SipIO(0, 0, 0, 0xFF, 0xFF), real_battery_v=13.0, charge_state=0,
            rot_vel_radps=float(w), fault_flags=0, lat_vel_mps=0.0, temperature_c=-127,
            state_of_charge=0)
        raw = self._send(encode_sip(sip, self.factors))
        self._sips.append((self._t + self.faults.sip_delay_s, raw))
        self._sips_sent += 1


# ---------------------------------------------------------------------------------------------
# Running it


class Emulator:
    """Runs a P2OSServer on a link in real time, in one background thread.

    ``start()`` starts the thread, ``stop()`` stops it and closes the link, and the body too
    when ``owns_body``; or use ``with``. The body is advanced by the server from this thread
    only; the other methods are safe to call from any thread. ``failure`` holds the exception
    that stopped the thread, if any.
    """

    def __init__(self, server: P2OSServer, link: PtyLink | TcpLink, *, clock: Clock | None = None,
                 tick_s: float = 0.01, owns_body: bool = False):
        self.server = server
        self.link = link
        self.tick_s = tick_s
        self.owns_body = owns_body
        self.failure: BaseException | None = None
        self._clock = clock or WallClock()
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._done = threading.Event()   # set by the thread as it ends, whatever ends it
        self._hang_up = False
        self._dropped_open_at: float | None = None
        self._drops = 0
        self._thread: threading.Thread | None = None
        if link.sessions:
            link.idle_s = server.watchdog_s   # a client silent that long is gone

    @property
    def url(self) -> str:
        return self.link.url

    def start(self) -> Emulator:
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="p2os-emulator", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, then close the link (and the body, if owned). Safe to call again.

        The thread ends within one tick and the catch-up of the body that tick started; the
        link and the body are closed only once it has ended, never under it.
        """
        self._stopping.set()
        if self._thread is not None:
            self._done.wait()
            self._thread.join()
        self.link.close()
        if self.owns_body:
            self.server.body.close()

    def wait(self, timeout_s: float | None = None) -> None:
        """Block until ``timeout_s`` has passed (None: for ever) or the thread has stopped on
        an error, which raises EmulatorError. The emulator goes on running after a timeout.

        It waits on an event, not on ``Thread.join``: a join that Ctrl-C interrupts marks
        the thread as ended while it still runs (CPython's lock hand-back on an interrupted
        join), and a stop() after it would close the link and the body under the thread.
        """
        if self._thread is None:
            raise EmulatorError("the emulator was never started; call start() first")
        self._done.wait(timeout_s)
        if self.failure is not None:
            raise EmulatorError(f"the emulator stopped: {self.failure}") from self.failure

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def status(self) -> EmulatorStatus:
        with self._lock:
            return self.server.status()

    def pause_sips(self) -> None:
        with self._lock:
            self.server.pause_sips()

    def resume_sips(self) -> None:
        with self._lock:
            self.server.resume_sips()

    @contextmanager
    def hold(self) -> Iterator:
        """Keep the emulator's thread waiting while the caller looks at the body (the
        simulator is not thread-safe); time goes on, and is caught up on release."""
        with self._lock:
            yield self.server.body

    def drop_connection(self) -> None:
        """Drop the link now (see Faults.drop_connection_after_s for what that means)."""
        with self._lock:
            self._hang_up = True

    def _loop(self) -> None:
        # Client bytes take effect from the previous look at the link, the earliest they can
        # have arrived. Stamped with the time they are read, the commands of a thread that did
        # not run for a while (a busy machine) would come after SIPs that the server emits for
        # that while: SIPs that reach the client after its command and yet describe the robot
        # before it (a STOP answered at once by a "stopped" SIP from before the VEL took hold).
        looked_at = self._clock.now()
        try:
            while not self._stopping.is_set():
                readable, _, _ = select.select(self.link.fds(), [], [], self.tick_s)
                now = self._clock.now()
                events = self.link.poll(set(readable), now)
                with self._lock:
                    for kind, value in events:
                        if kind == "data":
                            self.server.receive(value, looked_at)
                        elif kind == "end":
                            self.server.end_session(value, now)
                        else:
                            self.server.start_session(now)
                    self.server.advance(now)
                    out = self.server.take_output(now)
                    hang_up, self._hang_up = self._hang_up or self._drop_due(), False
                if out:
                    self.link.write(out, now)
                if hang_up:
                    self.link.hang_up(now, self.server.faults.drop_connection_for_s)
                looked_at = now
        except Exception as exc:
            log.exception("emulator: stopped by an error")
            self.failure = exc
        finally:
            self._done.set()

    def _drop_due(self) -> bool:
        """Faults.drop_connection_after_s: once per OPEN, that long after it, up to
        drop_connection_count times."""
        faults = self.server.faults
        after, opened_at = faults.drop_connection_after_s, self.server.opened_at
        if (after is None or opened_at is None or self.server.time_s - opened_at < after
                or self._dropped_open_at == opened_at
                or (faults.drop_connection_count is not None and self._drops >= faults.drop_connection_count)):
            return False
        self._dropped_open_at = opened_at
        self._drops += 1
        return True


def serve(map: Map, *, link: PtyLink | TcpLink, seed: int, faults: Faults = Faults(),
          sonar: SonarModel | None = None, odometry: OdometryModel = OdometryModel(),
          start: Pose | None = None, robot: RobotType | str = DEFAULT_TYPE, name: str = DEFAULT_NAME, **rates) -> Emulator:
    """A PioneerSim in ``map`` served on ``link``: an Emulator, not yet started.

    ``robot`` is the robot type (a RobotType, a built-in name or a .p file; default a p3dx
    with both rings): the simulated body has its sonars and radius, and its wheels are as far
    apart as the type's DiffConvFactor says (2 / DiffConvFactor mm), so that the rotation a
    client derives from the SIP's wheel speeds is the heading's. ``name`` goes in the SYNC2
    reply. ``seed`` seeds the simulator's noise and the faults, through two independent
    streams. ``start`` is the robot's pose in the map (default: the map's start). ``rates`` go
    to P2OSServer (sip_period_s, sonar_period_s, watchdog_s). Start it with ``with`` or
    ``start()``. The emulator owns the simulator and the link, and ``stop()`` closes both;
    ``link`` is the emulator's from this call on, so if the simulator cannot be built the link
    is closed before the error goes up.
    """
    sim = None
    try:
        kind = robot if isinstance(robot, RobotType) else robot_type(robot)
        sim_seed, fault_seed = np.random.SeedSequence(seed).spawn(2)
        sim = PioneerSim(map, geometry=kind.geometry, start=start, sonar=sonar, odometry=odometry,
                         drive=DriveModel(track_width_m=kind.track_width_m),
                         rng=np.random.default_rng(sim_seed))
        server = P2OSServer(sim, rng=np.random.default_rng(fault_seed), faults=faults,
                            robot=kind, name=name, **rates)
    except BaseException:
        if sim is not None:
            sim.close()
        link.close()
        raise
    return Emulator(server, link, owns_body=True)
