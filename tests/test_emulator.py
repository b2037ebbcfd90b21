"""The Pioneer emulator: its P2OS server against AMRISim's behaviour in the reference capture,
then end to end with the driver over a real pty and real TCP."""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import logging
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import serial
from numpy.testing import assert_allclose

from fake_pioneer import TURNING_CAPTURE, KinematicBody, eventually, read_capture

from beliefbot.maps import PIONEER_3DX, Pose, load_map, robot_type, wrap_angle
from beliefbot.robot import ConnectionLost, open_robot
from beliefbot.robot.p2os import (
    SUBCLASS_FACTORS, Cmd, OdometryTracker, PacketReader, RobotIdentity, decode_config, decode_sip,
    decode_sync2, encode_command, encode_config, frame, vel2_arg,
)
from beliefbot.robot.pioneer import MotionLimits
from beliefbot.sim import OdometryModel, SimError, SonarModel
from beliefbot.sim.emulator import (
    DEFAULT_IDENTITY, OWN_CONFIG_FIELDS, Emulator, EmulatorError, Faults, P2OSServer, PtyLink,
    TcpLink, default_config, serve,
)
from beliefbot.tools.cli import main

P3DX = SUBCLASS_FACTORS["p3dx"]
CAPTURED = read_capture()


class Wire:
    """Drives a P2OSServer by hand in virtual time and decodes what it sends."""

    def __init__(self, server: P2OSServer, t0: float = 0.0):
        self.server = server
        self.t = t0
        self.reader = PacketReader()
        self.received: list[tuple[float, bytes]] = []
        server.advance(t0)

    def send(self, number: int, arg=None) -> None:
        self.server.receive(encode_command(number, arg), self.t)
        self._collect()

    def run(self, seconds: float, step_s: float = 0.01) -> None:
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = min(end, self.t + step_s)
            self.server.advance(self.t)
            self._collect()

    def _collect(self) -> None:
        for payload in self.reader.feed(self.server.take_output(self.t)):
            self.received.append((self.t, payload))

    def sips(self) -> list[tuple[float, object]]:
        return [(t, decode_sip(p, P3DX)) for t, p in self.received if p[0] in (0x32, 0x33)]

    def open(self) -> None:
        for n in (0, 1, 2, Cmd.OPEN):
            self.send(n)


@pytest.fixture
def wire(rng):
    return Wire(P2OSServer(KinematicBody(), rng=rng))


# --- the server, against AMRISim's answers ---------------------------------------------------


def test_sync_answers_are_laid_out_as_amrisims(wire):
    amrisim = {c.kind: c.raw for c in CAPTURED if c.direction == "S->C" and c.kind in (0, 1, 2)}
    for n in (0, 1, 2):
        wire.send(n)
    assert [p for _, p in wire.received[:2]] == [amrisim[0][3:-2], amrisim[1][3:-2]]
    assert decode_sync2(wire.received[2][1]) == DEFAULT_IDENTITY
    assert DEFAULT_IDENTITY.robot_class == "Pioneer" and DEFAULT_IDENTITY.subclass == "p3dx"
    assert wire.server.status().state == "ready"


def test_named_as_amrisim_the_sync_and_config_answers_are_amrisims_bytes(rng):
    """Every request of both captures gets AMRISim's answer: the SYNC echoes byte for byte,
    and the CONFIGpac too but for the fields that are this emulator's own (OWN_CONFIG_FIELDS:
    name, firmware, top speeds, speed limit), which differ only in value."""
    wire = Wire(P2OSServer(KinematicBody(), rng=rng, name="AMRISim"))
    for capture in (CAPTURED, read_capture(TURNING_CAPTURE)):
        sync = [c.raw for c in capture if c.direction == "S->C" and c.kind in (0, 1, 2)]
        wire.received.clear()
        for n in (0, 1, 2):
            wire.send(n)
        assert [frame(p) for _, p in wire.received] == sync
        wire.send(Cmd.OPEN)
        wire.send(Cmd.CONFIG)
        ours = wire.received[-1][1]
        amrisim = decode_config(next(c.raw for c in capture if c.kind == 0x20)[3:-2])
        mine = decode_config(ours)
        expected = dataclasses.replace(amrisim, **{f: getattr(mine, f) for f in OWN_CONFIG_FIELDS})
        assert ours == encode_config(expected)
        assert [f for f in OWN_CONFIG_FIELDS if getattr(mine, f) != getattr(amrisim, f)] == \
            [f for f in OWN_CONFIG_FIELDS if f != "name"]     # the name is AMRISim's here
        wire.send(Cmd.CLOSE)


@pytest.mark.parametrize("name", ["p3dx", "p3at", "p2dx", "amigo", "p3dx-front"])
def test_the_emulated_robot_follows_its_type(name, rng):
    """SYNC2 names, the CONFIGpac's sonar rings, the SIP's sonar count and units: the type's."""
    kind = robot_type(name)
    body = KinematicBody(width=40.0, height=30.0, start=Pose(20.0, 15.0, 0.0),
                         geometry=kind.geometry, wheel_base_m=kind.track_width_m)
    wire = Wire(P2OSServer(body, rng=rng, robot=kind))
    for n in (0, 1, 2):
        wire.send(n)
    assert decode_sync2(wire.received[2][1]) == RobotIdentity("beliefbot", "Pioneer", kind.subclass)
    wire.send(Cmd.OPEN)
    wire.send(Cmd.CONFIG)
    config = decode_config(wire.received[-1][1])
    assert (config.subclass, config.front_sonar, config.rear_sonar) == \
        (kind.subclass, 1, 1 if kind.n_sonars > 8 else 0)
    wire.send(Cmd.ENABLE, 1)
    wire.send(Cmd.VEL, 100)
    wire.run(2.0)
    factors = SUBCLASS_FACTORS[kind.subclass]
    raw = [p for _, p in wire.received if p[0] in (0x32, 0x33)]
    sips = [decode_sip(p, factors) for p in raw]
    heard = {r.index for s in sips for r in s.sonars}
    assert heard == set(range(kind.n_sonars))
    # 100 mm/s, in the type's units: VelConvFactor mm/s per unit (the amigo's 0.6154)
    wheel_units = int.from_bytes(raw[-1][7:9], "little", signed=True)
    assert wheel_units == round(100 / kind.vel_conv)
    # the position, in DistConvFactor units, is the body's odometry
    x_units = int.from_bytes(raw[-1][1:3], "little")
    assert x_units * kind.dist_conv_mm == pytest.approx(body.odometry().x * 1000,
                                                       abs=kind.dist_conv_mm + 100 * 0.1)


