"""Emulators in a process of their own, above the load, as a robot is a machine of its own.

A Pioneer sends a SIP every 100 ms whatever its client's computer is doing. An emulator needs
CPU time to do so (about an eighth of a core at the tests' rates): on a machine loaded past
that share it starves, whether it runs as a thread of the test process or in a process of its
own at the default priority, its SIPs stop for longer than the driver's silence limit, and a
test fails for a reason no robot has. So the tests that drive the emulator end to end talk to
emulators served by one spawned child process (``EmulatorHost``) that raises its scheduling
priority where it may; the test controls them through a pipe: serve, look at the body, pause
the SIPs, drop the link, stop. The child is spawned (not forked: the test process may have run
numba's OpenMP layer, which is not fork-safe) once per test process, so the interpreter and
PyBullet load once.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import traceback
from dataclasses import dataclass

import numpy as np

from beliefbot.maps import Pose

#: how long a call into the host may take at most [s]: a generous dead line for a loaded
#: machine (the first call waits for the child to import PyBullet), never a verdict on speed
PATIENCE_S = 240.0


@dataclass(frozen=True)
class Look:
    """The emulated body, looked at while its emulator waits: odometry and true pose (Pose,
    metres, radians), the ranges every sonar reads there now (ndarray (n_sonars,), float64
    metres), and whether it is moving."""

    odometry: Pose
    true_pose: Pose
    resting: np.ndarray
    moving: bool


class HostError(RuntimeError):
    """A call into the emulator host failed; the message carries the child's traceback."""


class RemoteEmulator:
    """One emulator in the host process: ``url`` to connect to, and its controls."""

    def __init__(self, host: EmulatorHost, key: int, url: str, kind: str):
        self._host, self._key, self.url, self.kind = host, key, url, kind
        self._stopped = False
        self._stop_lock = threading.Lock()

    def start(self) -> RemoteEmulator:
        """It is served from the start; this returns it, as Emulator.start() does."""
        return self

    def status(self):
        """The emulator's EmulatorStatus, now."""
        return self._host.call("status", self._key)

    def look(self) -> Look:
        """The body while the emulator waits (time goes on and is caught up after)."""
        return self._host.call("look", self._key)

    def pause_sips(self) -> None:
        self._host.call("pause_sips", self._key)

    def pause_sips_in(self, seconds: float) -> None:
        """Stop the SIP stream ``seconds`` from now on the emulator's clock."""
        self._host.call("pause_sips_in", self._key, seconds)

    def drop_connection(self) -> None:
        self._host.call("drop_connection", self._key)

    def stop(self) -> None:
        """Stop it; raise HostError if its thread had stopped on an error, or if it left its
        thread running or its body open."""
        with self._stop_lock:   # once, whichever thread asks first
            if not self._stopped:
                self._stopped = True
                self._host.call("stop", self._key)

    def __enter__(self) -> RemoteEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class EmulatorHost:
    """A spawned child process that serves emulators (sim.emulator.serve, or a P2OSServer over
    the tests' KinematicBody) in threads of its own, controlled through a pipe."""

    def __init__(self):
        context = multiprocessing.get_context("spawn")
        self._conn, child_end = context.Pipe()
        self._process = context.Process(target=_host_main, args=(child_end,),
                                        name="emulator-host", daemon=True)
        self._process.start()
        child_end.close()
        self._lock = threading.Lock()

    def serve(self, link: str = "tcp", **options) -> RemoteEmulator:
        """A started emulator on a new ``link`` ("pty" or "tcp" on 127.0.0.1, a free port).

        ``body="kinematic"`` serves a P2OSServer over tests' KinematicBody (40 m x 30 m, from
        (20, 15, 0)), the other options going to P2OSServer; otherwise the options go to
        sim.emulator.serve (``map``: a built-in world's name, default "tutorial").
        """
        key, url = self.call("serve", link, options)
        return RemoteEmulator(self, key, url, link)

    def call(self, *request):
        with self._lock:
            self._conn.send(request)
            if not self._conn.poll(PATIENCE_S):
                raise HostError(f"the emulator host did not answer {request[0]!r} "
                                f"within {PATIENCE_S:g} s")
            ok, value = self._conn.recv()
        if not ok:
            raise HostError(value)
        return value

    def close(self) -> None:
        with self._lock:
            try:
                self._conn.send(("exit",))
            except OSError:
                pass
            self._conn.close()
        self._process.join(PATIENCE_S)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


