"""PioneerRobot in virtual time: against a replay of AMRISim's answers from the reference
capture, and against the emulator's P2OS server over a kinematic body."""

from __future__ import annotations

import gc
import math
import os
import signal
import socket
import threading
import tty
from collections import deque
from types import SimpleNamespace

import numpy as np
import pytest
import serial
from numpy.testing import assert_allclose

from fake_pioneer import KinematicBody, ServerPort, VirtualClock, eventually, read_capture

from beliefbot.maps import Pose, robot_type
from beliefbot.robot import ConnectionLost, RobotURLError, open_robot
from beliefbot.robot.errors import NotSupported
from beliefbot.robot.p2os import (
    Cmd, P2OSError, PacketReader, RobotIdentity, decode_command, encode_command,
    encode_sync2, frame,
)
from beliefbot.robot.pioneer import MotionLimits, PioneerRobot
from beliefbot.sim.emulator import Faults, P2OSServer

FROM_ROBOT = [c for c in read_capture() if c.direction == "S->C"]
CAPTURE_SIPS = [c.raw for c in FROM_ROBOT if c.kind == 0x32]
CAPTURE_SYNC = {c.kind: c.raw for c in FROM_ROBOT if c.kind in (0, 1, 2)}
CAPTURE_CONFIG = next(c.raw for c in FROM_ROBOT if c.kind == 0x20)

STOP, ENABLE_OFF, CLOSE = (encode_command(Cmd.STOP), encode_command(Cmd.ENABLE, 0),
                          encode_command(Cmd.CLOSE))


class CaptureRobot:
    """Answers as AMRISim did in the capture: its sync echoes and CONFIGpac, then its SIPs,
    one every 0.1 s after OPEN, until they run out. Records every command with its state."""

    def __init__(self, *, open_already: bool = False, sips=CAPTURE_SIPS,
                 sync2: bytes | None = None):
        self._sips = list(sips)
        self._sync2 = sync2 or CAPTURE_SYNC[2]
        self.state = "sync0"
        self.commands: list[tuple[str, int, object]] = []
        self._reader = PacketReader()
        self._out = bytearray()
        self._stream: deque[bytes] = deque()
        self._next_at: float | None = None
        if open_already:
            self._open()

    def _open(self) -> None:
        self.state = "open"
        self._stream = deque(self._sips)
        self._next_at = None

    def receive(self, data: bytes, now: float) -> None:
        self.advance(now)
        for payload in self._reader.feed(data):
            c = decode_command(payload)
            self.commands.append((self.state, c.number, c.arg))
            if self.state == "open":
                if c.number == Cmd.CLOSE:
                    self.state, self._stream = "sync0", deque()
                elif c.number == Cmd.CONFIG:
                    self._out += CAPTURE_CONFIG
            elif c.number == 0:
                self.state, self._out = "sync1", self._out + CAPTURE_SYNC[0]
            elif (self.state, c.number) == ("sync1", 1):
                self.state, self._out = "sync2", self._out + CAPTURE_SYNC[1]
            elif (self.state, c.number) == ("sync2", 2):
                self.state, self._out = "ready", self._out + self._sync2
            elif (self.state, c.number) == ("ready", Cmd.OPEN):
                self._open()

    def advance(self, now: float) -> None:
        if self.state != "open":
            return
        if self._next_at is None:
            self._next_at = now + 0.1
        while self._stream and self._next_at <= now:
            self._out += self._stream.popleft()
            self._next_at += 0.1

    def take_output(self, now: float) -> bytes:
        self.advance(now)
        out, self._out = bytes(self._out), bytearray()
        return out


class Silent:
    """A port's far end that never answers."""

    def receive(self, data, now):
        pass

    def advance(self, now):
        pass

    def take_output(self, now):
        return b""


def rig(far_end, **robot_options):
    clock = VirtualClock()
    port = ServerPort(far_end, clock)
    robot = PioneerRobot(port, name="test", clock=clock, **robot_options)
    return SimpleNamespace(clock=clock, port=port, robot=robot, far=far_end)