def test_a_body_without_the_types_sonars_is_refused(rng):
    with pytest.raises(EmulatorError, match="a p3dx has 16 sonars; the body has 8"):
        P2OSServer(KinematicBody(geometry=PIONEER_3DX), rng=rng, robot=robot_type("p3dx"))


def test_replaying_arias_requests_gives_amrisims_stream(wire):
    """The capture's client frames, at their times: the emulator answers as AMRISim did."""
    t0 = CAPTURED[0].t
    for c in (c for c in CAPTURED if c.direction == "C->S"):
        wire.run(c.t - t0 - (wire.t - 0.0))
        wire.server.receive(c.raw, wire.t)
        wire._collect()
    wire.run(0.3)
    kinds = [p[0] for _, p in wire.received]
    assert kinds[:4] == [0, 1, 2, 0x20]
    config = decode_config(wire.received[3][1])
    amrisim = decode_config(next(c.raw for c in CAPTURED if c.kind == 0x20)[3:-2])
    present = [f.name for f in dataclasses.fields(config) if getattr(config, f.name) is not None]
    assert present == [f.name for f in dataclasses.fields(amrisim)
                       if getattr(amrisim, f.name) is not None]
    assert (config.robot_class, config.subclass, config.name) == ("Pioneer", "p3dx", "beliefbot")
    sips = wire.sips()
    times = np.array([t for t, _ in sips])
    assert_allclose(np.diff(times), 0.1, atol=0.011)
    # motors off until ENABLE 1 (0.970 s), then on until ENABLE 0 (2.731 s); sonars on throughout
    enabled = [round(t + t0, 2) for t, s in sips if s.motors_enabled]
    assert 0.97 < enabled[0] <= 1.08 and 2.73 < enabled[-1] + 0.1 <= 2.85
    assert all(s.sonars_on for _, s in sips)
    # after VEL 200 at 1.306 s with SETA 300: +30 mm/s every 100 ms up to 200, as AMRISim's wheels
    speeds = np.array([s.left_mps for _, s in sips]) * 1000
    rising = np.diff(speeds)[(speeds[:-1] > 0) & (speeds[:-1] < 170) & (np.diff(speeds) > 0)]
    assert_allclose(rising, 30.0, atol=0.5)
    amrisim_speeds = [decode_sip(c.raw[3:-2], P3DX).left_mps * 1000
                      for c in CAPTURED if c.kind == 0x32]
    assert max(speeds) == max(amrisim_speeds) == 200.0
    # after VEL 0 (2.240 s), SETA -300: down by 30 mm/s per 100 ms (the first SIP catches the
    # slowing part way); ENABLE 0 stops the wheels
    falling = np.diff(speeds)[(np.diff(speeds) < 0) & (speeds[1:] > 0)]
    assert len(falling) >= 4 and -30.5 < falling[0] < 0
    assert_allclose(falling[1:], -30.0, atol=0.5)
    assert wire.server.status().state == "sync0" and not wire.server.status().motors_enabled
    assert wire.server.status().unknown_commands == 1          # command 0x3e (62), ignored


def test_sonars_fire_one_every_40_ms_in_ring_order(wire):
    """A p3dx's two rings fire side by side: sonar k of the front ring with k + 8 of the rear."""
    wire.open()
    wire.run(2.0)
    sips = [s for _, s in wire.sips()]
    indices = [r.index for s in sips for r in s.sonars]
    ticks = len(indices) // 2
    assert indices == [k % 8 + ring for k in range(ticks) for ring in (0, 8)]
    # every SIP (each 0.1 s) carries the sonars fired since the last: 2 or 3 ticks of 40 ms
    assert all(len(s.sonars) in (4, 6) for s in sips)
    assert ticks == math.floor(len(sips) * 0.1 / 0.04 + 1e-9)
    body = wire.server.body
    assert_allclose([r.range_m for r in sips[-1].sonars],
                    [body.fire_sonar(r.index) for r in sips[-1].sonars], atol=0.0005)


def test_motion_commands_limits_and_stops(wire):
    wire.open()
    server = wire.server
    wire.send(Cmd.VEL, 500)
    assert server.status().target == (0.0, 0.0)                # motors are off: ignored
    wire.send(Cmd.ENABLE, 1)
    wire.send(Cmd.SETV, 100)
    wire.send(Cmd.VEL, 500)
    assert server.status().target == (0.1, 0.0)                # SETV caps VEL
    wire.send(Cmd.SETA, 1000)
    wire.run(0.05)
    assert_allclose(server.status().velocity[0], 0.05)         # 1 m/s^2 for 50 ms
    wire.send(Cmd.E_STOP)
    assert server.status().velocity == (0.0, 0.0)              # no deceleration
    wire.send(Cmd.VEL2, vel2_arg(-5, 5))                       # wheels -100 and +100 mm/s
    assert_allclose(server.status().target, (0.0, 100 * 0.0056))
    wire.send(Cmd.SETRV, 10)
    wire.send(Cmd.RVEL, -45)
    assert_allclose(server.status().target[1], -math.radians(10))
    wire.send(Cmd.SETRA, 200)
    wire.send(Cmd.SETRA, -50)
    wire.run(1.0)
    wire.send(Cmd.STOP)
    wire.run(0.1)
    assert_allclose(server.status().velocity[1], -math.radians(10) + math.radians(50) * 0.1)
    wire.send(Cmd.CONFIG)
    config = decode_config(wire.received[-1][1])
    assert (config.trans_vel_max_mm_s, config.trans_accel_mm_s2, config.rot_vel_max_deg_s,
            config.rot_accel_deg_s2, config.rot_decel_deg_s2) == (100, 1000, 10, 200, 50)


def test_watchdog_stops_after_2_s_of_silence_and_commands_resume(wire):
    wire.open()
    wire.send(Cmd.ENABLE, 1)
    wire.send(Cmd.VEL, 200)
    wire.run(1.9)
    assert wire.server.status().target == (0.2, 0.0)
    wire.run(0.2)
    status = wire.server.status()
    assert status.target == (0.0, 0.0) and status.watchdog_stops == 1
    wire.send(Cmd.VEL, 100)
    assert wire.server.status().target == (0.1, 0.0)


def test_commands_before_open_and_out_of_order_syncs_are_ignored(wire):
    wire.send(1)                  # SYNC1 before SYNC0
    wire.send(Cmd.ENABLE, 1)
    assert wire.received == [] and wire.server.status().state == "sync0"
    wire.send(0)
    wire.send(0)                  # a repeated SYNC0 restarts the sync
    wire.send(1)
    wire.send(2)
    assert [p[0] for _, p in wire.received] == [0, 0, 1, 2]
    wire.run(0.5)
    assert wire.sips() == []      # not open yet: no SIPs
    wire.send(Cmd.OPEN)
    wire.run(0.25)
    assert len(wire.sips()) == 2


def test_seto_resets_odometry(wire):
    wire.open()
    wire.send(Cmd.ENABLE, 1)
    wire.send(Cmd.SETA, 2000)
    wire.send(Cmd.VEL, 300)
    wire.run(0.5)
    assert wire.sips()[-1][1].x_raw > 100
    wire.send(Cmd.SETO)
    wire.send(Cmd.E_STOP)
    wire.run(0.2)
    assert wire.sips()[-1][1].x_raw == 0


def run_with_faults(faults: Faults, seed: int) -> tuple[bytes, PacketReader]:
    server = P2OSServer(KinematicBody(), rng=np.random.default_rng(seed), faults=faults)
    w = Wire(server)
    w.open()
    out = bytearray()
    for _ in range(200):
        w.t += 0.01
        server.advance(w.t)
        out += server.take_output(w.t)
    reader = PacketReader()
    reader.feed(bytes(out))
    return bytes(out), reader


def test_faults_are_seeded_and_do_what_they_say():
    clean, clean_reader = run_with_faults(Faults(), 1)
    assert clean_reader.stats.packets == 20 and clean_reader.stats.garbage_bytes == 0
    dropped, _ = run_with_faults(Faults(drop_byte_prob=0.1), 1)
    assert dropped == run_with_faults(Faults(drop_byte_prob=0.1), 1)[0]
    assert dropped != run_with_faults(Faults(drop_byte_prob=0.1), 2)[0]
    assert 0.85 * len(clean) < len(dropped) < 0.95 * len(clean)
    _, corrupt = run_with_faults(Faults(corrupt_checksum_prob=0.5), 3)
    assert 3 <= corrupt.stats.bad_checksums <= 17
    assert corrupt.stats.packets == 20 - corrupt.stats.bad_checksums
    _, paused = run_with_faults(Faults(pause_sips_after_s=0.95), 1)
    assert paused.stats.packets == 9       # the SIPs at 0.1 ... 0.9 s after OPEN, then none
    server = P2OSServer(KinematicBody(), rng=np.random.default_rng(0),
                        faults=Faults(sip_delay_s=0.25))
    w = Wire(server)
    w.open()
    w.run(0.34)
    assert w.sips() == []
    w.run(0.02)
    assert len(w.sips()) == 1


def faulty_output(take_every: int) -> bytes:
    """Two seconds of an open robot's output with both byte faults on, taken every
    ``take_every`` 10 ms ticks."""
    faults = Faults(drop_byte_prob=0.05, corrupt_checksum_prob=0.3)
    server = P2OSServer(KinematicBody(), rng=np.random.default_rng(11), faults=faults)
    w = Wire(server)
    w.open()
    out = bytearray()
    for tick in range(1, 201):
        server.advance(tick * 0.01)
        if tick % take_every == 0:
            out += server.take_output(tick * 0.01)
    return bytes(out + server.take_output(2.0))


def test_a_seed_fixes_the_faults_however_the_output_is_chunked():
    every_tick = faulty_output(1)
    assert faulty_output(7) == faulty_output(50) == every_tick
    reader = PacketReader()
    reader.feed(every_tick)
    assert reader.stats.bad_checksums > 0 and reader.stats.garbage_bytes > 0


@pytest.mark.parametrize("faults, message", [
    ({"drop_byte_prob": 1.5}, "drop_byte_prob=1.5: expected a probability"),
    ({"sip_delay_s": -1.0}, "sip_delay_s=-1.0: expected seconds >= 0"),
])
def test_fault_options_are_checked(faults, message):
    with pytest.raises(EmulatorError, match=message):
        Faults(**faults)


def test_default_config_is_a_p3dx_with_both_rings_and_follows_the_type():
    config = default_config()
    assert (config.subclass, config.front_sonar, config.rear_sonar, config.watchdog_ms) == \
        ("p3dx", 1, 1, 2000)
    assert config.trans_vel_top_mm_s == 2200 and config.rot_vel_top_deg_s == 500
    # robots.md: the amigo's MaxVelocity 1000, MaxRVelocity 300, one ring of 8
    amigo = default_config(robot_type("amigo"), name="a1")
    assert (amigo.robot_class, amigo.subclass, amigo.name) == ("Pioneer", "amigo", "a1")
    assert (amigo.trans_vel_top_mm_s, amigo.rot_vel_top_deg_s, amigo.rear_sonar) == (1000, 300, 0)
    assert (amigo.trans_vel_max_mm_s, amigo.rot_vel_max_deg_s) == (1000, 150)


# --- end to end: the driver, the emulator and the real simulator, over a pty and TCP ----------

FAST_LIMITS = MotionLimits(accel_mps2=2.0, decel_mps2=2.0, rot_accel_radps2=8.0,
                          rot_decel_radps2=8.0)
TUTORIAL = load_map("tutorial")


START = Pose(1.0, 1.5, 0.3)
#: how long the emulator's loop waits on the link between two looks [s] (Emulator's tick_s)
EMULATOR_TICK_S = inspect.signature(Emulator).parameters["tick_s"].default


@contextlib.contextmanager
def serving(link, *, faults: Faults = Faults(), fast: bool = True, seed: int = 0,
            start: Pose = START, sonar: SonarModel = SonarModel.ideal()):
    """A PioneerSim served in real time on ``link``; stopped, and checked, on the way out."""
    rates = {"sip_period_s": 0.05, "sonar_period_s": 0.01} if fast else {}
    emulator = serve(TUTORIAL, link=link, seed=seed, faults=faults, sonar=sonar, start=start,
                     **rates)
    try:
        yield emulator.start()
    finally:
        emulator.stop()
    assert emulator.failure is None and not emulator._thread.is_alive()
    assert emulator.server.body.closed


def test_serve_closes_the_link_it_was_given_when_the_simulator_cannot_start():
    link = TcpLink("127.0.0.1", 0)
    with pytest.raises(SimError, match=r"start \(2.500 m, 1.500 m, .*\) .* inside an obstacle"):
        serve(TUTORIAL, link=link, seed=0, start=Pose(2.5, 1.5, 0.0))   # on the thin wall
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(("127.0.0.1", link.port), timeout=1.0).close()


def test_wait_raises_what_stopped_the_emulator(rng):
    class Seized(KinematicBody):
        def advance(self, dt_s: float) -> None:
            raise RuntimeError("the motors seized")

    with Emulator(P2OSServer(Seized(), rng=rng), TcpLink("127.0.0.1", 0)) as emulator:
        with pytest.raises(EmulatorError, match="the emulator stopped: the motors seized"):
            emulator.wait(10.0)


def remote(host, link: str, *, faults: Faults = Faults(), fast: bool = True, seed: int = 0,
           start: Pose = START, sonar: SonarModel = SonarModel.ideal(), **options):
    """A PioneerSim served in real time on a new ``link`` ("pty" or "tcp") by the emulator
    host, a process of its own (tests/emulator_process.py), as a robot is a machine of its own:
    the tests that drive it end to end then do not share this process with it."""
    rates = {"sip_period_s": 0.05, "sonar_period_s": 0.01} if fast else {}
    return host.serve(link, seed=seed, faults=faults, sonar=sonar, start=start, **rates, **options)


@pytest.fixture(params=["pty", "tcp"])
def live(request, emulator_host):
    with remote(emulator_host, request.param) as emulator:
        yield emulator


def connect(emulator, **options):
    options = {"step_duration_s": 0.2, "limits": FAST_LIMITS, "connect_timeout_s": 3.0, **options}
    return open_robot(emulator.url, **options)


def test_driver_steps_and_reads_what_the_simulator_produces(live):
    with connect(live) as robot:
        assert robot.identity == DEFAULT_IDENTITY
        # the emulator reads commands when its thread runs: on a busy machine a step's VEL and
        # its STOP can reach it together, and that step does not move the body; so the steps
        # go on until the body has both moved and turned, which one round does on a quiet one
        for _ in range(10):
            for forward, rotate in [(0.3, 0.0), (0.0, 1.0), (0.2, -0.5)]:
                robot.step(forward, rotate)
            look = live.look()
            truth, resting, moved = look.odometry, look.resting, look.true_pose
            if (moved.distance_to(START) > 0.05
                    and abs(wrap_angle(moved.theta - START.theta)) > 0.05):
                break
        assert moved.distance_to(START) > 0.05
        assert abs(wrap_angle(moved.theta - START.theta)) > 0.05
        odo = robot.odometry()
        assert_allclose([odo.x, odo.y], [truth.x, truth.y], atol=0.001)
        assert abs(wrap_angle(odo.theta - truth.theta)) < 0.002
        # readings taken at rest are the simulator's own (ideal) sonars there, to the millimetre:
        # all 16 of the p3dx the emulator is, as an ARIA client reads them from AMRISim
        assert robot.geometry == robot_type("p3dx").geometry and resting.shape == (16,)
        assert_allclose(robot.sonar(), resting, atol=0.0006)
        assert robot.config.name == "beliefbot" and robot.link_stats.garbage_bytes == 0
    # close() has sent CLOSE; the emulator's thread obeys it when it next reads the link
    eventually(lambda: live.status().state == "sync0" and not live.status().motors_enabled,
               timeout_s=60.0)


@pytest.mark.parametrize("emulated, asked, n_sonars", [("amigo", None, 8), ("p3dx", "p3dx-front", 8),
                                                      ("p3at", "p3at", 16)])
def test_the_driver_uses_the_types_factors_and_ring_over_tcp(emulated, asked, n_sonars,
                                                             emulator_host):
    """An emulated amigo (VelConvFactor 0.6154, DistConvFactor 0.5083), the lab's front ring
    of an emulated p3dx (?robot=p3dx-front), a p3at named in the URL."""
    emulator = remote(emulator_host, "tcp", odometry=OdometryModel.perfect(), robot=emulated)
    url = emulator.url + (f"?robot={asked}" if asked else "")
    with emulator, open_robot(url, step_duration_s=0.4, limits=FAST_LIMITS) as robot:
        assert robot.geometry.n_sonars == n_sonars == robot.sonar().shape[0]
        for _ in range(5):   # a step whose VEL and STOP reach a busy emulator together is still
            robot.step(0.25, 0.0)
            look = emulator.look()
            truth, resting = look.odometry, look.resting
            if truth.x > 0.05:
                break
        assert truth.x > 0.05
        assert robot.odometry().x == pytest.approx(truth.x, abs=0.001)
        assert_allclose(robot.sonar(), resting[:n_sonars], atol=0.0006)


def test_a_brain_exception_leaves_the_emulated_robot_stopped_and_disabled(live):
    with pytest.raises(ZeroDivisionError):
        with connect(live) as robot:
            robot.step(0.2, 0.0)
            1 / 0
    # close() has sent STOP, ENABLE 0, CLOSE; the emulator's thread obeys them when it next reads
    eventually(lambda: live.status().state == "sync0", timeout_s=60.0)
    status = live.status()
    assert not status.motors_enabled
    assert status.velocity == (0.0, 0.0) and status.target == (0.0, 0.0)
    assert not live.look().moving


def test_a_paused_sip_stream_raises_connection_lost(live):
    with connect(live, sip_timeout_s=0.3) as robot:
        live.pause_sips()
        with pytest.raises(ConnectionLost,
                           match=r"no SIP from the robot for 0\.\d s \(limit 0\.3 s\)"):
            robot.step(0.2, 0.0)
    eventually(lambda: not live.status().motors_enabled)   # close() still reached the robot


def test_a_dropped_connection_raises_connection_lost(live):
    with connect(live, sip_timeout_s=0.3) as robot:
        live.drop_connection()
        # TCP: a read or a write finds the connection gone, or, on a busy machine, the SIPs'
        # silence is noticed first
        expected = ("cannot (read from|write to) the robot|no SIP" if live.kind == "tcp"
                    else "no SIP")
        with pytest.raises(ConnectionLost, match=expected):
            for _ in range(20):
                robot.step(0.0, 0.0)


