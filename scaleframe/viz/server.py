"""The local web server of the live visualizer: the page, meshcat's script, the recording, a websocket.

It runs on its own thread with its own event loop, so the control loop only appends a frame and
schedules its broadcast. It binds to 127.0.0.1 unless asked otherwise, serves exactly three
things from the installed packages (the page, meshcat's viewer script, the recording as JSON)
and a websocket, and nothing from elsewhere. On a loopback address it also refuses requests whose
``Host`` header names another host, so a web page elsewhere cannot reach it by DNS rebinding.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import socket
import threading
from typing import Any

import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.web
import tornado.websocket

from scaleframe.errors import ConfigError
from scaleframe.viz.page import VIEWER_JS, render_page
from scaleframe.viz.recording import Recording

DEFAULT_PORT = 7000
PORT_TRIES = 50


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _Handler(tornado.web.RequestHandler):
    def initialize(self, server: VizServer) -> None:
        self.viz = server

    def prepare(self) -> None:
        if not self.viz.host_allowed(self.request.host):
            raise tornado.web.HTTPError(403)

    def set_default_headers(self) -> None:
        self.set_header("Cache-Control", "no-store")


class _PageHandler(_Handler):
    def get(self) -> None:
        self.set_header("Content-Type", "text/html; charset=utf-8")
        self.write(render_page(self.viz.title))


class _ViewerScriptHandler(_Handler):
    def get(self) -> None:
        self.set_header("Content-Type", "application/javascript; charset=utf-8")
        self.write(self.viz.viewer_js)


class _SnapshotHandler(_Handler):
    def get(self) -> None:
        self.set_header("Content-Type", "application/json")
        rec = self.viz.recording
        self.write(json.dumps(rec.snapshot() if rec else {"info": {"live": True}, "static": [], "reset": [],
                                                           "frames": []}))


class _FramesSocket(tornado.websocket.WebSocketHandler):
    def initialize(self, server: VizServer) -> None:
        self.viz = server

    def prepare(self) -> None:
        if not self.viz.host_allowed(self.request.host):
            raise tornado.web.HTTPError(403)

    def open(self) -> None:  # type: ignore[override]
        start = int(self.get_argument("from", "0") or 0)
        self.viz.clients.add(self)
        rec = self.viz.recording
        if rec is not None:
            missed = rec.snapshot(start)["frames"]
            if missed:
                self.write_message(json.dumps({"kind": "frames", "frames": missed}))
            if rec.info.get("outcome"):
                self.write_message(json.dumps({"kind": "end", "outcome": rec.info["outcome"]}))

    def on_close(self) -> None:
        self.viz.clients.discard(self)


class VizServer:
    """Serves the live page on ``host``; ``publish`` a recording, then its frames as they come."""

    def __init__(self, host: str = "127.0.0.1", port: int | None = None, title: str = "scaleframe") -> None:
        self.host, self.title = host, title
        self.viewer_js = VIEWER_JS.read_text(encoding="utf-8")
        self.recording: Recording | None = None
        self.clients: set[_FramesSocket] = set()
        self._sockets = self._bind(host, port)
        self.port = int(self._sockets[0].getsockname()[1])
        self._loop: tornado.ioloop.IOLoop | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="scaleframe-viz", daemon=True)
        self._thread.start()
        self._ready.wait(10)

    @staticmethod
    def _bind(host: str, port: int | None) -> list[socket.socket]:
        ports = [port] if port is not None else range(DEFAULT_PORT, DEFAULT_PORT + PORT_TRIES)
        last: OSError | None = None
        for p in ports:
            try:
                return tornado.netutil.bind_sockets(p, address=host)
            except OSError as exc:
                last = exc
        where = f"port {port}" if port is not None else f"ports {DEFAULT_PORT}-{DEFAULT_PORT + PORT_TRIES - 1}"
        raise ConfigError(f"the visualizer cannot listen on {host} {where} ({last}); free one or pick "
                          "another with --viz-port / --viz-host")

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def host_allowed(self, host_header: str) -> bool:
        if not is_loopback(self.host):
            return True  # bound to a network address on purpose: any name for it may be used
        if host_header.startswith("["):  # [::1]:7000
            name = host_header[1:].split("]", 1)[0]
        else:
            name = host_header.split(":", 1)[0]
        return is_loopback(name)

    def _serve(self) -> None:
        asyncio.set_event_loop(asyncio.new_event_loop())
        args: dict[str, Any] = {"server": self}
        app = tornado.web.Application([
            (r"/", _PageHandler, args), (r"/static/main\.min\.js", _ViewerScriptHandler, args),
            (r"/snapshot", _SnapshotHandler, args), (r"/ws", _FramesSocket, args)])
        http = tornado.httpserver.HTTPServer(app)
        http.add_sockets(self._sockets)
        self._loop = tornado.ioloop.IOLoop.current()
        self._ready.set()
        self._loop.start()
        http.stop()

    # -- called from the control loop's thread ---------------------------------------------------------

    def _send(self, message: dict[str, Any]) -> None:
        text = json.dumps(message)
        for client in list(self.clients):
            try:
                client.write_message(text)
            except tornado.websocket.WebSocketClosedError:
                self.clients.discard(client)

    def publish(self, recording: Recording) -> None:
        """A new trial: open pages reload to show it."""
        self.recording = recording
        if self._loop is not None:
            self._loop.add_callback(self._send, {"kind": "restart"})

    def push(self, frame: dict[str, Any]) -> None:
        if self._loop is not None and self.clients:
            self._loop.add_callback(self._send, {"kind": "frames", "frames": [frame]})

    def end(self, outcome: dict[str, Any]) -> None:
        if self._loop is not None:
            self._loop.add_callback(self._send, {"kind": "end", "outcome": outcome})

    def close(self) -> None:
        if self._loop is not None:
            self._loop.add_callback(self._loop.stop)
            self._thread.join(5)
            self._loop = None
        for s in self._sockets:
            s.close()