@pytest.fixture
def emulated(rng):
    """A driver (not yet connected) on the emulator's server over a kinematic body."""
    body = KinematicBody()
    server = P2OSServer(body, rng=rng)
    limits = MotionLimits(accel_mps2=1.0, decel_mps2=1.0, rot_accel_radps2=3.0,
                          rot_decel_radps2=3.0)
    r = rig(server, step_duration_s=1.0, limits=limits)
    r.body, r.server = body, server
    yield r
    r.robot.close()


# --- against AMRISim's recorded answers -----------------------------------------------------


def test_connects_to_amrisim_as_the_capture_answers():
    r = rig(CaptureRobot(), sip_timeout_s=100.0)
    with r.robot.connect() as robot:
        assert robot.identity == RobotIdentity("AMRISim", "Pioneer", "p3dx")
        sent = [(number, arg) for _, number, arg in r.far.commands]
        assert sent[:10] == [(0, None), (1, None), (2, None), (Cmd.OPEN, None), (Cmd.CONFIG, None),
                             (Cmd.SETO, None), (Cmd.ENABLE, 1), (Cmd.SONAR, 1)] + sent[8:10]
        eventually(lambda: robot.latest_sip is not None and robot.latest_sip.x_raw == 0x198)
        eventually(lambda: robot.link_stats.packets == 3 + 1 + len(CAPTURE_SIPS))
        # the capture's last SIP (2.907 s), read by hand: all 16 sonars of the p3dx it names, in mm
        assert robot.geometry == robot_type("p3dx").geometry
        assert_allclose(robot.sonar(), [2.419, 5.0, 2.225, 0.400, 0.448, 0.810, 0.470, 0.474,
                                        0.928, 2.406, 4.523, 4.825, 5.0, 3.729, 4.358, 2.311])
        # odometry starts at the first SIP with the motors on (x 0) and ends at x 0x0198
        assert robot.odometry() == Pose(0x198 * 0.485e-3, 0.0, 0.0)
        assert robot.config.name == "AMRISim" and robot.config.trans_vel_max_mm_s == 3000
        assert robot.link_stats.garbage_bytes == 0
    assert [(state, number) for state, number, _ in r.far.commands[-3:]] == \
        [("open", Cmd.STOP), ("open", Cmd.ENABLE), ("open", Cmd.CLOSE)]
    assert r.far.state == "sync0" and not r.port.is_open


def test_connection_lost_once_the_stream_runs_out():
    r = rig(CaptureRobot())
    with r.robot.connect() as robot:
        eventually(lambda: robot.latest_sip.x_raw == 0x198)
        # sonar() raises once the SIPs have stopped for 1 s
        with pytest.raises(ConnectionLost,
                           match=r"test: no SIP from the robot for 1\.\d s \(limit 1 s\)"):
            eventually(lambda: robot.sonar() is None)


def test_recovers_a_robot_left_open_by_an_earlier_client():
    r = rig(CaptureRobot(open_already=True))
    with r.robot.connect() as robot:
        assert robot.identity.name == "AMRISim"
    seen = [(state, number) for state, number, _ in r.far.commands]
    # SYNC0 is a PULSE to an open robot, which answers with SIPs: CLOSE, then sync afresh
    assert seen[:6] == [("open", 0), ("open", Cmd.CLOSE), ("sync0", 0), ("sync1", 1), ("sync2", 2),
                        ("ready", Cmd.OPEN)]


def test_motors_that_never_enable_fail_the_connect_clearly():
    motors_off = [raw for raw in CAPTURE_SIPS if raw[19] & 1 == 0] * 30
    r = rig(CaptureRobot(sips=motors_off))
    with pytest.raises(P2OSError,
                       match=r"waited 5 s for a SIP with the motors enabled \(is the motor"):
        r.robot.connect()
    assert not r.port.is_open
    assert [n for _, n, _ in r.far.commands[-3:]] == [Cmd.STOP, Cmd.ENABLE, Cmd.CLOSE]