@pytest.mark.parametrize("kind", ["pty", "tcp"])
def test_a_scheduled_connection_drop_and_the_next_client(kind, emulator_host):
    # a pty's line stays dead for 2 s: four times the driver's SIP timeout, so that the driver
    # has given up, and its CLOSE has been lost on the dead line, long before the line is back
    faults = Faults(drop_connection_after_s=0.5, drop_connection_for_s=2.0)
    with remote(emulator_host, kind, faults=faults) as emulator:
        with connect(emulator, sip_timeout_s=0.5) as robot:
            with pytest.raises(ConnectionLost):
                for _ in range(50):
                    robot.step(0.0, 0.0)
            # the drop comes 0.5 s after OPEN on the emulator's clock, which dates OPEN at its
            # previous look at the link, up to one tick (its select's wait) before the bytes
            # came; the driver's clock starts once its write of OPEN has returned
            assert robot.time_s > 0.5 - EMULATOR_TICK_S
        # on the pty the lost client's CLOSE never arrived; on TCP the drop ended the session
        assert emulator.status().state == ("open" if kind == "pty" else "sync0")
        # TCP takes a new client at once; on the pty the driver repeats its SYNC0 until the
        # line is back, well within the connect timeout
        with connect(emulator, connect_timeout_s=10.0) as robot:
            assert robot.identity == DEFAULT_IDENTITY


CLIENT = textwrap.dedent("""
    import sys, time
    from beliefbot.robot import open_robot
    robot = open_robot(sys.argv[1], step_duration_s=0.1, connect_timeout_s=3.0)
    robot.step(0.1, 0.0)
    print("stepped", flush=True)
    time.sleep(60)
""")


def read_line(process: subprocess.Popen, timeout_s: float = 180.0) -> str:
    """The next line a child process prints; a fresh interpreter loads numpy, numba and
    PyBullet before its first line, which takes a minute on a machine busy with other work,
    hence the generous dead line."""
    ready, _, _ = select.select([process.stdout], [], [], timeout_s)
    assert ready, f"no output within {timeout_s} s"
    return process.stdout.readline().strip()


def test_a_client_killed_without_close_does_not_block_the_next(live):
    child = subprocess.Popen([sys.executable, "-c", CLIENT, live.url], stdout=subprocess.PIPE,
                             text=True)
    try:
        assert read_line(child) == "stepped"
        assert live.status().state == "open"
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=5)
    finally:
        child.kill()
        child.stdout.close()
    if live.kind == "pty":
        assert live.status().state == "open"       # nobody said CLOSE: still open, streaming
    else:                                          # the kernel's FIN ended the session
        eventually(lambda: live.status().sessions_ended == 1, timeout_s=60.0)
    with connect(live) as robot:                   # pty: SIPs answer the SYNC: CLOSE, sync again
        robot.step(0.1, 0.0)
    eventually(lambda: live.status().state == "sync0", timeout_s=60.0)   # CLOSE obeyed


def test_steps_survive_dropped_and_corrupted_bytes_over_tcp(emulator_host):
    faults = Faults(drop_byte_prob=0.001, corrupt_checksum_prob=0.05)
    with remote(emulator_host, "tcp", faults=faults) as emulator:
        with connect(emulator, connect_timeout_s=10.0) as robot:
            # the faults fall on seeded bytes and packets, but how many packets a step spans
            # depends on real time: step (3 times at least) until the reader has rejected some
            for steps in range(1, 41):
                robot.step(0.2, 0.3)
                rejected = robot.link_stats.bad_checksums + robot.link_stats.truncated
                if steps >= 3 and rejected > 0:
                    break
            assert rejected > 0
            truth = emulator.look().odometry
            assert_allclose(list(robot.odometry())[:2], [truth.x, truth.y], atol=0.001)


def test_driving_into_a_wall_reports_a_stall(emulator_host):
    # the tutorial's thin wall runs along x = 2.5 m; the body (radius 0.25 m) touches it at 2.25
    with remote(emulator_host, "tcp", start=Pose(2.05, 1.5, 0.0)) as emulator:
        with connect(emulator, step_duration_s=0.6) as robot:
            for _ in range(5):   # a step whose VEL and STOP reach a busy emulator together is still
                robot.step(0.4, 0.0)
                if robot.stalled:
                    break
            assert robot.stalled
            # sonars 3 and 4, 166 mm ahead of the centre, see the wall 8.5 cm off: below the
            # 0.1 m a sonar can read, so they read 0.1 m
            assert (2.5 - 2.25 - 0.166) / math.cos(math.radians(10)) < PIONEER_3DX.min_range
            assert_allclose(robot.sonar()[3:5], PIONEER_3DX.min_range)
            robot.step(-0.2, 0.0)
            assert not robot.stalled


def test_default_rates_and_noisy_sonars_over_a_pty(emulator_host):
    with remote(emulator_host, "pty", seed=3, sonar=SonarModel(), fast=False) as emulator:
        with connect(emulator, step_duration_s=0.1) as robot:
            robot.step(0.2, 0.0)
            sip = robot.latest_sip
            # the robot rests: each look fires its ring there, from the same pose
            resting = np.mean([emulator.look().resting for _ in range(20)], axis=0)
            assert_allclose(robot.sonar(), resting, atol=4 * SonarModel().sigma_m)
    assert len(sip.sonars) in (4, 6)          # 2 or 3 ticks of both rings


@pytest.mark.parametrize("where, stop", [(["--tcp", "0"], signal.SIGINT),
                                         (["--pty"], signal.SIGTERM)])
def test_beliefbot_emulate_serves_a_driver(where, stop):
    """Served until Ctrl-C or SIGTERM, then stopped cleanly: the stop is said on stdout, the
    port is let go, no traceback, status 0."""
    command = [sys.executable, "-m", "beliefbot.tools.cli", "emulate", *where, "--seed", "3"]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = read_line(server)
        url = re.fullmatch(r"emulating a p3dx \(16 sonars\) in 'tutorial' on (\S+)", line)[1]
        assert url.startswith("tcp://127.0.0.1:" if where[0] == "--tcp" else "serial:///dev/")
        with open_robot(url, step_duration_s=0.2, connect_timeout_s=5.0) as robot:
            for _ in range(5):   # a step whose VEL and STOP reach a busy emulator together is still
                robot.step(0.2, 0.0)
                if robot.odometry().x > 0.01:
                    break
            assert robot.identity.name == "beliefbot" and robot.odometry().x > 0.01
        server.send_signal(stop)
        assert read_line(server, timeout_s=60.0) == f"stopped emulating on {url}"
        if where[0] == "--tcp":
            with pytest.raises(ConnectionRefusedError):
                socket.create_connection(("127.0.0.1", int(url.rsplit(":", 1)[1])),
                                         timeout=5.0).close()
        # the interpreter's own teardown (collecting every module's objects) is CPU work
        # that a busy machine stretches to tens of seconds: a generous dead line
        assert server.wait(timeout=120) == 0
        assert "Traceback" not in server.stderr.read()
    finally:
        server.kill()
        server.stdout.close()
        server.stderr.close()


