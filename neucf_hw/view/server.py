"""The live view's web server: one page, its static assets, a WebSocket of ticks and a few actions.

Starlette app served by uvicorn on its own thread (and event loop), so nothing here runs on the
control loop's thread. Each open page gets its own hub reader and sends at most ``tick_hz``
messages a second (camera frames at most ``frame_hz``); a page that reads slowly makes its own
sender wait and skip to the newest values, never the publisher. Closing the page detaches its
reader at once.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..camera.calibration import BALL_DIAMETER_CM
from .actions import SceneActions, StopAction
from .auth import ViewGuard, is_loopback
from .frames import frame_data_url
from .hub import Hub
from .observer import FRAME
from .ticks import HISTORY_MAX_COLUMNS, PATH_MAX_POINTS, TickBuilder

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).resolve().parent / "static"
DEFAULT_PORT = 8765


@dataclass(frozen=True)
class ViewSettings:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0: any free port
    token: Optional[str] = None  # required when host is not loopback
    tick_hz: float = 20.0
    frame_hz: float = 6.0
    scene_hz: float = 4.0

    def validate(self) -> None:
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"serving the view on {self.host} (not loopback) needs a token")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"view port {self.port} is not in 0..65535")
        for name in ("tick_hz", "frame_hz", "scene_hz"):
            if not 0 < getattr(self, name) <= 100:
                raise ValueError(f"{name} {getattr(self, name)} must be in (0, 100]")


@dataclass
class ViewControls:
    """What the page may act on, given by whoever runs the view."""

    stop: Optional[StopAction] = None
    scene: Optional[SceneActions] = None
    table_size_cm: tuple[float, float] = (52.0, 47.0)
    arm_base_cm: tuple[float, float] = (26.0, -8.5)
    info: dict = field(default_factory=dict)  # shown on the page: world, addresses


def create_app(hub: Hub, controls: ViewControls, settings: ViewSettings) -> Any:
    hello = {"type": "hello", "table_cm": list(controls.table_size_cm), "base_cm": list(controls.arm_base_cm),
             "scene": controls.scene is not None, "stop": controls.stop is not None, "info": controls.info,
             "history_columns": HISTORY_MAX_COLUMNS, "path_points": PATH_MAX_POINTS,
             "ball_radius_cm": BALL_DIAMETER_CM / 2.0}

    async def index(request: Request):
        return FileResponse(STATIC_DIR / "index.html", headers={"cache-control": "no-store"})

    async def state(request: Request):
        """One full tick as JSON (for scripts and curl); ``readers`` counts the open pages."""
        readers = hub.readers
        with hub.reader() as reader:
            return JSONResponse({"hello": hello, "tick": TickBuilder(reader).tick(), "readers": readers})

    async def favicon(request: Request):
        return Response(status_code=204)

    async def stop(request: Request):
        if controls.stop is None:
            return JSONResponse({"error": "this view has no run to stop"}, status_code=404)
        return _answer(*(await asyncio.to_thread(controls.stop)))

    async def scene(request: Request):
        if controls.scene is None:
            return JSONResponse({"error": "no scene service: placing balls needs the emulator"}, status_code=404)
        op = request.path_params["op"]
        body = {} if request.method == "GET" else await _json_body(request)
        if body is None:
            return JSONResponse({"error": "expected a JSON object body"}, status_code=400)
        return _answer(*(await asyncio.to_thread(controls.scene.handle, op, body)))

    async def ws(websocket: WebSocket):
        await websocket.accept()
        await _stream(websocket, hub, controls, settings, hello)

    routes = [Route("/", index), Route("/favicon.ico", favicon), Route("/api/state", state), Route("/api/stop", stop, methods=["POST"]),
              Route("/api/scene/{op}", scene, methods=["GET", "POST"]), WebSocketRoute("/ws", ws),
              Mount("/static", StaticFiles(directory=STATIC_DIR), name="static")]
    app = Starlette(routes=routes)
    return ViewGuard(app, settings.token)


def _answer(status: int, body: dict) -> JSONResponse:
    return JSONResponse(body, status_code=status)


async def _json_body(request: Request) -> Optional[dict]:
    if "application/json" not in request.headers.get("content-type", ""):
        return None
    try:
        body = await request.json()
    except ValueError:
        return None
    return body if isinstance(body, dict) else None


async def _stream(websocket: WebSocket, hub: Hub, controls: ViewControls, settings: ViewSettings, hello: dict):
    closed = asyncio.Event()

    async def watch_close():
        try:
            while True:
                if (await websocket.receive())["type"] == "websocket.disconnect":
                    break
        except Exception:  # noqa: BLE001 - any receive failure means the page is gone
            pass
        closed.set()

    watcher = asyncio.create_task(watch_close())
    with hub.reader() as reader:
        builder = TickBuilder(reader)
        next_frame = next_scene = 0.0
        try:
            await websocket.send_text(json.dumps(hello))
            while not closed.is_set():
                t0 = time.monotonic()
                msg = builder.tick()
                if t0 >= next_frame and (fr := reader.changed(FRAME)) is not None:
                    msg["frame"] = await asyncio.to_thread(frame_data_url, *fr)
                    next_frame = t0 + 1.0 / settings.frame_hz
                if controls.scene is not None and t0 >= next_scene:
                    msg["scene"] = await asyncio.to_thread(controls.scene.snapshot)
                    next_scene = t0 + 1.0 / settings.scene_hz
                await websocket.send_text(json.dumps(msg))
                delay = 1.0 / settings.tick_hz - (time.monotonic() - t0)
                try:
                    await asyncio.wait_for(closed.wait(), timeout=max(0.0, delay))
                except asyncio.TimeoutError:
                    pass
        except (WebSocketDisconnect, RuntimeError, OSError) as exc:
            log.debug("view page went away: %s", exc)
        except Exception as exc:  # noqa: BLE001 - a broken page must never reach the run
            if not closed.is_set():
                log.warning("live view stream ended: %s", exc)
        finally:
            watcher.cancel()


class ViewServer:
    """Serves ``create_app`` on its own thread; ``url`` once started."""

    def __init__(self, app: Any, settings: ViewSettings) -> None:
        import uvicorn

        settings.validate()
        self.settings = settings
        config = uvicorn.Config(app, host=settings.host, port=settings.port, log_config=None, log_level="warning",
                                access_log=False, lifespan="off")
        self._server = uvicorn.Server(config)
        self._thread: Optional[threading.Thread] = None

    def start(self, timeout_s: float = 10.0) -> "ViewServer":
        sock = self._listen()
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]}, name="neucf-view",
                                        daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                sock.close()
                raise OSError(f"the view on {self.settings.host}:{self.settings.port} did not start")
            time.sleep(0.01)
        return self

    def _listen(self) -> socket.socket:
        """The page's socket, bound here so that a port in use is one clear error (uvicorn would log
        its own line about it first)."""
        host, port = self.settings.host, self.settings.port
        try:
            family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        except socket.gaierror as exc:
            raise OSError(f"cannot serve the view on {host}: {exc.strerror} (check --view-host)") from None
        try:
            return socket.create_server((host, port), family=family)
        except OSError as exc:
            reason = os.strerror(exc.errno) if exc.errno else str(exc)
            raise OSError(f"cannot serve the view on {host}:{port}: {reason} (choose another with --view-port, "
                          f"or 0 for any free port)") from None

    @property
    def port(self) -> int:
        return int(self._server.servers[0].sockets[0].getsockname()[1])

    @property
    def url(self) -> str:
        host = self.settings.host
        shown = f"[{host}]" if ":" in host else host
        query = f"?token={self.settings.token}" if self.settings.token else ""
        return f"http://{shown}:{self.port}/{query}"

    def stop(self) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "ViewServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def serve_view(hub: Hub, controls: ViewControls, settings: ViewSettings) -> ViewServer:
    return ViewServer(create_app(hub, controls, settings), settings).start()


__all__ = ["ViewControls", "ViewServer", "ViewSettings", "create_app", "serve_view"]
