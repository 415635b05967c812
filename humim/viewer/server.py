"""A loopback web server speaking meshcat's websocket protocol, run in-process in a thread.

Stock ``meshcat.Visualizer()`` starts a server subprocess whose web port listens on all
interfaces and that cannot be closed (meshcat-python 0.3.2). :class:`ViewerServer` replaces it:
a tornado application on its own asyncio loop in a daemon thread, bound to ``127.0.0.1`` by
default, that

* serves meshcat's viewer assets under ``/static/`` (the stock page ``/static/index.html`` works),
* serves humim's pages under ``/viewer/`` (``humim/viewer/static``),
* accepts the meshcat websocket at ``/`` (a plain GET of ``/`` redirects to the home page),
* answers JSON endpoints ``/api/<name>`` (GET with query arguments or POST with a JSON body),
* keeps the scene (latest object, transform and properties per path) for clients that connect later.

Python code sends meshcat commands (the dicts of ``meshcat.commands.*.lower()``) with
:meth:`ViewerServer.send`; they are packed with msgpack in the caller's thread and written to
every websocket from the server thread. Humim's pages say hello on connect; after each update
the server sends them a small JSON ``frame`` marker and the page answers with an ``ack`` once
the update is on screen, which gives flow control (:meth:`wait_ack`) and the display lag.
No child process is started; :meth:`close` stops the thread and frees the port.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import socket
import struct
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import tornado.httpserver
import tornado.netutil
import tornado.web
import tornado.websocket
import umsgpack

from ..exceptions import HumimError, InvalidParameter

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: First port tried when no port is given (meshcat's default web port), then upwards.
DEFAULT_PORT = 7000
PORT_ATTEMPTS = 100

ApiHandler = Callable[[dict[str, Any]], Any]


def meshcat_assets_dir() -> Path:
    """Folder of meshcat's viewer page and ``main.min.js`` (meshcat-python's ``viewer/dist``)."""
    import importlib.util

    spec = importlib.util.find_spec("meshcat")
    if spec is None or spec.origin is None:
        raise HumimError("the viewer needs the 'meshcat' package (pip install meshcat)")
    return Path(spec.origin).resolve().parent / "viewer" / "dist"


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind_port(host: str, port: int | None) -> tuple[list[socket.socket], int]:
    """Listening sockets on ``host``: ``port``; None tries 7000, 7001, ...; 0 picks a free port."""
    if port is not None and not 0 <= int(port) <= 65535:
        raise InvalidParameter(f"port must be in 0..65535, got {port}")
    candidates: Iterable[int] = [int(port)] if port is not None else range(DEFAULT_PORT, DEFAULT_PORT + PORT_ATTEMPTS)
    last: OSError | None = None
    for p in candidates:
        try:
            socks = tornado.netutil.bind_sockets(p, address=host, family=socket.AF_UNSPEC)
        except OSError as e:
            last = e
            continue
        return socks, int(socks[0].getsockname()[1])
    raise HumimError(f"cannot listen on {host}:{port if port is not None else f'{DEFAULT_PORT}+'} ({last})")


def pack(command: Mapping[str, Any]) -> tuple[str, str, bytes]:
    """(type, path, msgpack bytes) of a lowered meshcat command dict."""
    return str(command["type"]), str(command.get("path", "")), umsgpack.packb(command)


class _Node:
    __slots__ = ("object", "lazy", "transform", "properties")

    def __init__(self) -> None:
        self.object: bytes | None = None
        self.lazy: Callable[[], bytes] | None = None  # builds ``object`` when first needed
        self.transform: bytes | None = None
        self.properties: dict[str, bytes] = {}


class _SceneTree:
    """The latest state per path, replayed to clients that connect later (server thread only)."""

    def __init__(self) -> None:
        self.nodes: dict[str, _Node] = {}

    def apply(self, cmd: str, path: str, data: bytes) -> None:
        path = "/" + "/".join(p for p in path.split("/") if p)
        if cmd == "delete":
            if path == "/":
                self.nodes.clear()
            else:
                for k in [k for k in self.nodes if k == path or k.startswith(path + "/")]:
                    del self.nodes[k]
            return
        node = self.nodes.setdefault(path, _Node())
        if cmd == "set_object":
            node.object = data
            node.lazy = None
            node.properties = {}
        elif cmd == "set_transform":
            node.transform = data
        elif cmd == "set_property":
            key = umsgpack.unpackb(data).get("property", "")
            node.properties.pop(key, None)
            node.properties[key] = data

    def set_lazy_object(self, path: str, build: Callable[[], bytes]) -> None:
        """Like a set_object whose packed bytes are only built if a client needs them."""
        path = "/" + "/".join(p for p in path.split("/") if p)
        node = self.nodes.setdefault(path, _Node())
        node.object, node.lazy, node.properties = None, build, {}

    def object_bytes(self, path: str) -> bytes | None:
        node = self.nodes.get("/" + "/".join(p for p in path.split("/") if p))
        if node is None:
            return None
        if node.object is None and node.lazy is not None:
            node.object, node.lazy = node.lazy(), None
        return node.object

    def messages(self) -> list[bytes]:
        out: list[bytes] = []
        for path, node in self.nodes.items():
            if node.lazy is not None:
                self.object_bytes(path)
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties.values())
            if node.transform is not None:
                out.append(node.transform)
        return out


class _WebSocket(tornado.websocket.WebSocketHandler):
    def initialize(self, server: ViewerServer) -> None:
        self.server = server
        self.humim = False
        self.has: set[str] = set()  # object paths this client has (for in-place texture updates)

    async def get(self, *args: Any, **kwargs: Any) -> None:
        if self.request.headers.get("Upgrade", "").lower() != "websocket":
            self.redirect(self.server.home)
            return
        await super().get(*args, **kwargs)

    def open(self, *args: str, **kwargs: str) -> None:
        self.set_nodelay(True)
        self.server._clients.add(self)
        for msg in self.server._tree.messages():
            self.write_message(msg, binary=True)
        self.has = {p for p, n in self.server._tree.nodes.items() if n.object is not None}

    def on_message(self, message: str | bytes) -> None:
        try:
            msg = json.loads(message)
        except (ValueError, TypeError):
            return
        if not isinstance(msg, dict):
            return
        kind = msg.get("type")
        if kind == "hello":
            self.humim = True
            if self.server._last_mark is not None:  # the scene was replayed on open: mark it
                self.write_message(self.server._last_mark)
        elif kind == "ack":
            self.server._on_ack(int(msg.get("seq", -1)), msg)

    def on_close(self) -> None:
        self.server._clients.discard(self)


class _Api(tornado.web.RequestHandler):
    def initialize(self, server: ViewerServer) -> None:
        self.server = server

    def _run(self, name: str, payload: dict[str, Any]) -> None:
        fn = self.server._api.get(name)
        self.set_header("Content-Type", "application/json")
        self.set_header("Cache-Control", "no-store")
        if fn is None:
            self.set_status(404)
            self.finish(json.dumps({"error": f"unknown endpoint {name!r}; have {sorted(self.server._api)}"}))
            return
        try:
            result = fn(payload)
        except HumimError as e:
            self.set_status(400)
            self.finish(json.dumps({"error": str(e)}))
            return
        self.finish(json.dumps(result, allow_nan=False, default=_json_default))

    def get(self, name: str) -> None:
        self._run(name, {k: self.get_argument(k) for k in self.request.arguments})

    def post(self, name: str) -> None:
        try:
            payload = json.loads(self.request.body or b"{}")
        except ValueError as e:
            self.set_status(400)
            self.finish(json.dumps({"error": f"body is not JSON: {e}"}))
            return
        if not isinstance(payload, dict):
            self.set_status(400)
            self.finish(json.dumps({"error": "body must be a JSON object"}))
            return
        self._run(name, payload)


class _NoCache(tornado.web.StaticFileHandler):
    def set_extra_headers(self, path: str) -> None:
        self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


class ViewerServer:
    """Meshcat-compatible web server on a loopback port, in a background thread.

    Args:
        host: interface to bind (default loopback). Anything else is reachable from the network
            and prints a warning.
        port: TCP port; None tries 7000, 7001, ... (stable URLs for ``ssh -L``), 0 picks any free port.
        home: path the URL points at (``/`` redirects there), e.g. ``/viewer/live.html``.
        api: endpoint name -> function(payload dict) -> JSON-able result, run in the server thread.
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        home: str = "/viewer/live.html",
        api: Mapping[str, ApiHandler] | None = None,
    ) -> None:
        if not is_loopback(host):
            print(
                f"humim viewer: warning: listening on {host}, reachable from other machines "
                "(use the default 127.0.0.1 and ssh -L)",
                file=sys.stderr,
            )
        self.host = host
        self.home = home
        self._api: dict[str, ApiHandler] = dict(api or {})
        self._tree = _SceneTree()
        self._clients: set[_WebSocket] = set()
        self._ack = threading.Condition()
        self._acked_seq = -1
        self._ack_log: list[tuple[int, float, dict[str, Any]]] = []
        self._closed = False
        self._last_mark: str | None = None
        self._sockets, self.port = bind_port(host, port)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"humim-viewer:{self.port}", daemon=True)
        self._thread.start()
        if not self._ready.wait(15.0) or self._error is not None:
            for s in self._sockets:
                s.close()
            raise HumimError(f"viewer server on {host}:{self.port} failed to start: {self._error}")

    # ------------------------------------------------------------------ thread
    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as e:  # noqa: BLE001 - reported to the constructor
            self._error = e
            self._ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        app = tornado.web.Application(
            [
                (
                    r"/static/(.*)",
                    _NoCache,
                    {"path": str(meshcat_assets_dir()), "default_filename": "index.html"},
                ),
                (r"/viewer/(.*)", _NoCache, {"path": str(STATIC_DIR), "default_filename": "live.html"}),
                (r"/api/([A-Za-z0-9_]+)", _Api, {"server": self}),
                (r"/", _WebSocket, {"server": self}),
            ],
            websocket_max_message_size=64 * 1024 * 1024,
            log_function=lambda handler: None,
        )
        http = tornado.httpserver.HTTPServer(app, max_buffer_size=64 * 1024 * 1024)
        http.add_sockets(self._sockets)
        self._ready.set()
        await self._stop.wait()
        http.stop()
        for ws in list(self._clients):
            ws.close()
        try:
            await asyncio.wait_for(http.close_all_connections(), 3.0)
        except TimeoutError:
            pass
        for s in self._sockets:
            s.close()

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        """Run fn in the server thread (directly when already there)."""
        if self._closed or self._loop is None:
            return
        if threading.current_thread() is self._thread:
            fn(*args)
        else:
            try:
                self._loop.call_soon_threadsafe(fn, *args)
            except RuntimeError:  # loop already closed
                pass

    # ------------------------------------------------------------------ public
    @property
    def base_url(self) -> str:
        """``http://host:port`` (IPv6 hosts in brackets)."""
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}"

    @property
    def url(self) -> str:
        """URL of the home page."""
        return self.base_url + self.home

    def add_api(self, name: str, fn: ApiHandler) -> None:
        """Register (or replace) the JSON endpoint ``/api/<name>``."""
        self._api[name] = fn

    def send(self, commands: Mapping[str, Any] | Iterable[Mapping[str, Any]]) -> None:
        """Send lowered meshcat command dict(s) to every client (and keep them for late clients)."""
        if isinstance(commands, Mapping):
            commands = [commands]
        self.send_packed([pack(c) for c in commands])

    def send_packed(self, packed: list[tuple[str, str, bytes]]) -> None:
        """Send pre-packed (type, path, bytes) commands."""
        self._call(self._forward, packed)

    def _forward(self, packed: list[tuple[str, str, bytes]]) -> None:
        for cmd, path, data in packed:
            self._tree.apply(cmd, path, data)
            norm = "/" + "/".join(p for p in path.split("/") if p)
            for ws in list(self._clients):
                try:
                    ws.write_message(data, binary=True)
                    if cmd == "set_object":
                        ws.has.add(norm)
                    elif cmd == "delete":
                        ws.has = {p for p in ws.has if not (p == norm or p.startswith(norm + "/"))}
                except tornado.websocket.WebSocketClosedError:
                    self._clients.discard(ws)

    def send_update(
        self,
        commands: Iterable[Mapping[str, Any]] | list[tuple[str, str, bytes]],
        seq: int,
        t: float,
        image_path: str | None = None,
        *,
        jpeg: bytes | None = None,
        image_command: Callable[[], Mapping[str, Any]] | None = None,
        **extra: Any,
    ) -> None:
        """Send one update (lowered or packed commands) as a unit, numbered ``seq``, made at ``t``.

        ``t`` is the ``time.time()`` of the update (the page reports its lag against it). A new
        video frame is either a ``set_object`` of ``image_path`` among the commands, or ``jpeg``
        bytes with ``image_command()`` building that ``set_object`` (only called if a client
        needs the full object).

        Stock meshcat pages get the commands one by one. A humim page gets one binary message
        (``b"H"``, a JSON header, the JPEG when the page already has the frame's plane, then
        length-prefixed msgpack commands). It swaps the plane's texture image (or applies the
        set_object) first and the other commands once the image is decoded, so skeleton and frame
        change on the same repaint, and acknowledges once the update is drawn.
        """
        packed = [c if isinstance(c, tuple) else pack(c) for c in commands]
        first: list[tuple[str, str, bytes]] = []
        if image_path is not None and jpeg is None:  # the video frame first
            first = [c for c in packed if c[0] == "set_object" and c[1] == image_path]
            packed = [c for c in packed if not (c[0] == "set_object" and c[1] == image_path)]
        header = {"type": "frame", "seq": int(seq), "t": float(t), "image": image_path if first else None, **extra}
        self._call(self._forward_update, first, packed, header, image_path, jpeg, image_command)

    def _forward_update(
        self,
        first: list[tuple[str, str, bytes]],
        packed: list[tuple[str, str, bytes]],
        header: dict[str, Any],
        image_path: str | None,
        jpeg: bytes | None,
        image_command: Callable[[], Mapping[str, Any]] | None,
    ) -> None:
        for cmd, path, data in first + packed:
            self._tree.apply(cmd, path, data)
        lazy = jpeg is not None and image_path is not None and image_command is not None
        if lazy:
            assert image_path is not None and image_command is not None
            cmd_fn = image_command
            self._tree.set_lazy_object(image_path, lambda: pack(cmd_fn())[2])
        self._last_mark = json.dumps({**header, "image": None})
        cache: dict[bool, bytes] = {}

        def batch(in_place: bool) -> bytes:
            if in_place not in cache:
                h = dict(header)
                head = first
                tail = b""
                if lazy and in_place:
                    h["jpeg"] = {"path": image_path, "n": len(jpeg)}  # type: ignore[arg-type]
                    tail = jpeg  # type: ignore[assignment]
                elif lazy:
                    obj = self._tree.object_bytes(image_path)  # type: ignore[arg-type]
                    head = [("set_object", image_path, obj)]  # type: ignore[list-item]
                    h["image"] = image_path
                h["first"] = len(head)
                hdr = json.dumps(h).encode()
                parts = [b"H", struct.pack("<I", len(hdr)), hdr, tail]
                for _, _, data in head + packed:
                    parts += [struct.pack("<I", len(data)), data]
                cache[in_place] = b"".join(parts)
            return cache[in_place]

        for ws in list(self._clients):
            try:
                if ws.humim:
                    ws.write_message(batch(lazy and image_path in ws.has), binary=True)
                else:
                    if lazy:
                        ws.write_message(self._tree.object_bytes(image_path), binary=True)  # type: ignore[arg-type]
                    for _, _, data in first + packed:
                        ws.write_message(data, binary=True)
                for cmd, path, _ in first + packed:
                    if cmd == "set_object":
                        ws.has.add("/" + "/".join(p for p in path.split("/") if p))
                if lazy:
                    ws.has.add("/" + "/".join(p for p in image_path.split("/") if p))  # type: ignore[union-attr]
            except tornado.websocket.WebSocketClosedError:
                self._clients.discard(ws)

    def _on_ack(self, seq: int, msg: dict[str, Any]) -> None:
        with self._ack:
            self._acked_seq = max(self._acked_seq, seq)
            self._ack_log.append((seq, time.time(), msg))
            del self._ack_log[:-1000]
            self._ack.notify_all()

    @property
    def acked_seq(self) -> int:
        """Highest update sequence number a humim page has shown (-1: none)."""
        return self._acked_seq

    def acks(self) -> list[tuple[int, float, dict[str, Any]]]:
        """Recent acks: (seq, receive time.time(), message) - at most the last 1000."""
        with self._ack:
            return list(self._ack_log)

    def wait_ack(self, seq: int, timeout: float) -> bool:
        """Block until a page acknowledged update ``seq`` (True) or ``timeout`` s passed (False)."""
        deadline = time.monotonic() + timeout
        with self._ack:
            while self._acked_seq < seq:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._ack.wait(left)
        return True

    @property
    def n_clients(self) -> int:
        """Connected websockets (meshcat's page and humim's pages)."""
        return len(self._clients)

    @property
    def n_humim_clients(self) -> int:
        """Connected humim pages (those that acknowledge updates)."""
        return sum(1 for ws in list(self._clients) if ws.humim)

    def wait_clients(self, n: int = 1, timeout: float = 10.0, *, humim: bool = True) -> bool:
        """Wait until at least n (humim) pages are connected."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (self.n_humim_clients if humim else self.n_clients) >= n:
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        """Close all connections, stop the thread and free the port (idempotent)."""
        if self._closed:
            return
        if self._loop is not None and self._stop is not None:
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:
                pass
        self._thread.join(10.0)
        self._closed = True
        with self._ack:
            self._ack.notify_all()
        if self._thread.is_alive():
            warnings.warn(f"viewer server thread on port {self.port} did not stop", RuntimeWarning, stacklevel=2)
        for s in self._sockets:
            s.close()

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closed

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the API
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass
