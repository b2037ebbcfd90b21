"""``beliefbot run --serve``: a page that shows the brain as it runs, served by aiohttp.

The server runs its own asyncio loop in a thread beside the brain and only reads the brain's
``LiveSlot``; the brain never waits for it. Frames go out as JPEG (quality JPEG_QUALITY: several
times quicker to encode than PNG), encoded here in the server's thread, once
per new frame, rather than in the brain's step. Anything that drives
the robot (stop, kidnap) needs the token printed with the URL, compared in constant time;
looking at the page and its figures does not.

Routes: ``GET /`` the page; ``GET /state`` the LiveState as JSON, with the frame's
world-to-pixel transform; ``GET /frame.jpg`` the latest frame; ``POST /stop`` and
``POST /kidnap`` (JSON ``{"x": m, "y": m, "theta": rad or absent}``), the token in the
``X-Token`` header or a ``token`` query parameter; refused with 403 without it.
"""

from __future__ import annotations

import argparse
import asyncio
import hmac
import json
import secrets
import threading

import cv2
from aiohttp import web

from beliefbot.behaviors.live import LiveError, LiveHook, LiveSlot
from beliefbot.localization.render import PanelTransform
from beliefbot.maps import BeliefbotError, Map

from .live_page import PAGE

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: the frames' JPEG quality (0-100): the belief's colored squares and the titles stay crisp
JPEG_QUALITY = 90
#: seconds to wait for the server's thread to bind or to shut down
_START_TIMEOUT_S = 30.0


class ServeError(BeliefbotError):
    """A live view that cannot be served (a bad --serve address, a port that is taken)."""


def parse_serve(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1, PORT 0 picks a free port.
    An argparse ``type=``: a bad value is a one-line error."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    if not port.isdigit() or not 0 <= int(port) <= 65535 or (sep and not host):
        raise argparse.ArgumentTypeError(
            f"--serve {text!r}: expected [HOST:]PORT, a port in 0..65535 (0: any free port), "
            f"e.g. {DEFAULT_PORT} or 127.0.0.1:{DEFAULT_PORT}")
    return host, int(port)


class LiveServer:
    """Serves ``hook``'s slot at http://host:port/ until closed; ``open`` binds (port 0: a free
    one, ``port`` then says which) and returns once the server listens.

    transform: where world points fall in the frames (render.belief_panel_transform), sent to
    the page so that it maps a click to the map; world: the map, for the page's bounds.
    """

    def __init__(self, hook: LiveHook, slot: LiveSlot, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 transform: PanelTransform, world: Map, token: str | None = None):
        self.hook = hook
        self.slot = slot
        self.host = host
        self.port = port
        self.transform = transform
        self.world = world
        self.token = token or secrets.token_urlsafe(24)
        self._jpeg: tuple[int, bytes] = (0, b"")
        self._jpeg_lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"

    # -- lifetime --------------------------------------------------------------------------

    def open(self) -> LiveServer:
        started = threading.Event()
        failure: list[BaseException] = []

        def serve() -> None:
            loop = asyncio.new_event_loop()
            asyncio.set_event_loop(loop)
            self._loop = loop
            try:
                loop.run_until_complete(self._start())
            except BaseException as exc:
                failure.append(exc)
                started.set()
                loop.close()
                return
            started.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(self._runner.cleanup())
                loop.close()

        self._thread = threading.Thread(target=serve, name="beliefbot-live", daemon=True)
        self._thread.start()
        if not started.wait(_START_TIMEOUT_S):
            raise ServeError(f"--serve {self.host}:{self.port}: the server did not start")
        if failure:
            exc = failure[0]
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise ServeError(f"--serve {self.host}:{self.port}: cannot listen ({reason})")
        return self

    async def _start(self) -> None:
        app = web.Application()
        app.add_routes([web.get("/", self._index), web.get("/state", self._state),
                        web.get("/frame.jpg", self._frame), web.post("/stop", self._stop),
                        web.post("/kidnap", self._kidnap)])
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        try:
            await site.start()
        except BaseException:
            await self._runner.cleanup()
            raise
        self.port = self._runner.addresses[0][1]

    def close(self) -> None:
        """Stop serving and wait for the server's thread to end."""
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(_START_TIMEOUT_S)
        self._thread = None

    def __enter__(self) -> LiveServer:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- handlers ----------------------------------------------------------------------------

    def _authorized(self, request: web.Request) -> bool:
        given = request.headers.get("X-Token") or request.query.get("token") or ""
        return hmac.compare_digest(given.encode("utf-8"), self.token.encode("utf-8"))

    @staticmethod
    def _refused(status: int, message: str) -> web.Response:
        return web.json_response({"error": message}, status=status)

    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(text=PAGE, content_type="text/html", headers={"Cache-Control": "no-store"})

    async def _state(self, request: web.Request) -> web.Response:
        state, _ = self.slot.read()
        body = state.to_dict()
        body.update({"transform": self.transform.to_dict(), "bounds": list(self.world.bounds),
                     "map": self.world.name, "can_kidnap": self.hook.can_kidnap})
        return web.json_response(body, headers={"Cache-Control": "no-store"})

    def _encoded(self) -> tuple[int, bytes] | None:
        state, frame = self.slot.read()
        if frame is None:
            return None
        with self._jpeg_lock:
            if self._jpeg[0] != state.frame_version:
                ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
                if not ok:
                    raise ServeError("OpenCV cannot encode the frame as JPEG")
                self._jpeg = (state.frame_version, data.tobytes())
            return self._jpeg

    async def _frame(self, request: web.Request) -> web.Response:
        encoded = await asyncio.get_running_loop().run_in_executor(None, self._encoded)
        if encoded is None:
            return self._refused(404, "no frame yet: the first update has not been rendered")
        version, data = encoded
        return web.Response(body=data, content_type="image/jpeg",
                            headers={"Cache-Control": "no-store", "X-Frame-Version": str(version)})

    async def _stop(self, request: web.Request) -> web.Response:
        if not self._authorized(request):
            return self._refused(403, "stop needs the token printed with the page's URL")
        return web.json_response({"stopping": True, "step": self.hook.request_stop()})

    async def _kidnap(self, request: web.Request) -> web.Response:
        if not self._authorized(request):
            return self._refused(403, "kidnap needs the token printed with the page's URL")
        try:
            body = await request.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            return self._refused(400, 'kidnap: expected a JSON body {"x": m, "y": m, "theta": rad (optional)}')
        if not isinstance(body, dict) or "x" not in body or "y" not in body:
            return self._refused(400, 'kidnap: expected a JSON body {"x": m, "y": m, "theta": rad (optional)}')
        try:
            self.hook.request_kidnap(body["x"], body["y"], body.get("theta"))
        except LiveError as exc:
            return self._refused(409 if not self.hook.can_kidnap else 400, str(exc))
        return web.json_response({"queued": True}, status=202)