# --- the child --------------------------------------------------------------------------------


#: the emulators' scheduling priority (nice): above the load, as a robot's own computer is
#: not shared with its client's work; threads take the nice of the thread that starts them
EMULATOR_NICE = -10


def _host_main(conn) -> None:
    # An emulator needs about an eighth of a core. On a machine loaded beyond that share it
    # starves at the default priority, in a process of its own or not, and its SIPs stop for
    # longer than the driver's silence limit; raised above the load, it sends them on time, as
    # a robot's own computer does. Raising needs root or CAP_SYS_NICE; without, the default.
    try:
        os.setpriority(os.PRIO_PROCESS, 0, EMULATOR_NICE)
    except PermissionError:
        pass
    emulators: dict = {}
    next_key = 0
    while True:
        try:
            request = conn.recv()
        except EOFError:   # the test process is gone
            request = ("exit",)
        op, args = request[0], request[1:]
        if op == "exit":
            for emulator in emulators.values():
                emulator.stop()
            return
        try:
            if op == "serve":
                emulator = _serve(*args)
                emulators[next_key] = emulator.start()
                value = (next_key, emulator.url)
                next_key += 1
            else:
                value = _control(emulators, op, *args)
        except BaseException:
            conn.send((False, traceback.format_exc()))
        else:
            conn.send((True, value))


def _serve(link_kind: str, options: dict):
    from beliefbot.maps import load_map
    from beliefbot.sim.emulator import Emulator, P2OSServer, PtyLink, TcpLink, serve

    link = PtyLink() if link_kind == "pty" else TcpLink("127.0.0.1", 0)
    options = dict(options)
    if options.pop("body", None) == "kinematic":
        from fake_pioneer import KinematicBody

        body = KinematicBody(width=40.0, height=30.0, start=Pose(20.0, 15.0, 0.0))
        seed = options.pop("seed", 0)
        server = P2OSServer(body, rng=np.random.default_rng(seed), **options)
        return Emulator(server, link)
    world = load_map(options.pop("map", "tutorial"))
    return serve(world, link=link, **options)


def _control(emulators: dict, op: str, key: int, *args):
    from beliefbot.sim.emulator import Faults

    emulator = emulators[key]
    if op == "status":
        return emulator.status()
    if op == "look":
        with emulator.hold() as body:
            moving = getattr(body, "moving", None)
            if moving is None:
                v, w = body.velocity()
                moving = bool(v or w)
            resting = (body.fire_sonars() if hasattr(body, "fire_sonars")
                       else np.array([body.fire_sonar(i) for i in range(emulator.server.n_sonars)]))
            return Look(body.odometry(), body.true_pose(), np.asarray(resting, dtype=np.float64),
                        bool(moving))
    if op == "pause_sips":
        return emulator.pause_sips()
    if op == "pause_sips_in":
        (seconds,) = args
        with emulator.hold():
            server = emulator.server
            server.faults = Faults(pause_sips_after_s=server.time_s - server.opened_at + seconds)
        return None
    if op == "drop_connection":
        return emulator.drop_connection()
    if op == "stop":
        del emulators[key]
        emulator.stop()
        if emulator.failure is not None:
            raise RuntimeError(f"the emulator had stopped on an error: {emulator.failure!r}")
        if emulator._thread.is_alive():
            raise RuntimeError("the emulator's thread outlived stop()")
        if emulator.owns_body and not emulator.server.body.closed:
            raise RuntimeError("the emulator's body was left open")
        return None
    raise ValueError(f"unknown request {op!r}")
