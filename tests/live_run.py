"""A real ``beliefbot run --serve`` in a subprocess, for the live view's tests.

The run is long (it never ends by itself within a test); the test stops it. Every wait polls
a condition (a line on stdout, a field of /state) up to a generous deadline, so a busy
machine makes a test slower, never wrong.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

#: seconds allowed for the run to print its URL, render its first frame, end after Stop: a
#: cold numba cache compiles the filter's kernels in the run's first updates
DEADLINE_S = 300.0


class LiveRun:
    """``beliefbot run --serve 127.0.0.1:0 ARGS --out OUT`` with its URL and token."""

    def __init__(self, out: Path, *args: str):
        self.out = out
        self.stderr_path = out.parent / f"{out.name}.stderr"
        self._stderr = open(self.stderr_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "beliefbot.tools.cli", "run", "--serve", "127.0.0.1:0", *args,
             "--out", str(out)], stdout=subprocess.PIPE, stderr=self._stderr, text=True)
        self.lines: queue.SimpleQueue = queue.SimpleQueue()
        self.stdout: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        line = self.wait_line("live view: ")
        self.page_url = line.split("live view: ", 1)[1].strip()
        self.base, _, self.token = self.page_url.partition("/?token=")

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def wait_line(self, prefix: str) -> str:
        """The first (further) stdout line containing ``prefix``."""
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                continue
            if line is None:
                raise AssertionError(f"the run ended before printing {prefix!r}: {self.stdout} "
                                     f"{self.stderr_path.read_text()}")
            self.stdout.append(line)
            if prefix in line:
                return line
        raise AssertionError(f"no {prefix!r} on stdout within {DEADLINE_S} s")

    def request(self, path: str, body: dict | None = None, token: str | None = None, method: str = "GET"):
        """(status, parsed JSON or raw bytes) of a request to the run's server."""
        headers = {"Content-Type": "application/json"}
        if token is not None:
            headers["X-Token"] = token
        data = None if body is None and method == "GET" else json.dumps(body or {}).encode()
        req = urllib.request.Request(self.base + path, data=data, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=60) as response:
                status, raw, kind = response.status, response.read(), response.headers.get_content_type()
        except urllib.error.HTTPError as exc:
            status, raw, kind = exc.code, exc.read(), exc.headers.get_content_type()
        return status, (json.loads(raw) if kind == "application/json" else raw)

    def state(self) -> dict:
        status, body = self.request("/state")
        assert status == 200
        return body

    def wait_state(self, accept, what: str) -> dict:
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"the run ended while waiting for {what}: {self.stderr_path.read_text()}")
            state = self.state()
            if accept(state):
                return state
            time.sleep(0.1)  # polling interval, not a synchronisation: the condition decides
        raise AssertionError(f"no {what} within {DEADLINE_S} s")

    def wait_exit(self) -> int:
        try:
            code = self.proc.wait(timeout=DEADLINE_S)
        finally:
            self._stderr.close()
        # the rest of stdout, up to its end
        while True:
            try:
                line = self.lines.get(timeout=DEADLINE_S)
            except queue.Empty:
                break
            if line is None:
                break
            self.stdout.append(line)
        return code

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._stderr.close()