def test_unknown_subclass_needs_a_robot_type():
    other = frame(encode_sync2(RobotIdentity("r1", "Pioneer", "p3at-sh")))
    r = rig(CaptureRobot(sync2=other))
    with pytest.raises(P2OSError, match="subclass 'p3at-sh' has no known conversion factors"):
        r.robot.connect()
    r = rig(CaptureRobot(sync2=other), robot_type=robot_type("p3dx"))
    with r.robot.connect() as robot:
        assert robot.identity.subclass == "p3at-sh" and robot.geometry.n_sonars == 16


def test_no_answer_fails_after_the_connect_timeout():
    r = rig(Silent())
    with pytest.raises(P2OSError, match=r"no answer to SYNC0 within 5 s; "
                                        r"is the robot on, and is the baud rate right\?"):
        r.robot.connect()
    # SYNC0 was sent again every reply_timeout_s (0.5 s), as ARIA does
    assert 9 <= len(r.port.frames()) <= 11 and set(r.port.frames()) == {encode_command(0)}
    assert not r.port.is_open


# --- against the emulator's server over a kinematic body ----------------------------------------


def test_step_drives_stops_and_refreshes_every_sonar(emulated):
    robot = emulated.robot.connect()
    before = len(emulated.port.frames())
    robot.step(0.3, 0.0)
    step_frames = emulated.port.frames()[before:]
    # every reading arrived after the STOP went out (times on the robot's time_s clock)
    clock_at_open = emulated.clock.now() - robot.time_s
    stop_at = next(t for t, data in emulated.port.written if data == STOP) - clock_at_open
    assert np.all(robot.sonar_times() > stop_at) and np.all(robot.sonar_times() <= robot.time_s)
    assert step_frames[:2] == [encode_command(Cmd.VEL, 300), encode_command(Cmd.RVEL, 0)]
    assert step_frames.count(STOP) == 1
    body = emulated.body
    assert body.pose.x > 1.0 + 0.2 and emulated.server.status().velocity == (0.0, 0.0)
    # exact kinematics: odometry to the 0.485 mm unit, and sonars at the resting pose to the mm;
    # a reading taken while the robot still moved would be centimetres off
    odo = robot.odometry()
    assert_allclose([odo.x, odo.y, odo.theta], list(body.odometry()), atol=0.0005)
    resting = KinematicBody(start=body.pose).fire_sonars()
    assert_allclose(robot.sonar(), resting, atol=0.0006)
    assert not robot.stalled


def test_rotation_step_and_odometry_across_steps(emulated):
    robot = emulated.robot.connect()
    robot.step(0.0, 0.5)
    assert encode_command(Cmd.RVEL, 29) in emulated.port.frames()     # 0.5 rad/s = 28.6 deg/s
    robot.step(0.2, 0.0)
    odo, truth = robot.odometry(), emulated.body.odometry()
    assert truth.theta > 0.3
    assert_allclose([odo.x, odo.y], [truth.x, truth.y], atol=0.001)
    assert_allclose(odo.theta, truth.theta, atol=0.002)
    assert robot.time_s > 2.0


def test_stall_is_reported_for_the_blocked_step_only(rng):
    body = KinematicBody(start=Pose(3.65, 1.5, 0.0))   # 0.1 m from touching the east wall
    r = rig(P2OSServer(body, rng=rng), step_duration_s=1.0)
    with r.robot.connect() as robot:
        robot.step(0.3, 0.0)
        assert robot.stalled
        robot.step(-0.2, 0.0)
        assert not robot.stalled


def test_keepalive_pulses_when_the_brain_is_quiet(emulated):
    emulated.robot.connect()
    start = emulated.clock.now()
    # time passes as the reader waits on the port
    eventually(lambda: emulated.clock.now() > start + 5.0)
    times = [t for t, _ in emulated.port.written if t >= start - 1.0]
    assert max(np.diff(times)) <= 0.5 + 0.05     # the pulse interval, plus one read timeout
    assert emulated.port.frames()[-1] == encode_command(Cmd.PULSE)
    assert emulated.server.status().watchdog_stops == 0