def test_tcp_port_in_use_is_a_clear_error():
    first = TcpLink("127.0.0.1", 0)
    try:
        with pytest.raises(EmulatorError,
                           match=rf"cannot listen on 127.0.0.1:{first.port}: .*in use"):
            TcpLink("127.0.0.1", first.port)
    finally:
        first.close()


def test_a_tcp_port_out_of_range_is_a_clear_error():
    with pytest.raises(EmulatorError, match=r"cannot listen on 127.0.0.1:99999: .*0-65535"):
        TcpLink("127.0.0.1", 99999)


@pytest.mark.parametrize("port", ["99999", "65536", "-1", "http"])
def test_beliefbot_emulate_refuses_a_bad_port_in_one_line(port, capsys):
    with pytest.raises(SystemExit) as exited:
        main(["emulate", "--tcp", port])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"argument --tcp: '{port}': expected a TCP port, 0 to 65535" in err


def test_stopping_twice_closes_nobody_elses_descriptors(rng):
    link = PtyLink()
    ours = {link._master, link._slave}
    emulator = Emulator(P2OSServer(KinematicBody(), rng=rng), link).start()
    emulator.stop()
    taken = []     # open files until the pty's freed numbers belong to someone else
    try:
        while not ours <= set(taken) and len(taken) < 1000:
            taken.append(os.open(os.devnull, os.O_RDONLY))
        assert ours <= set(taken)
        emulator.stop()
        for fd in taken:
            os.fstat(fd)    # still open
    finally:
        for fd in taken:
            os.close(fd)


def test_pty_is_a_raw_serial_line_both_ways():
    link = PtyLink()
    try:
        assert link.url == f"serial://{link.path}" and link.path.startswith("/dev/")
        every_byte = bytes(range(256))      # CR, ^S, ^C, DEL...: no line discipline in the way
        with serial.serial_for_url(link.path, baudrate=9600, timeout=1.0) as port:
            port.write(every_byte)
            got = b""
            while len(got) < 256 and select.select(link.fds(), [], [], 1.0)[0]:
                got += b"".join(data for _, data in link.poll(set(link.fds()), 0.0))
            assert got == every_byte
            link.write(every_byte, 0.0)
            assert port.read(256) == every_byte
    finally:
        link.close()


# --- TCP: one connection, one session (as AMRISim, reference/pioneer.md) ----------------------


class RawClient:
    """A P2OS client on a real TCP socket, speaking packets by hand: what an ARIA program sends."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.reader = PacketReader()
        self.pending: list[bytes] = []

    def send(self, number: int, arg=None) -> None:
        self.sock.sendall(encode_command(number, arg))

    def next_packet(self, timeout_s: float = 5.0) -> bytes:
        deadline = time.monotonic() + timeout_s
        while not self.pending:
            left = deadline - time.monotonic()
            assert left > 0, "no packet from the emulator in time"
            self.sock.settimeout(left)
            data = self.sock.recv(4096)
            assert data, "the emulator closed the connection"
            self.pending += self.reader.feed(data)
        return self.pending.pop(0)

    def until(self, predicate, timeout_s: float = 5.0) -> bytes:
        """The first packet for which predicate(payload) holds; the others are skipped."""
        deadline = time.monotonic() + timeout_s
        while not predicate(payload := self.next_packet(max(0.01, deadline - time.monotonic()))):
            pass
        return payload

    def sip(self, predicate=lambda s: True, timeout_s: float = 5.0):
        payload = self.until(lambda p: p[0] in (0x32, 0x33) and predicate(decode_sip(p, P3DX)),
                             timeout_s)
        return decode_sip(payload, P3DX)

    def sync_and_open(self) -> None:
        for n in (0, 1, 2):
            self.send(n)
            assert self.next_packet()[0] == n     # each SYNC echoed, nothing before it
        self.send(Cmd.OPEN)

    def closed_by_peer(self, timeout_s: float = 5.0) -> bool:
        """True once the emulator has closed this connection (EOF or reset) within timeout_s."""
        self.sock.settimeout(timeout_s)
        try:
            while self.sock.recv(4096):
                pass
        except ConnectionResetError:
            pass
        except TimeoutError:
            return False
        return True

    def close(self) -> None:
        self.sock.close()


@contextlib.contextmanager
def kinematic_tcp(**server_options):
    """An emulated p3dx over a kinematic body (exact, no physics engine) on a real TCP port."""
    body = KinematicBody(width=40.0, height=30.0, start=Pose(20.0, 15.0, 0.0))
    server = P2OSServer(body, rng=np.random.default_rng(0), **server_options)
    emulator = Emulator(server, TcpLink("127.0.0.1", 0)).start()
    try:
        yield emulator
    finally:
        emulator.stop()
    assert emulator.failure is None


def test_close_then_a_new_connection_within_a_millisecond_syncs_at_once():
    """A race: a CLOSE sent just before the socket closes, and the next client
    connecting at once, many times over. Every CLOSE is obeyed (the server counts four
    commands per session: CONFIG, ENABLE, VEL, CLOSE) and every new client's SYNC0 is echoed."""
    rounds = 40
    with kinematic_tcp() as emulator:
        client = RawClient(emulator.link.port)
        for _ in range(rounds):
            client.sync_and_open()
            client.send(Cmd.CONFIG)
            client.until(lambda p: p[0] == 0x20)       # the robot is open
            client.send(Cmd.ENABLE, 1)
            client.send(Cmd.VEL, 200)
            client.send(Cmd.CLOSE)
            client.close()
            client = RawClient(emulator.link.port)      # at once, no pause
        client.sync_and_open()                          # the last round's SYNCs, echoed too
        client.close()
        eventually(lambda: emulator.status().sessions_ended == rounds + 1)
        status = emulator.status()
        assert status.commands == 4 * rounds and status.state == "sync0"
        assert emulator.link.refused == 0


@pytest.mark.parametrize("with_close", [False, True])
def test_a_dropped_connection_stops_the_robot_within_one_sip_cycle(with_close):
    with kinematic_tcp() as emulator:
        a = RawClient(emulator.link.port)
        a.sync_and_open()
        a.send(Cmd.ENABLE, 1)
        a.send(Cmd.SETA, 2000)
        a.send(Cmd.VEL, 300)
        a.sip(lambda s: s.left_mps >= 0.3)
        with emulator.hold() as body:      # the emulator waits while the client goes
            dropped_at = body.pose
            if with_close:
                a.send(Cmd.CLOSE)
            a.close()
        eventually(lambda: emulator.status().sessions_ended == 1)
        status = emulator.status()
        assert status.target == status.velocity == (0.0, 0.0) and not status.motors_enabled
        with emulator.hold() as body:
            stopped_at = body.pose
        # at 0.3 m/s, one SIP cycle (0.1 s) is 30 mm: the drop was acted on within it
        assert 0.0 <= stopped_at.x - dropped_at.x < 0.3 * 0.1
        # the next session finds it stopped, its motors off, and it stays put
        b = RawClient(emulator.link.port)
        b.sync_and_open()
        first = b.sip()
        assert first.stopped and not first.motors_enabled
        b.send(Cmd.VEL, 300)                             # ignored: the motors are off
        b.sip()
        b.sip()
        with emulator.hold() as body:
            assert body.pose == stopped_at
        b.close()


def test_a_dropped_connection_coasts_as_amrisim_did():
    """reference/pioneer.md: AMRISim coasted about 20 mm after a drop at 200 mm/s; the
    simulator's drive brakes at 1 m/s^2, which is 20 mm from 0.2 m/s."""
    link = TcpLink("127.0.0.1", 0)
    with serving(link, start=Pose(1.0, 1.0, 0.0), fast=False) as emulator:
        a = RawClient(link.port)
        a.sync_and_open()
        a.send(Cmd.ENABLE, 1)
        a.send(Cmd.SETA, 2000)
        a.send(Cmd.VEL, 200)
        a.sip(lambda s: s.left_mps >= 0.2)
        # where the body is when the emulator acts on the drop, which is when its thread
        # next reads the socket: soon on a quiet machine, later on a busy one
        server, told_to_stop_at = emulator.server, []
        end_session = server.end_session

        def ending(why: str, now: float) -> None:
            server.advance(now)
            told_to_stop_at.append(server.body.true_pose())
            end_session(why, now)

        server.end_session = ending
        a.close()
        eventually(lambda: emulator.status().sessions_ended == 1)
        assert emulator.status().velocity == (0.0, 0.0)   # told to stop at once

        def still() -> bool:
            with emulator.hold() as sim:
                return not sim.moving

        eventually(still)
        with emulator.hold() as sim:
            coasted = sim.true_pose().x - told_to_stop_at[0].x
        assert 0.015 < coasted < 0.025, coasted   # 20 mm


def test_a_second_connection_is_refused_while_the_first_keeps_working(caplog):
    caplog.set_level(logging.INFO, logger="beliefbot.sim.emulator")
    with kinematic_tcp() as emulator:
        a = RawClient(emulator.link.port)
        a.sync_and_open()
        a.send(Cmd.ENABLE, 1)
        a.sip(lambda s: s.motors_enabled)
        b = RawClient(emulator.link.port)
        b.send(0)                                       # its SYNC0 is never answered
        assert b.closed_by_peer(timeout_s=5.0)
        assert emulator.link.refused == 1 and emulator.link.connections == 1
        assert any("refused the connection" in r.getMessage() and "one client at a time"
                   in r.getMessage() for r in caplog.records)
        a.send(Cmd.VEL, 250)                            # the first client is still served
        assert a.sip(lambda s: s.left_mps >= 0.25).motors_enabled
        b.close()
        a.close()


def test_a_vanished_client_is_dropped_by_the_watchdog_and_the_port_freed():
    """A client that sends nothing more but never closes (a pulled cable: no FIN)."""
    with kinematic_tcp(watchdog_s=0.5) as emulator:
        a = RawClient(emulator.link.port)
        a.sync_and_open()
        a.send(Cmd.ENABLE, 1)
        a.send(Cmd.VEL, 200)
        a.sip(lambda s: s.left_mps > 0.0)
        assert a.closed_by_peer(timeout_s=5.0)          # ended after 0.5 s of silence
        eventually(lambda: emulator.status().sessions_ended == 1)
        status = emulator.status()
        assert status.state == "sync0" and status.velocity == (0.0, 0.0)
        b = RawClient(emulator.link.port)
        b.sync_and_open()                               # the port serves the next client
        b.close()
        a.close()


def test_a_sessions_odometry_starts_at_zero_while_the_world_pose_carries_on():
    with kinematic_tcp() as emulator:
        start = emulator.server.body.pose
        a = RawClient(emulator.link.port)
        a.sync_and_open()
        a.send(Cmd.ENABLE, 1)
        for sign in (1, -1):
            a.send(Cmd.SETA, sign * 2000)
        a.send(Cmd.VEL, 400)
        a.sip(lambda s: s.x_raw * P3DX.dist_mm > 200.0)   # 0.2 m and more in its odometry
        a.send(Cmd.STOP)
        a.sip(lambda s: s.stopped)
        a.send(Cmd.CLOSE)
        a.close()
        eventually(lambda: emulator.status().sessions_ended == 1)
        with emulator.hold() as body:
            between = body.pose
        assert between.x - start.x > 0.2
        b = RawClient(emulator.link.port)
        b.sync_and_open()
        first = b.sip()
        assert (first.x_raw, first.y_raw, first.theta) == (0, 0, 0.0)
        b.send(Cmd.CONFIG)                               # a fresh robot: the default limits
        assert decode_config(b.until(lambda p: p[0] == 0x20)).trans_accel_mm_s2 == 300
        b.send(Cmd.ENABLE, 1)
        b.send(Cmd.VEL, 400)
        moved = b.sip(lambda s: s.x_raw > 0)
        with emulator.hold() as body:
            # odometry counts from the second session's start; the world pose from the first's
            assert body.pose.x - between.x == pytest.approx(moved.x_raw * P3DX.dist_mm / 1000,
                                                            abs=0.4 * 0.1 + 0.001)
            assert body.pose.x > between.x
        b.close()


# --- the pty: a serial line, whose robot outlives its clients ---------------------------------


def test_over_the_pty_a_second_opener_finds_the_robot_as_the_first_left_it():
    body = KinematicBody(width=40.0, height=30.0, start=Pose(20.0, 15.0, 0.0))
    link = PtyLink()
    with Emulator(P2OSServer(body, rng=np.random.default_rng(0)), link) as emulator:
        with serial.serial_for_url(link.path, baudrate=9600, timeout=0.1) as first:
            for n in (0, 1, 2, Cmd.OPEN):
                first.write(encode_command(n))
            first.write(encode_command(Cmd.ENABLE, 1) + encode_command(Cmd.VEL, 200))
            eventually(lambda: emulator.status().velocity[0] == 0.2)
        # the first opener let go without CLOSE; the robot is still open, driving, streaming
        reader = PacketReader()
        with serial.serial_for_url(link.path, baudrate=9600, timeout=0.1) as second:
            second.reset_input_buffer()
            sips = []
            deadline = time.monotonic() + 30.0
            while len(sips) < 3 and time.monotonic() < deadline:
                sips += [decode_sip(p, P3DX) for p in reader.feed(second.read(4096))
                         if p[0] in (0x32, 0x33)]
        assert len(sips) >= 3, "no SIPs streaming to the second opener"   # a read may bring more
        assert all(s.motors_enabled and s.left_mps == 0.2 for s in sips)
        # its odometry carries on from the first opener's: no new session on a serial line
        assert sips[0].x_raw > 0 and sips[-1].x_raw > sips[0].x_raw
        assert emulator.status().state == "open"


