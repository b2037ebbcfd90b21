"""PioneerRobot: a Pioneer, or any P2OS server, over a pyserial port, in fixed-time steps.

``open_serial_url`` is the ``serial://`` and ``tcp://`` robot URL scheme: it opens the port
with ``serial.serial_for_url`` and connects. The driver sits on robot/p2os.py's layers: the
port's bytes go through a PacketReader, SIPs are decoded with the conversion factors of the
robot type (maps.robot_type: geometry and conversion factors) given by the caller or named by
the robot's SYNC2 subclass, and positions are tracked across the 15-bit wrap. The driver reads
every sonar of its type's ring that the robot reports.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial

from beliefbot.maps import BeliefbotError, Pose, RobotGeometry, RobotType, robot_type

from .base import Clock, Robot, WallClock
from .errors import ConnectionLost, RobotURLError
from .p2os import (
    CONFIG_PAC, SIP_TYPES, SYNC0, SYNC2, Cmd, ConfigPacket, ConversionFactors,
    OdometryTracker, P2OSError, PacketReader, ReaderStats, RobotIdentity, Sip, decode_config,
    decode_sip, decode_sync2, encode_command, type_for,
)
from .urls import split_query, split_url

log = logging.getLogger(__name__)

#: the port's read timeout: how long the reader thread blocks before it looks at the clock
READ_TIMEOUT_S = 0.05
#: longest real-time wait between checks of the clock while waiting for a SIP
_WAIT_POLL_S = 0.05
#: the TCP port Pioneer simulators serve P2OS on
DEFAULT_TCP_PORT = 8101


@dataclass(frozen=True)
class MotionLimits:
    """Limits sent at connect, as ARIA does (SETV, SETA +/-, SETRV, SETRA +/-).

    None leaves the robot's own setting. Metres, radians, seconds.
    """

    max_vel_mps: float | None = None
    accel_mps2: float | None = None
    decel_mps2: float | None = None
    max_rot_vel_radps: float | None = None
    rot_accel_radps2: float | None = None
    rot_decel_radps2: float | None = None

    def commands(self) -> list[tuple[int, int]]:
        """(command, argument) pairs in mm and degrees; decelerations go as negative SETA/SETRA."""
        out = []
        for value, cmd, sign, scale in (
                (self.max_vel_mps, Cmd.SETV, 1, 1000.0), (self.accel_mps2, Cmd.SETA, 1, 1000.0),
                (self.decel_mps2, Cmd.SETA, -1, 1000.0),
                (self.max_rot_vel_radps, Cmd.SETRV, 1, 180.0 / math.pi),
                (self.rot_accel_radps2, Cmd.SETRA, 1, 180.0 / math.pi),
                (self.rot_decel_radps2, Cmd.SETRA, -1, 180.0 / math.pi)):
            if value is None:
                continue
            if not (math.isfinite(value) and value > 0):
                raise P2OSError(f"motion limit {value!r} must be a positive number")
            out.append((cmd, sign * max(1, round(value * scale))))
        return out


class PioneerRobot(Robot):
    """A Pioneer over P2OS, driven in fixed-time steps.

    The constructor only keeps its arguments; the robot owns ``port`` (a pyserial port, or
    anything with read/write/in_waiting/timeout/reset_input_buffer/close) from then on.
    ``connect()`` syncs (recovering a robot still open from an earlier client), opens the
    robot, resets its odometry, sends ``limits``, enables the motors and sonars, and starts
    one daemon thread that reads packets and sends PULSE whenever nothing was sent for
    ``pulse_interval_s``. ``close()``, or leaving the ``with`` block by any path, sends STOP,
    ENABLE 0 and CLOSE, stops the thread and closes the port.

    ``robot_type`` (a maps.RobotType) sets the geometry and the conversion factors; without it
    they are those of the subclass the robot names in its SYNC2 reply (a p3dx: all 16 sonars).
    ``geometry`` and ``factors`` override the type's.

    Every call raises ConnectionLost once the reader has watched the port for
    ``sip_timeout_s`` without a SIP, rather than act on stale readings. That time, and the
    settle, sonar and connect timeouts, count only the time the reader spent watching the
    port: time in which this process did not run (a busy machine) is not the robot's
    silence, and a verdict always follows a look at what has arrived. A step that fails in
    any way (the link, a timeout, Ctrl-C) first sends STOP and stops the keep-alive, so that the robot's own watchdog stops it even
    if the STOP is lost; the robot is given up from then on (every call raises ConnectionLost)
    until ``close()``. All waits read ``clock`` (default: wall time).
    """

    def __init__(self, port, *, name: str = "pioneer", step_duration_s: float = 0.5,
                 robot_type: RobotType | None = None, geometry: RobotGeometry | None = None,
                 factors: ConversionFactors | None = None,
                 limits: MotionLimits = MotionLimits(), sip_timeout_s: float = 1.0,
                 pulse_interval_s: float = 0.5, connect_timeout_s: float = 5.0,
                 reply_timeout_s: float = 0.5, settle_timeout_s: float = 10.0,
                 sonar_timeout_s: float = 2.0, clock: Clock | None = None):
        for label, value in (("step_duration_s", step_duration_s), ("sip_timeout_s", sip_timeout_s),
                             ("pulse_interval_s", pulse_interval_s)):
            if not (math.isfinite(value) and value > 0):
                raise P2OSError(f"{label} must be a positive number of seconds, not {value!r}")
        self.name = name
        self.step_duration_s = float(step_duration_s)
        self.robot_type = robot_type
        #: the sonar mountings; None until connect() when neither robot_type nor geometry is given
        self.geometry = geometry or (robot_type.geometry if robot_type else None)
        self.limits = limits
        self.sip_timeout_s = sip_timeout_s
        self.pulse_interval_s = pulse_interval_s
        self.connect_timeout_s = connect_timeout_s
        self.reply_timeout_s = reply_timeout_s
        self.settle_timeout_s = settle_timeout_s
        self.sonar_timeout_s = sonar_timeout_s
        #: the SYNC2 reply's name strings, once connected
        self.identity: RobotIdentity | None = None
        self._port = port
        self._clock: Clock = clock or WallClock()
        self._factors = factors or (ConversionFactors.of(robot_type) if robot_type else None)
        self._packets = PacketReader()
        self._write_lock = threading.Lock()
        self._cond = threading.Condition()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._opened = False       # OPEN was sent: close() must send STOP, ENABLE 0, CLOSE
        self._closed = False
        self._failure: Exception | None = None
        self._given_up: BaseException | None = None   # a step failed: no more PULSE
        self._last_sent_at = self._opened_at = 0.0
        # how long the reader has watched the port [s]: the sum of its reads' waits, each
        # capped at the read timeout (a read waits no longer; beyond it the thread was not
        # running), and that sum when the last SIP came
        self._watched_s = self._heard_at_s = 0.0
        self._sip: Sip | None = None
        self._sip_seq = 0
        self._config: ConfigPacket | None = None
        self._tracker: OdometryTracker | None = None
        self._pose = Pose(0.0, 0.0, 0.0)
        self._ranges = self._range_seq = self._range_at = np.empty(0)   # sized at connect
        self._stall_seen = False
        self._stalled = False

    # --- the Robot interface ----------------------------------------------------------------

    def step(self, forward: float, rotate: float) -> None:
        """VEL and RVEL for step_duration_s, STOP, then wait for a SIP saying the robot is
        still and for a reading of every sonar from a later SIP."""
        if not (math.isfinite(forward) and math.isfinite(rotate)):
            raise P2OSError(f"step({forward!r}, {rotate!r}): speeds must be finite numbers")
        try:
            vel_frame = encode_command(Cmd.VEL, round(forward * 1000.0))
            rvel_frame = encode_command(Cmd.RVEL, round(math.degrees(rotate)))
        except P2OSError:
            raise P2OSError(f"step({forward!r}, {rotate!r}): beyond what P2OS can command "
                            "(16-bit mm/s and deg/s)") from None
        with self._cond:
            self._check_link()
            self._stall_seen = False
        try:
            self._write(vel_frame + rvel_frame)
            with self._cond:
                self._drive_for(self.step_duration_s)
                stop_seq = self._sip_seq
            self._send(Cmd.STOP)
            still_seq = self._wait(lambda: self._sip_seq > stop_seq and self._sip.stopped,
                                   self.settle_timeout_s, "a SIP saying the robot had stopped")
            self._wait_for_sonars(after_seq=still_seq)
        except BaseException as exc:
            self._give_up(exc)
            raise
        with self._cond:
            self._stalled = self._stall_seen

    def sonar(self) -> np.ndarray:
        with self._cond:
            self._check_link()
            return self._ranges.copy()

    def odometry(self) -> Pose:
        with self._cond:
            self._check_link()
            return self._pose

    @property
    def stalled(self) -> bool:
        with self._cond:
            self._check_link()
            return self._stalled

    @property
    def time_s(self) -> float:
        return 0.0 if self._thread is None else self._clock.now() - self._opened_at

    # --- what else a P2OS robot tells ----------------------------------------------------------

    def sonar_times(self) -> np.ndarray:
        """When each sonar's latest reading arrived: ndarray shape (n_sonars,), float64
        seconds on the time_s clock; -inf for a sonar not heard from yet."""
        with self._cond:
            return self._range_at - self._opened_at

    @property
    def config(self) -> ConfigPacket | None:
        """The CONFIGpac the robot sent in answer to CONFIG at connect, if it has arrived."""
        with self._cond:
            return self._config

    @property
    def latest_sip(self) -> Sip | None:
        with self._cond:
            return self._sip

    @property
    def link_stats(self) -> ReaderStats:
        """What the packet reader has skipped so far (garbage, bad checksums, ...)."""
        with self._cond:
            return self._packets.stats

    # --- connecting and closing ------------------------------------------------------------

    def connect(self) -> PioneerRobot:
        """Sync, open, reset odometry, send limits, enable motors and sonars, start the reader
        thread; return once a SIP shows the motors on and every sonar has a reading."""
        if self._closed:
            raise P2OSError(f"{self.name} is closed; open a new robot")
        if self._thread is not None:
            return self
        try:
            self._port.timeout = READ_TIMEOUT_S
            self._flush_input()
            self.identity = self._sync()
            self._take_type(self.identity)
            self._opened = True
            commands = [(Cmd.OPEN, None), (Cmd.CONFIG, None), (Cmd.SETO, None),
                        *self.limits.commands(), (Cmd.ENABLE, 1), (Cmd.SONAR, 1)]
            self._write(b"".join(encode_command(cmd, arg) for cmd, arg in commands))
            now = self._clock.now()
            self._opened_at = now
            self._thread = threading.Thread(target=self._run, name=f"p2os-reader {self.name}",
                                            daemon=True)
            self._thread.start()
            self._wait(lambda: self._tracker is not None, self.connect_timeout_s,
                       "a SIP with the motors enabled "
                       "(is the motor power on and the stop button out?)")
            with self._cond:
                first = self._sip_seq
            self._wait_for_sonars(after_seq=first - 1)
        except BaseException:
            self.close()
            raise
        log.info("%s: connected to %s (%s %s)", self.name, self.identity.name,
                 self.identity.robot_class, self.identity.subclass)
        return self

    def identify(self) -> RobotIdentity:
        """Sync only, to read the SYNC2 names (the robot's type among them), and close the
        port: no OPEN, so the motors and sonars are never switched on and nothing is left
        running; a later client syncs afresh. Raises P2OSError as connect() does."""
        if self._closed or self._thread is not None:
            raise P2OSError(f"{self.name}: identify() is for a robot not yet connected")
        try:
            self._port.timeout = READ_TIMEOUT_S
            self._flush_input()
            self.identity = self._sync()
        finally:
            self.close()
        return self.identity

    def _take_type(self, identity: RobotIdentity) -> None:
        """Geometry and factors from the robot type, the one the robot names if none was given."""
        if self.robot_type is None and (self.geometry is None or self._factors is None):
            self.robot_type = type_for(identity.subclass)
        elif self.robot_type is not None and self.robot_type.subclass != identity.subclass:
            log.warning("%s: the robot says it is a %s; using the %s type as told", self.name,
                        identity.subclass, self.robot_type.name)
        if self.geometry is None:
            self.geometry = self.robot_type.geometry
        if self._factors is None:
            self._factors = ConversionFactors.of(self.robot_type)
        n = self.geometry.n_sonars
        with self._cond:
            self._ranges = np.full(n, self.geometry.max_range, dtype=np.float64)
            self._range_seq = np.zeros(n, dtype=np.int64)   # the SIP each reading came in
            self._range_at = np.full(n, -np.inf)              # and when, on the clock

    def _give_up(self, exc: BaseException) -> None:
        """After a failed step: no more PULSE (so the robot's watchdog trips), then STOP."""
        with self._cond:
            self._given_up = exc
        try:
            self._send(Cmd.STOP)
        except ConnectionLost as lost:
            log.warning("%s: could not send STOP after a failed step: %s", self.name, lost)
        log.warning("%s: a step failed (%s); stopped the robot and its keep-alive", self.name,
                    exc.__class__.__name__)

    def close(self) -> None:
        """STOP, ENABLE 0, CLOSE (as far as the link allows), stop the reader, close the port."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._opened:
                try:
                    self._write(encode_command(Cmd.STOP) + encode_command(Cmd.ENABLE, 0)
                                + encode_command(Cmd.CLOSE))
                except ConnectionLost as exc:
                    log.warning("%s: could not stop the robot while closing: %s", self.name, exc)
        finally:
            self._stopping.set()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
            try:
                self._port.close()
            except (serial.SerialException, OSError) as exc:
                log.debug("%s: closing the port: %s", self.name, exc)

    # --- internals ---------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        with self._write_lock:
            try:
                self._port.write(data)
            except (serial.SerialException, OSError) as exc:
                raise ConnectionLost(f"{self.name}: cannot write to the robot ({exc})") from None
            self._last_sent_at = self._clock.now()

    def _send(self, number: int, arg: int | None = None) -> None:
        self._write(encode_command(number, arg))

    def _read(self) -> bytes:
        try:
            return self._port.read(self._port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise ConnectionLost(f"{self.name}: cannot read from the robot ({exc})") from None

    def _flush_input(self) -> None:
        try:
            self._port.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise ConnectionLost(f"{self.name}: cannot flush the port ({exc})") from None
        self._packets.reset()

    def _sync(self) -> RobotIdentity:
        """SYNC0, SYNC1, SYNC2, each echoed; a SIP instead of an echo means the robot is still
        open from an earlier client: CLOSE, wait, flush and start again."""
        deadline = self._clock.now() + self.connect_timeout_s
        pending: deque[bytes] = deque()
        expected = SYNC0
        recoveries = 0
        self._send(SYNC0)
        sent_at = self._clock.now()
        while True:
            while not pending:
                now = self._clock.now()
                if now >= deadline:
                    raise P2OSError(
                        f"{self.name}: no answer to SYNC{expected} within "
                        f"{self.connect_timeout_s:g} s; "
                        "is the robot on, and is the baud rate right?")
                if now - sent_at >= self.reply_timeout_s:   # no echo: start over, as ARIA does
                    expected = SYNC0
                    self._send(SYNC0)
                    sent_at = now
                pending.extend(self._packets.feed(self._read()))
            payload = pending.popleft()
            kind = payload[0]
            if kind == expected and (kind == SYNC2 or len(payload) == 1):
                if kind == SYNC2:
                    return decode_sync2(payload)
                expected += 1
                self._send(expected)
                sent_at = self._clock.now()
            elif kind in SIP_TYPES:
                recoveries += 1
                if recoveries > 3:
                    raise P2OSError(f"{self.name}: the robot keeps streaming SIPs after CLOSE")
                log.info("%s: robot still open from an earlier client; closing it, syncing again",
                         self.name)
                self._send(Cmd.CLOSE)
                self._clock.sleep(self.reply_timeout_s)
                self._flush_input()
                pending.clear()
                expected = SYNC0
                self._send(SYNC0)
                sent_at = self._clock.now()
            # anything else (a late echo, a CONFIGpac for the last client) is not for us

    def _run(self) -> None:
        """The reader thread: packets in, PULSE out when the line has been quiet."""
        try:
            while not self._stopping.is_set():
                began = self._clock.now()
                data = self._read()
                watched = min(self._clock.now() - began, READ_TIMEOUT_S)
                # a read's packets are taken as one, and waiters woken once after them, so
                # that a wait judges the newest SIP of a burst, not an older one of it
                with self._cond:
                    for payload in self._packets.feed(data):
                        self._handle(payload)
                    self._watched_s += watched
                    self._cond.notify_all()
                if (self._given_up is None
                        and self._clock.now() - self._last_sent_at >= self.pulse_interval_s):
                    self._send(Cmd.PULSE)
        except ConnectionLost as exc:
            with self._cond:
                self._failure = exc
                self._cond.notify_all()

    def _handle(self, payload: bytes) -> None:
        kind = payload[0]
        try:
            if kind in SIP_TYPES:
                self._take_sip(decode_sip(payload, self._factors))
            elif kind == CONFIG_PAC:
                config = decode_config(payload)
                with self._cond:
                    self._config = config
        except P2OSError as exc:   # a packet with a good checksum but a bad layout
            log.debug("%s: skipped a malformed packet: %s", self.name, exc)

    def _take_sip(self, sip: Sip) -> None:
        now = self._clock.now()
        with self._cond:
            self._sip = sip
            self._sip_seq += 1
            self._heard_at_s = self._watched_s
            if self._tracker is None and sip.motors_enabled:
                # the first SIP after ENABLE comes after SETO too: odometry starts here
                self._tracker = OdometryTracker(self._factors)
            if self._tracker is not None:
                self._pose = self._tracker.update(sip)
            n = len(self._ranges)
            for reading in sip.sonars:
                if reading.index < n:
                    self._ranges[reading.index] = min(reading.range_m, self.geometry.max_range)
                    self._range_seq[reading.index] = self._sip_seq
                    self._range_at[reading.index] = now
            self._stall_seen |= sip.stalled

    def _check_link(self) -> None:
        """ConnectionLost if the reader failed or SIPs stopped coming; call with _cond held."""
        if self._closed:
            raise P2OSError(f"{self.name} is closed")
        if self._thread is None:
            raise P2OSError(f"{self.name} is not connected; call connect() first")
        if self._failure is not None:
            raise ConnectionLost(str(self._failure))
        if self._given_up is not None:
            raise ConnectionLost(f"{self.name}: gave up on the robot after a failed step "
                                 f"({self._given_up!r}); the robot was told to STOP")
        silent = self._watched_s - self._heard_at_s
        if silent > self.sip_timeout_s:
            raise ConnectionLost(f"{self.name}: no SIP from the robot for {silent:.1f} s "
                                 f"(limit {self.sip_timeout_s:g} s)")

    def _drive_for(self, duration_s: float) -> None:
        """Let duration_s pass on the clock, watching the link all along; call with _cond held."""
        deadline = self._clock.now() + duration_s
        while (remaining := deadline - self._clock.now()) > 0:
            self._check_link()
            self._cond.wait(min(remaining, _WAIT_POLL_S))
        self._check_link()

    def _wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> int:
        """Wait until predicate() holds, for timeout_s of the reader's watching the port;
        return the SIP count at that moment."""
        with self._cond:
            deadline = self._watched_s + timeout_s
            while not (self._sip is not None and predicate()):
                self._check_link()
                if self._watched_s >= deadline:
                    raise P2OSError(f"{self.name}: waited {timeout_s:g} s for {what}")
                self._cond.wait(_WAIT_POLL_S)
            return self._sip_seq

    def _wait_for_sonars(self, after_seq: int) -> None:
        def fresh() -> bool:
            return bool(np.all(self._range_seq > after_seq))

        try:
            self._wait(fresh, self.sonar_timeout_s, "a reading from every sonar")
        except P2OSError as exc:
            with self._cond:
                stale = [int(i) for i in np.flatnonzero(self._range_seq <= after_seq)]
            raise P2OSError(f"{exc}; no fresh reading from sonars {stale} of the {self.geometry.name} ring "
                            "(are the sonars on? a robot with fewer sonars than its type: give its "
                            "type, e.g. robot=p3dx-front)") from None


def identify_serial_url(url: str, **kwargs) -> RobotIdentity:
    """The SYNC2 names of the robot a ``serial:`` or ``tcp:`` URL reaches (PioneerRobot.identify:
    a sync, no OPEN), the link closed again. Options as for open_serial_url."""
    return _robot_for_url(url, **kwargs).identify()


def open_serial_url(url: str, **kwargs) -> PioneerRobot:
    """``serial:///dev/ttyUSB0[?baud=9600]`` or ``tcp://HOST[:PORT]`` -> a connected PioneerRobot.

    Both take ``?step_duration_s=S`` (the fixed step's length) and ``?robot=TYPE`` (a robot
    type's name or an ARIA .p file: its geometry and conversion factors; by default those of
    the subclass the robot names). The keyword ``robot`` (a name, a path or a RobotType) does
    the same.

    The serial body is anything ``serial.serial_for_url`` opens (a device path, or a pyserial
    URL such as ``loop://`` or ``spy:///dev/ttyUSB0``); ``tcp://`` maps to pyserial's
    ``socket://``, port 8101 by default. Keyword arguments go to PioneerRobot.
    """
    return _robot_for_url(url, **kwargs).connect()   # on failure, connect() closes the robot and so the port


def _robot_for_url(url: str, **kwargs) -> PioneerRobot:
    """The PioneerRobot a Pioneer URL names, its port open, not yet connected."""
    scheme, rest = split_url(url)
    body, query = split_query(rest)
    body = body[2:] if body.startswith("//") else body
    baud_text = query.pop("baud", "9600")
    step_text = query.pop("step_duration_s", None)
    type_text = query.pop("robot", None)
    if query:
        raise RobotURLError(f"unknown option(s) {', '.join(sorted(query))} in {url!r}; "
                            "a Pioneer URL takes ?baud=N&step_duration_s=S&robot=TYPE")
    if type_text is not None or "robot" in kwargs:
        if type_text is not None and "robot" in kwargs:
            raise RobotURLError(f"{url!r}: robot given both in the URL and as a keyword")
        chosen = kwargs.pop("robot", type_text)
        try:
            kwargs["robot_type"] = chosen if isinstance(chosen, RobotType) else robot_type(chosen)
        except BeliefbotError as exc:
            raise RobotURLError(f"{url!r}: {exc}") from None
    try:
        baud = int(baud_text)
    except ValueError:
        raise RobotURLError(f"baud={baud_text!r} in {url!r} is not a whole number") from None
    if step_text is not None:
        if "step_duration_s" in kwargs:
            raise RobotURLError(f"{url!r}: step_duration_s given both in the URL and as a keyword")
        try:
            kwargs["step_duration_s"] = float(step_text)
        except ValueError:
            raise RobotURLError(f"step_duration_s={step_text!r} in {url!r} is not a number of seconds") from None
    if scheme == "tcp":
        host, colon, port_text = body.rpartition(":")
        if not colon:
            host, port_text = body, str(DEFAULT_TCP_PORT)
        if not host or not port_text.isdigit():
            raise RobotURLError(f"malformed robot URL {url!r}; expected tcp://HOST:PORT")
        port_url = f"socket://{host}:{port_text}"
    elif scheme == "serial":
        if not body:
            raise RobotURLError(f"malformed robot URL {url!r}; "
                                "expected serial:///dev/ttyUSB0[?baud=9600]")
        port_url = body
    else:
        raise RobotURLError(f"{url!r} is not a serial:// or tcp:// URL")
    try:
        port = serial.serial_for_url(port_url, baudrate=baud, timeout=READ_TIMEOUT_S)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise P2OSError(f"cannot open {url}: {exc}") from None
    try:
        return PioneerRobot(port, name=url, **kwargs)
    except BaseException:   # a bad keyword: the robot never took the port, so close it here
        port.close()
        raise