def test_paused_sips_raise_connection_lost_and_close_still_stops(emulated):
    with emulated.robot.connect() as robot:
        emulated.server.pause_sips()
        with pytest.raises(ConnectionLost, match="no SIP from the robot"):
            robot.step(0.3, 0.0)
        with pytest.raises(ConnectionLost):
            robot.odometry()
    status = emulated.server.status()
    assert status.state == "sync0" and not status.motors_enabled and status.velocity == (0.0, 0.0)


def test_a_step_cut_off_by_lost_sips_sends_stop_and_no_more_pulse(rng):
    """The SIPs stop 0.5 s into a 2 s step. Before raising, the driver sends STOP,
    and from then on nothing (no PULSE), so the robot's watchdog stops it if the STOP is lost;
    nobody calls close() until the end."""
    server = P2OSServer(KinematicBody(), rng=rng)
    r = rig(server, step_duration_s=2.0)
    robot = r.robot.connect()
    try:
        server.faults = Faults(pause_sips_after_s=server.time_s - server.opened_at + 0.5)
        with pytest.raises(ConnectionLost, match="no SIP from the robot"):
            robot.step(0.3, 0.0)
        failed_at = r.clock.now()
        assert r.port.frames()[-1] == STOP and server.status().target == (0.0, 0.0)
        sent = len(r.port.written)
        eventually(lambda: r.clock.now() > failed_at + 3 * robot.pulse_interval_s)
        assert len(r.port.written) == sent        # not one PULSE since
        with pytest.raises(ConnectionLost, match="gave up on the robot"):
            robot.step(0.1, 0.0)
    finally:
        robot.close()
    assert r.port.frames()[-3:] == [STOP, ENABLE_OFF, CLOSE]


def test_a_brain_exception_leaves_the_robot_stopped_disabled_and_closed(emulated):
    with pytest.raises(RuntimeError, match="brain"):
        with emulated.robot.connect() as robot:
            robot.step(0.2, 0.0)
            raise RuntimeError("brain")
    assert emulated.port.frames()[-3:] == [STOP, ENABLE_OFF, CLOSE]
    status = emulated.server.status()
    assert status.state == "sync0" and not status.motors_enabled and status.velocity == (0.0, 0.0)
    assert not emulated.port.is_open and not emulated.robot._thread.is_alive()


class CtrlCClock(VirtualClock):
    """Virtual time in which Ctrl-C is pressed at ``at`` [s]: the first time the main thread
    reads the clock from then on, the real SIGINT goes to this process and the interpreter's
    own handler raises KeyboardInterrupt there. ``signal.raise_signal`` runs the handler
    before it returns, so the exception lands at that call and nowhere else (not in the
    reader thread's moment, not after the test in pytest's own code)."""

    def __init__(self):
        super().__init__()
        self.at = math.inf

    def now(self) -> float:
        t = super().now()
        if t >= self.at and threading.current_thread() is threading.main_thread():
            self.at = math.inf
            signal.raise_signal(signal.SIGINT)
        return t


