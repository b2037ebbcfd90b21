"""The emulator's links: a pseudo-terminal that behaves as a serial cable, and a TCP port
with one client at a time, each connection a session (as AMRISim treats its clients).

Both give the P2OS server the same small interface: ``poll`` for what arrived (or that a
client came or went), ``send`` for bytes out, ``close``. They know nothing of the protocol.
"""

from __future__ import annotations

import logging
import os
import socket
import tty
from collections import deque
from contextlib import suppress

from beliefbot.robot.pioneer import DEFAULT_TCP_PORT

from .errors import EmulatorError

log = logging.getLogger("beliefbot.sim.emulator")


class PtyLink:
    """A pseudo-terminal: the emulator holds the master; clients open ``path`` as a serial port.

    The emulator keeps a slave descriptor open too, in raw mode, so the line never hangs up
    between clients, and bytes sent with nobody reading wait in the line (up to the kernel's
    buffer) as on a serial cable; beyond that they are lost.

    ``link_path``: also make this path a symbolic link to the pty (replacing one left there by
    an earlier emulator), removed on close, so that a restarted emulator is found at the same
    path, as a robot on a udev-named serial device is; ``url`` then names it.
    """

    def __init__(self, link_path: str | os.PathLike | None = None):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.link_path = None if link_path is None else os.fspath(link_path)
        if self.link_path is not None:
            self._make_link()
        self._dead_until: float | None = None

    def _make_link(self) -> None:
        """link_path -> the pty, swapped in at once (a new link renamed over any old one)."""
        staging = f"{self.link_path}.{os.getpid()}.new"
        try:
            with suppress(FileNotFoundError):
                os.unlink(staging)
            os.symlink(self.path, staging)
            os.replace(staging, self.link_path)
        except OSError as exc:
            self.close()
            raise EmulatorError(f"cannot link {self.link_path} to the pty {self.path}: {exc.strerror}") from None

    @property
    def url(self) -> str:
        return f"serial://{self.link_path or self.path}"

    def fds(self) -> list[int]:
        return [self._master]

    #: a serial line has no sessions: the robot's state carries over from client to client
    sessions = False

    def poll(self, readable: set[int], now: float) -> list[tuple[str, object]]:
        """What happened on the line: [("data", bytes)] or nothing (see TcpLink.poll)."""
        if self._master not in readable:
            return []
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:   # EIO while no slave is open: nothing to read
            log.debug("emulator: pty read: %s", exc)
            return []
        return [] if self._dead(now) or not data else [("data", data)]

    def write(self, data: bytes, now: float) -> None:
        if self._dead(now):
            return
        try:
            sent = os.write(self._master, data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        if sent < len(data):
            log.debug("emulator: pty full; %d bytes lost", len(data) - sent)

    def hang_up(self, now: float, duration_s: float) -> None:
        """The line goes dead both ways for duration_s (a cable pulled and plugged back)."""
        self._dead_until = now + duration_s

    def _dead(self, now: float) -> bool:
        return self._dead_until is not None and now < self._dead_until

    def close(self) -> None:
        """Close both ends; again is a no-op (by then the numbers may be someone else's)."""
        for fd in (self._master, self._slave):
            if fd >= 0:
                with suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
        # the link goes only if it is still ours (a later emulator may have taken the path)
        if self.link_path is not None:
            with suppress(OSError):
                if os.readlink(self.link_path) == self.path:
                    os.unlink(self.link_path)


class TcpLink:
    """A TCP port with one client at a time, each connection a session (as AMRISim's).

    ``poll`` reports, in order, what the server must act on: ("data", bytes) from the
    client, ("end", why) when it has gone (after all it sent), ("start", peer) when a new one
    takes its place. Everything an old client sent is read before a new connection is taken,
    so its last commands (a CLOSE) are never lost. A connection that comes while a client is
    attached waits ``handover_s`` for the old one to go (the two can cross on the wire), then is
    refused: closed at once, with a log line. A client that has sent nothing for ``idle_s``
    (the robot's watchdog time; it has vanished without a FIN) is dropped and its session ended.
    """

    #: each connection is a session of its own
    sessions = True

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_TCP_PORT, *,
                 handover_s: float = 0.25, idle_s: float = 2.0):
        try:
            self._listener = socket.create_server((host, port))
        except (OSError, OverflowError) as exc:   # OverflowError: a port outside 0-65535
            raise EmulatorError(f"cannot listen on {host}:{port}: {exc}") from None
        self._listener.setblocking(False)
        self.host = host
        self.port = self._listener.getsockname()[1]
        self.handover_s = handover_s
        self.idle_s = idle_s
        self._client: socket.socket | None = None
        self._peer = ""
        self._last_rx_at = 0.0
        self._waiting: deque[tuple[socket.socket, str, float]] = deque()
        self._events: list[tuple[str, object]] = []
        #: sessions started, and connections refused while a client was attached
        self.connections = 0
        self.refused = 0

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    @property
    def attached(self) -> bool:
        return self._client is not None

    def fds(self) -> list[int]:
        return [self._listener.fileno()] + ([self._client.fileno()] if self._client else [])

    def poll(self, readable: set[int], now: float) -> list[tuple[str, object]]:
        self._drain(now)   # first: all the present client sent comes before any new connection
        if self._client is not None and now - self._last_rx_at > self.idle_s:
            self._drop(f"client {self._peer} silent for {self.idle_s:g} s (gone without a FIN?)")
        if self._listener.fileno() in readable:
            self._accept(now)
        while self._waiting:
            sock, peer, since = self._waiting[0]
            if self._client is None:
                self._waiting.popleft()
                self._attach(sock, peer, now)
            elif now - since >= self.handover_s:
                self._waiting.popleft()
                self.refused += 1
                log.info("emulator: refused the connection from %s: client %s is attached "
                         "(one client at a time)", peer, self._peer)
                sock.close()
            else:
                break
        events, self._events = self._events, []
        return events

    def _drain(self, now: float) -> None:
        """Read all the client has sent, up to its end if it has closed."""
        while self._client is not None:
            try:
                data = self._client.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._drop(f"client {self._peer}: {exc}")
                return
            if not data:
                self._drop(f"client {self._peer} went away")
                return
            self._last_rx_at = now
            self._events.append(("data", data))

    def _accept(self, now: float) -> None:
        while True:
            try:
                sock, peer = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.info("emulator: accept failed: %s", exc)
                return
            self._waiting.append((sock, "%s:%d" % peer[:2], now))

    def _attach(self, sock: socket.socket, peer: str, now: float) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client, self._peer, self._last_rx_at = sock, peer, now
        self.connections += 1
        log.info("emulator: client %s connected: a new session", peer)
        self._events.append(("start", peer))

    def _drop(self, why: str) -> None:
        if self._client is None:
            return
        log.info("emulator: %s; session ended", why)
        self._client.close()
        self._client = None
        self._events.append(("end", why))

    def write(self, data: bytes, now: float) -> None:
        if self._client is None:
            return
        try:
            sent = self._client.send(data)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError as exc:
            self._drop(f"client {self._peer}: {exc}")
            return
        if sent < len(data):
            log.debug("emulator: client not reading; %d bytes lost", len(data) - sent)

    def hang_up(self, now: float, duration_s: float) -> None:
        """Close the client's connection (its session ends); it may connect again at once."""
        self._drop("dropping the client's connection")

    def close(self) -> None:
        self._drop("the emulator is stopping")
        for sock, _, _ in self._waiting:
            sock.close()
        self._waiting.clear()
        self._listener.close()