# --- the driver stops the robot itself --------------------------------------------------------


def test_a_step_that_loses_the_sips_stops_the_robot_with_nobody_calling_close(emulator_host):
    """SIPs stop in the middle of a 2 s step. The driver sends STOP and stops its
    PULSE before raising, so the robot stops now and its watchdog trips later, though the
    client never calls close()."""
    with emulator_host.serve("pty", body="kinematic", watchdog_s=1.0) as emulator:
        robot = open_robot(emulator.url, step_duration_s=2.0, connect_timeout_s=5.0)
        try:
            emulator.pause_sips_in(0.5)   # 0.5 s from now on the emulator's clock
            with pytest.raises(ConnectionLost, match="no SIP from the robot"):
                robot.step(0.3, 0.0)
            eventually(lambda: emulator.status().target == (0.0, 0.0), timeout_s=30.0,
                       what="for the STOP sent before the raise")
            # the watchdog trips only after 1 s without a command on the emulator's clock
            eventually(lambda: emulator.status().watchdog_stops == 1, timeout_s=30.0,
                       what="for the robot's watchdog: the driver still sends PULSE")
            commands, tripped_at = emulator.status().commands, emulator.status().time_s
            eventually(lambda: emulator.status().time_s > tripped_at + 3 * robot.pulse_interval_s,
                       timeout_s=30.0)
            assert emulator.status().commands == commands     # and not one PULSE since
            with pytest.raises(ConnectionLost, match="gave up on the robot"):
                robot.step(0.1, 0.0)
        finally:
            robot.close()


# --- heading, y and wheel order: the emulator against AMRISim's turning session ---------------


def test_the_turning_capture_replayed_gives_amrisims_wheels_heading_and_path():
    """reference/p2os-capture-turning.log: the client's frames at their times, into an emulated
    p3dx on the real simulator (no noise, as AMRISim ran); its SIPs against AMRISim's."""
    emulator = serve(load_map("empty"), link=PtyLink(), seed=0, sonar=SonarModel.ideal(),
                     odometry=OdometryModel.perfect(), start=Pose(0.8, 1.0, 0.0))
    try:
        wire = Wire(emulator.server)
        captured = read_capture(TURNING_CAPTURE)
        t0 = captured[0].t
        for c in (c for c in captured if c.direction == "C->S"):
            wire.run(c.t - t0 - wire.t)
            wire.server.receive(c.raw, wire.t)
            wire._collect()
        wire.run(0.5)
        with emulator.hold() as sim:
            assert sim.drive.track_width_m == pytest.approx(2 / 0.0056 / 1000)   # 357 mm
    finally:
        emulator.stop()
    ours = [s for _, s in wire.sips()]
    amrisim = [decode_sip(c.raw[3:-2], P3DX) for c in captured if c.kind == 0x32]

    def cruise(sips):
        return [(round(s.left_mps * 1000), round(s.right_mps * 1000)) for s in sips
                if s.left_mps + s.right_mps >= 2 * 0.148]     # at the commanded 150 mm/s

    # both cruise with the right wheel faster, (87, 212) mm/s: a counter-clockwise turn of
    # (212 - 87) / 2 x DiffConvFactor = 20 deg/s at 149.5 mm/s
    assert set(cruise(amrisim)) == {(87, 212)}
    assert len(cruise(ours)) >= 20 and all(abs(l - 87) <= 1 and abs(r - 212) <= 1
                                           for l, r in cruise(ours))
    for sips in (ours, amrisim):
        moving = [s for s in sips if s.right_mps > 0.2]
        assert all(math.degrees(s.rot_vel_radps) == pytest.approx(20.0, abs=0.15) for s in moving)
        wheels = [math.degrees((s.right_mps - s.left_mps) * 1000 / 2 * P3DX.diff) for s in moving]
        assert wheels == pytest.approx([20.0] * len(wheels), abs=0.4)

    # and ours turns as its wheels say: the heading's rate over the steady turn is the rate
    # ARIA derives from the wheel speeds, (right - left) / 2 x DiffConvFactor (within 1 %)
    tracker = OdometryTracker(P3DX)
    steady = [(t, tracker.update(s), s) for t, s in wire.sips()]
    steady = [(t, p, s) for t, p, s in steady if s.left_mps + s.right_mps >= 2 * 0.148]
    (t0, p0, _), (t1, p1, _) = steady[2], steady[-1]
    wheel_rates = [(s.right_mps - s.left_mps) * 1000 / 2 * P3DX.diff for _, _, s in steady[2:]]
    assert (p1.theta - p0.theta) / (t1 - t0) == pytest.approx(np.mean(wheel_rates), rel=0.01)

    def final_pose(sips):
        tracker = OdometryTracker(P3DX)
        return [tracker.update(s) for s in sips][-1]

    # where both stopped: ARIA printed (347.7 mm, 198.8 mm, 56.0 deg) for AMRISim's; ours
    # ramps the same commands through the simulator's drive, so it ends close by
    theirs, mine = final_pose(amrisim), final_pose(ours)
    assert (theirs.x * 1000, theirs.y * 1000) == pytest.approx((349.7, 200.8), abs=0.05)
    assert mine.y > 0 and mine.theta > 0                  # turned left, to +y, counter-clockwise
    assert mine.x == pytest.approx(theirs.x, abs=0.02) and mine.y == pytest.approx(theirs.y, abs=0.02)
    assert math.degrees(mine.theta) == pytest.approx(math.degrees(theirs.theta), abs=2.0)


def test_beliefbot_emulate_refuses_an_unknown_robot_type_in_one_line(capsys):
    assert main(["emulate", "--robot-type", "p4", "--duration", "0"]) == 2
    err = capsys.readouterr().err
    assert "unknown robot type 'p4'; expected one of amigo, p2dx, p3at, p3dx" in err
    assert err.count("\n") == 1