@pytest.fixture
def ctrl_c_raises():
    """SIGINT handled by the interpreter's own handler (KeyboardInterrupt), as in a terminal;
    a process started in the background (``cmd &`` in a script) inherits SIGINT ignored."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_ctrl_c_while_moving_stops_the_robot(rng, ctrl_c_raises):
    """Ctrl-C 0.4 s into a 1 s step: the step's failure handler sends STOP before the
    exception leaves step(), and close() then sends its own STOP, ENABLE 0, CLOSE."""
    clock = CtrlCClock()
    server = P2OSServer(KinematicBody(), rng=rng)
    port = ServerPort(server, clock)
    with pytest.raises(KeyboardInterrupt):
        with PioneerRobot(port, clock=clock, step_duration_s=1.0).connect() as robot:
            clock.at = clock.now() + 0.4
            robot.step(0.3, 0.0)
    frames = port.frames()
    assert frames[-4:] == [STOP, STOP, ENABLE_OFF, CLOSE]
    # the first of the two STOPs is the failure handler's, sent mid-step
    vel_at = next(t for t, data in port.written if data.startswith(encode_command(Cmd.VEL, 300)))
    stops_at = [t for t, data in port.written if data.startswith(STOP)]
    assert vel_at + 0.4 <= stops_at[0] < vel_at + 1.0 and len(stops_at) == 2
    status = server.status()
    assert status.target == (0.0, 0.0) and status.velocity == (0.0, 0.0)
    assert not status.motors_enabled


class Runaway(KinematicBody):
    """A body whose wheel encoders keep counting 50 mm/s whatever it is told."""

    def wheel_velocities(self) -> tuple[float, float]:
        return 0.05, 0.05


class FailingVelWrite(ServerPort):
    """A port whose write of a VEL frame fails with an I/O error; other writes go through."""

    def write(self, data):
        if data.startswith(bytes(encode_command(Cmd.VEL, 300)[:4])):
            raise serial.SerialException("write failed: [Errno 5] Input/output error")
        return super().write(data)


def failing_step_rig(rng, case):
    """A connected driver (2 s settle and sonar timeouts, 1 s steps) and the fault of ``case``."""
    body = Runaway() if case == "settle" else KinematicBody()
    server = P2OSServer(body, rng=rng)
    clock = VirtualClock()
    port = (FailingVelWrite if case == "vel write" else ServerPort)(server, clock)
    robot = PioneerRobot(port, name="test", clock=clock, step_duration_s=1.0,
                         settle_timeout_s=2.0, sonar_timeout_s=2.0, sip_timeout_s=100.0)
    robot.connect()
    if case == "sonar":
        port.inject(encode_command(Cmd.SONAR, 0))   # the robot's sonars go quiet
    return SimpleNamespace(clock=clock, port=port, robot=robot, server=server)


@pytest.mark.parametrize("case, error, match", [
    ("settle", P2OSError, r"waited 2 s for a SIP saying the robot had stopped"),
    ("sonar", P2OSError, r"waited 2 s for a reading from every sonar; no fresh reading from "
                         r"sonars \[0, 1, .*15\]"),
    ("vel write", ConnectionLost, r"test: cannot write to the robot \(write failed"),
])
def test_a_step_that_fails_sends_stop_and_no_more_pulse(rng, case, error, match):
    """A step that fails inside (the robot never settles, the sonars never answer, the VEL
    write fails) sends STOP before raising and no PULSE after, so that the robot's watchdog
    stops it even if that STOP is lost; nobody calls close() until the end."""
    r = failing_step_rig(rng, case)
    try:
        before = len(r.port.frames())
        with pytest.raises(error, match=match):
            r.robot.step(0.3, 0.0)
        failed_at, sent = r.clock.now(), len(r.port.written)
        frames = r.port.frames()[before:]
        assert frames[-1:] == [STOP] and r.server.status().target == (0.0, 0.0)
        # the step's own STOP, where it got that far, then the failure's
        assert frames.count(STOP) == (1 if case == "vel write" else 2)
        eventually(lambda: r.clock.now() > failed_at + 4 * r.robot.pulse_interval_s)
        assert len(r.port.written) == sent        # not one PULSE since
        with pytest.raises(ConnectionLost, match="gave up on the robot"):
            r.robot.step(0.1, 0.0)
    finally:
        r.robot.close()
    assert r.port.frames()[-3:] == [STOP, ENABLE_OFF, CLOSE]


def test_read_failure_is_connection_lost(emulated):
    robot = emulated.robot.connect()
    emulated.port.read_error = serial.SerialException(
        "device reports readiness to read but returned no data")
    with pytest.raises(ConnectionLost, match="cannot read from the robot"):
        eventually(lambda: robot.sonar() is None)


def test_survives_dropped_bytes_and_bad_checksums(rng):
    body = KinematicBody()
    faults = Faults(drop_byte_prob=0.002, corrupt_checksum_prob=0.05)
    server = P2OSServer(body, rng=rng, faults=faults)
    r = rig(server, step_duration_s=0.5)
    with r.robot.connect() as robot:
        for _ in range(3):
            robot.step(0.2, 0.1)
        stats = robot.link_stats
        assert stats.bad_checksums + stats.truncated > 0 and stats.packets > 20
        assert_allclose(list(robot.odometry())[:2], list(body.odometry())[:2], atol=0.001)


def test_physical_robot_has_no_truth():
    with pytest.raises(NotSupported, match="PioneerRobot does not know its true pose"):
        PioneerRobot(None).true_pose()
    with pytest.raises(NotSupported, match="cannot be kidnapped"):
        PioneerRobot(None).kidnap(Pose(0, 0, 0))


def test_calls_before_connect_and_after_close_say_so(emulated):
    with pytest.raises(P2OSError, match="not connected; call connect"):
        emulated.robot.sonar()
    emulated.robot.connect().close()
    with pytest.raises(P2OSError, match="test is closed"):
        emulated.robot.step(0.1, 0.0)
    with pytest.raises(P2OSError, match="speeds must be finite"):
        PioneerRobot(None).step(float("nan"), 0.0)


def test_limits_go_out_as_aria_sends_them():
    limits = MotionLimits(max_vel_mps=3.0, accel_mps2=0.3, decel_mps2=0.3,
                          max_rot_vel_radps=np.radians(150), rot_accel_radps2=np.radians(100),
                          rot_decel_radps2=np.radians(100))
    # the capture's SETV 3000, SETA 300, SETA -300, SETRV 150, SETRA 100, SETRA -100
    assert limits.commands() == [(Cmd.SETV, 3000), (Cmd.SETA, 300), (Cmd.SETA, -300),
                                 (Cmd.SETRV, 150), (Cmd.SETRA, 100), (Cmd.SETRA, -100)]
    with pytest.raises(P2OSError, match="motion limit -1.0 must be a positive number"):
        MotionLimits(accel_mps2=-1.0).commands()


# --- URLs ----------------------------------------------------------------------------------------


def test_serial_url_reaches_pyserial():
    # loop:// echoes our own SYNCs back; the SYNC2 "reply" names no subclass
    with pytest.raises(P2OSError, match="robot subclass '' has no known conversion factors"):
        open_robot("serial://loop://", connect_timeout_s=1.0)
    with pytest.raises(P2OSError, match="cannot open serial:///dev/no-such-port"):
        open_robot("serial:///dev/no-such-port?baud=115200")


def test_tcp_url_maps_to_socket():
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]
    with pytest.raises(P2OSError, match=rf"cannot open tcp://127.0.0.1:{port}: .*refused"):
        open_robot(f"tcp://127.0.0.1:{port}")


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("kwargs, error", [
    ({"step_duration_s": -1}, "step_duration_s must be a positive number"),   # refused at once
    ({"colour": "red"}, "unexpected keyword argument 'colour'"),
    ({"connect_timeout_s": 0.2}, "no answer to SYNC0 within 0.2 s"),           # nobody answers
])
def test_a_failed_open_does_not_leak_the_port(kwargs, error):
    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        path = os.ttyname(slave)
        gc.collect()   # ports other tests let go of close now, not in the middle of the count
        before = open_fds()
        kept = []   # the tracebacks keep every local alive: garbage collection closes nothing
        for _ in range(3):
            with pytest.raises((P2OSError, TypeError), match=error) as caught:
                open_robot(f"serial://{path}", **kwargs)
            kept.append(caught)
        assert open_fds() == before
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("url, message", [
    ("serial:///dev/ttyUSB0?baud=fast", "baud='fast'.*is not a whole number"),
    ("serial:///dev/ttyUSB0?speed=9600", "unknown option.*speed.*takes \\?baud=N"),
    ("tcp://:8101", "expected tcp://HOST:PORT"),
    ("tcp://host:port", "expected tcp://HOST:PORT"),
])
def test_bad_pioneer_urls(url, message):
    with pytest.raises(RobotURLError, match=message):
        open_robot(url)


def test_reader_thread_is_the_only_thread_and_only_after_connect(emulated):
    before = threading.active_count()
    robot = PioneerRobot(ServerPort(Silent(), VirtualClock()))
    assert threading.active_count() == before and robot._thread is None
    emulated.robot.connect()
    assert threading.active_count() == before + 1
    emulated.robot.close()
    assert threading.active_count() == before
