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

The server obeys only its own pages (see ``docs/viewer.md``, "Security"):

* **Host**: every request must name a loopback host (``localhost``, ``127.0.0.1``, ``[::1]``; any
  port, so ``ssh -L 8000:127.0.0.1:7000`` works) or the address the server was bound to. A DNS
  rebinding page (``Host: evil.example``) gets 403.
* **Token**: a per-session secret (``secrets.token_urlsafe``) is part of the printed URL
  (``?token=...``, as Jupyter does); every API call and the websocket need it, as the ``token``
  query argument or the ``X-Humim-Token`` header (humim's pages send the header).
* **State changes** only by ``POST`` with ``Content-Type: application/json`` (a cross-origin page
  cannot send that without a CORS preflight, which is never granted) and, when the request has an
  ``Origin`` (browsers always send one on POST and websockets), an Origin equal to
  ``http://<Host>``. ``GET`` is answered only by read-only endpoints.
* **Sizes**: request bodies above :data:`MAX_BODY_BYTES` get 413 before they are read; websocket
  messages from a page are capped at :data:`MAX_WS_MESSAGE_BYTES`.
"""

from __future__ import annotations

import asyncio
import collections
import hmac
import ipaddress
import json
import math
import re
import secrets
import socket
import struct
import sys
import threading
import time
import urllib.parse
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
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
#: Largest request body accepted [bytes] (the pages post a few hundred bytes of JSON); larger: 413.
MAX_BODY_BYTES = 256 * 1024
#: Largest websocket message accepted from a page [bytes] (hello and ack are tens of bytes).
MAX_WS_MESSAGE_BYTES = 64 * 1024
#: Header carrying the session token (the ``token`` query argument works too).
TOKEN_HEADER = "X-Humim-Token"
#: Response headers of every page and answer: no sniffing, no referrer (the URL holds the token),
#: no framing by other sites.
SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "frame-ancestors 'none'",
}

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


def split_host(header: str) -> str | None:
    """The host name of a ``Host`` header (``name``, ``name:port``, ``[v6]:port``), lower case; None if malformed."""
    h = header.strip().lower()
    if not h:
        return None
    if h.startswith("["):
        end = h.find("]")
        if end < 0 or (h[end + 1 :] and not re.fullmatch(r":\d{1,5}", h[end + 1 :])):
            return None
        return h[1:end]
    name, _, port = h.partition(":")
    if port and not port.isdigit():
        return None
    name = name.rstrip(".")
    return name if re.fullmatch(r"[a-z0-9.\-_]+", name) else None


def _ip(name: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(name)
    except ValueError:
        return None


# ---------------------------------------------------------------------- request validation
def json_number(value: Any, what: str, *, lo: float = -math.inf, hi: float = math.inf) -> float:
    """A JSON number (not a bool, finite) within [lo, hi]; InvalidParameter naming ``what`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidParameter(f"{what} must be a finite number, got {_short(value)}")
    if not lo <= value <= hi:
        raise InvalidParameter(f"{what} must be in [{lo:g}, {hi:g}], got {value:g}")
    return float(value)


def json_int(value: Any, what: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """A JSON integer (not a bool) within [lo, hi]; InvalidParameter naming ``what`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InvalidParameter(f"{what} must be an integer, got {_short(value)}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise InvalidParameter(f"{what} must be in {lo}..{hi}, got {value}")
    return value


def json_str(value: Any, what: str, *, max_len: int = 1000) -> str:
    """A JSON string of at most ``max_len`` characters."""
    if not isinstance(value, str) or len(value) > max_len:
        raise InvalidParameter(f"{what} must be a string (at most {max_len} characters), got {_short(value)}")
    return value


def json_bool(value: Any, what: str) -> bool:
    """A JSON true / false."""
    if not isinstance(value, bool):
        raise InvalidParameter(f"{what} must be true or false, got {_short(value)}")
    return value


def json_vector(value: Any, n: int, what: str, *, bound: float) -> np.ndarray:
    """A list of ``n`` finite JSON numbers, each within +-``bound``, as a float array."""
    if not isinstance(value, list | tuple) or len(value) != n:
        raise InvalidParameter(f"{what} must be a list of {n} numbers, got {_short(value)}")
    return np.array([json_number(v, f"{what}[{i}]", lo=-bound, hi=bound) for i, v in enumerate(value)])


def _short(value: Any, limit: int = 60) -> str:
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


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


class _Guard:
    """The checks every handler shares (mixed into tornado handlers; ``self.server`` is the ViewerServer)."""

    server: ViewerServer
    request: Any

    def _security_headers(self) -> None:
        for k, v in SECURITY_HEADERS.items():
            self.set_header(k, v)  # type: ignore[attr-defined]

    def _refusal(self, *, state_change: bool, need_token: bool) -> tuple[int, str] | None:
        """(HTTP status, one-line reason) when the request is not from this server's own pages, else None."""
        out = self._check(state_change=state_change, need_token=need_token)
        if out is not None:
            self.server._refused(out[0], self.request.method, self.request.path, out[1])
        return out

    def _check(self, *, state_change: bool, need_token: bool) -> tuple[int, str] | None:
        srv = self.server
        host = self.request.headers.get("Host", "")
        if not srv.host_allowed(host):
            return 403, f"Host {host!r} is not this server's address (open the URL humim printed)"
        if need_token and not srv.token_ok(self._token()):
            return 403, "missing or wrong session token (open the URL humim printed, it carries ?token=...)"
        if state_change:
            origin = self.request.headers.get("Origin")
            if origin is not None and not srv.origin_ok(origin, host):
                return 403, f"Origin {origin!r} is not this server's page"
        return None

    def _token(self) -> str:
        tok = self.request.headers.get(TOKEN_HEADER)
        if tok is None:
            vals = self.request.query_arguments.get("token")
            tok = vals[-1].decode("utf-8", "replace") if vals else ""
        return tok


class _WebSocket(_Guard, tornado.websocket.WebSocketHandler):
    def initialize(self, server: ViewerServer) -> None:
        self.server = server
        self.humim = False
        self.has: set[str] = set()  # object paths this client has (for in-place texture updates)

    def check_origin(self, origin: str) -> bool:
        # tornado calls this only when the handshake has an Origin (a browser's always has)
        return self.server.origin_ok(origin, self.request.headers.get("Host", ""))

    async def get(self, *args: Any, **kwargs: Any) -> None:
        upgrade = self.request.headers.get("Upgrade", "").lower() == "websocket"
        refusal = self._refusal(state_change=upgrade, need_token=upgrade)
        if refusal is not None:
            self._security_headers()
            self.set_status(refusal[0])
            self.set_header("Content-Type", "application/json")
            self.finish(json.dumps({"error": refusal[1]}))
            return
        if not upgrade:
            self._security_headers()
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
        except (ValueError, TypeError, RecursionError):  # (a deeply nested array is not an ack)
            self.server._bad_message("not JSON")
            return
        if not isinstance(msg, dict):
            self.server._bad_message("not a JSON object")
            return
        kind = msg.get("type")
        if kind == "hello":
            self.humim = True
            if self.server._last_mark is not None:  # the scene was replayed on open: mark it
                self.write_message(self.server._last_mark)
        elif kind == "ack":
            self.server._on_ack(msg.get("seq"), msg.get("t"))

    def on_close(self) -> None:
        self.server._clients.discard(self)


@tornado.web.stream_request_body
class _Api(_Guard, tornado.web.RequestHandler):
    """``/api/<name>``: checks (Host, token, method, content type, Origin, size) before the body is read."""

    def initialize(self, server: ViewerServer) -> None:
        self.server = server
        self._chunks: list[bytes] = []
        self._size = 0

    def set_default_headers(self) -> None:
        self._security_headers()
        self.set_header("Content-Type", "application/json")
        self.set_header("Cache-Control", "no-store")

    def _fail(self, status: int, reason: str) -> None:
        if status in (404, 405, 413, 415):  # refusals (403s are logged by _refusal; 400 is a bad value)
            self.server._refused(status, self.request.method, self.request.path, reason)
        self.set_status(status)
        self.finish(json.dumps({"error": reason}))

    def prepare(self) -> None:
        name = self.path_args[0] if self.path_args else ""
        method = self.request.method
        refusal = self._refusal(state_change=method != "GET", need_token=True)
        if refusal is not None:
            self._fail(*refusal)
            return
        if name not in self.server._api:
            self._fail(404, f"unknown endpoint {name!r}; have {sorted(self.server._api)}")
            return
        if method == "GET" and name not in self.server._read_only:
            self._fail(405, f"/api/{name} changes state: POST a JSON body (GET only reads)")
            return
        if method == "POST":
            ctype = self.request.headers.get("Content-Type", "").split(";")[0].strip().lower()
            if ctype != "application/json":
                self._fail(415, f"POST /api/{name} needs Content-Type: application/json, got {ctype or 'none'!r}")
                return
            try:
                length = int(self.request.headers.get("Content-Length", "0"))
            except ValueError:
                self._fail(400, "Content-Length is not a number")
                return
            if length > MAX_BODY_BYTES:
                self._fail(413, f"request body of {length} bytes is larger than {MAX_BODY_BYTES}")
                return
        self.request.connection.set_max_body_size(MAX_BODY_BYTES)

    def data_received(self, chunk: bytes) -> None:
        self._size += len(chunk)
        if self._size <= MAX_BODY_BYTES:
            self._chunks.append(chunk)

    def _run(self, name: str, payload: dict[str, Any]) -> None:
        fn = self.server._api[name]
        try:
            result = fn(payload)
            body = json.dumps(result, allow_nan=False, default=_json_default)
        except HumimError as e:
            self._fail(400, str(e).splitlines()[0] if str(e) else type(e).__name__)
            return
        except Exception as e:  # noqa: BLE001 - a handler bug must not leave a traceback page or a dead session
            print(f"humim viewer: /api/{name} failed: {type(e).__name__}: {e}", file=sys.stderr)
            self._fail(500, f"internal error in /api/{name}: {type(e).__name__}")
            return
        self.finish(body)

    def get(self, name: str) -> None:
        self._run(name, {k: self.get_argument(k) for k in self.request.arguments if k != "token"})

    def post(self, name: str) -> None:
        if self._size > MAX_BODY_BYTES:
            self._fail(413, f"request body larger than {MAX_BODY_BYTES} bytes")
            return
        body = b"".join(self._chunks)
        try:
            payload = json.loads(body or b"{}", parse_constant=_no_constant)
        except (ValueError, RecursionError) as e:
            self._fail(400, f"body is not JSON: {e}")
            return
        if not isinstance(payload, dict):
            self._fail(400, "body must be a JSON object")
            return
        self._run(name, payload)


def _no_constant(name: str) -> Any:
    """json.loads hook: NaN and Infinity are not JSON (Python's json accepts them by default)."""
    raise ValueError(f"{name} is not a JSON number")


class _NoCache(_Guard, tornado.web.StaticFileHandler):
    """The pages and meshcat's assets: public files, but only for a request naming this server's host."""

    def initialize(self, server: ViewerServer, **kwargs: Any) -> None:  # type: ignore[override]
        self.server = server
        super().initialize(**kwargs)

    def prepare(self) -> None:
        refusal = self._refusal(state_change=False, need_token=False)
        if refusal is not None:
            self.set_status(refusal[0])
            self.set_header("Content-Type", "application/json")
            self.finish(json.dumps({"error": refusal[1]}))

    def set_extra_headers(self, path: str) -> None:
        self._security_headers()
        self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")


class _MeshcatIndex(_Guard, tornado.web.RequestHandler):
    """meshcat's stock page, connecting its websocket with the page's own ``?token=``."""

    def initialize(self, server: ViewerServer) -> None:
        self.server = server

    def get(self, *args: Any) -> None:
        self._security_headers()
        refusal = self._refusal(state_change=False, need_token=False)
        if refusal is not None:
            self.set_status(refusal[0])
            self.finish(json.dumps({"error": refusal[1]}))
            return
        html = (meshcat_assets_dir() / "index.html").read_text()
        html = html.replace("viewer.connect();", "viewer.connect(`ws://${location.host}/${location.search}`);")
        self.set_header("Content-Type", "text/html; charset=UTF-8")
        self.set_header("Cache-Control", "no-store")
        self.finish(html)


def _json_default(obj: Any) -> Any:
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
        api: endpoint name -> function(payload dict) -> JSON-able result, run in the server thread
            (state-changing: POST only; see :meth:`add_api` for read-only ones).
        token: the session secret (default: a fresh random one; see :attr:`token`).
        allowed_hosts: further host names a ``Host`` header may carry (e.g. a machine name when
            ``host`` is a network address); loopback names are always accepted.
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        home: str = "/viewer/live.html",
        api: Mapping[str, ApiHandler] | None = None,
        token: str | None = None,
        allowed_hosts: Iterable[str] = (),
    ) -> None:
        if not is_loopback(host):
            print(
                f"humim viewer: warning: listening on {host}, reachable from other machines "
                "(use the default 127.0.0.1 and ssh -L)",
                file=sys.stderr,
            )
        if token is not None and len(token) < 16:
            raise InvalidParameter("viewer token must have at least 16 characters")
        self.host = host
        self.home = home
        #: The session secret every API call and the websocket must present (it is in :attr:`url`).
        self.token: str = token or secrets.token_urlsafe(24)
        self._allowed_names = {"localhost"} | {h.strip().lower().rstrip(".") for h in allowed_hosts}
        bound = _ip(host)
        if bound is None:
            self._allowed_names.add(host.lower())
        # a Host that is an IP literal cannot come from DNS rebinding: accept the bound address, and any
        # address when bound to all interfaces (the user asked for network access with --host)
        self._bound_ip = bound
        self._api: dict[str, ApiHandler] = dict(api or {})
        self._read_only: set[str] = set()
        self._tree = _SceneTree()
        self._clients: set[_WebSocket] = set()
        self._ack = threading.Condition()
        self._acked_seq = -1
        self._sent_seq = -1
        self._ack_log: list[tuple[int, float, dict[str, Any]]] = []
        #: Websocket messages refused (not JSON, bad ack): counted, never raised.
        self.bad_messages = 0
        #: Recent refused requests: (status, method, path, reason), the last 200.
        self.refusals: collections.deque[tuple[int, str, str, str]] = collections.deque(maxlen=200)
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
                (r"/static/(index\.html)?", _MeshcatIndex, {"server": self}),
                (
                    r"/static/(.*)",
                    _NoCache,
                    {"server": self, "path": str(meshcat_assets_dir()), "default_filename": "index.html"},
                ),
                (
                    r"/viewer/(.*)",
                    _NoCache,
                    {"server": self, "path": str(STATIC_DIR), "default_filename": "live.html"},
                ),
                (r"/api/([A-Za-z0-9_]+)", _Api, {"server": self}),
                (r"/", _WebSocket, {"server": self}),
            ],
            websocket_max_message_size=MAX_WS_MESSAGE_BYTES,
            log_function=lambda handler: None,
        )
        http = tornado.httpserver.HTTPServer(
            app, max_buffer_size=4 * MAX_BODY_BYTES, max_body_size=MAX_BODY_BYTES
        )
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

    # ------------------------------------------------------------------ access
    def host_allowed(self, host_header: str) -> bool:
        """True when a ``Host`` header names this server: a loopback name or address (any port),
        the bound address, or one of ``allowed_hosts``. Other names (DNS rebinding) are refused."""
        name = split_host(host_header)
        if name is None:
            return False
        if name in self._allowed_names:
            return True
        ip = _ip(name)
        if ip is None:
            return False
        if ip.is_loopback:
            return True
        b = self._bound_ip
        return b is not None and (b.is_unspecified or ip == b)

    def origin_ok(self, origin: str, host_header: str) -> bool:
        """True when ``Origin`` is this server's own page as the browser reached it: ``http://<Host>``."""
        o = urllib.parse.urlsplit(origin.strip().lower())
        return o.scheme in ("http", "https") and bool(o.netloc) and o.netloc == host_header.strip().lower() \
            and not o.path.strip("/") and self.host_allowed(o.netloc)

    def token_ok(self, token: str) -> bool:
        """Constant-time comparison with the session token."""
        return hmac.compare_digest(token.encode("utf-8", "replace"), self.token.encode())

    # ------------------------------------------------------------------ public
    @property
    def base_url(self) -> str:
        """``http://host:port`` (IPv6 hosts in brackets)."""
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}"

    def page_url(self, path: str, **query: Any) -> str:
        """URL of a page with the session token (and further query arguments)."""
        args = urllib.parse.urlencode({"token": self.token, **{k: str(v) for k, v in query.items()}})
        return f"{self.base_url}{path}?{args}"

    @property
    def url(self) -> str:
        """URL of the home page, with the session token (``http://127.0.0.1:PORT/viewer/...?token=...``)."""
        return self.page_url(self.home)

    def add_api(self, name: str, fn: ApiHandler, *, read_only: bool = False) -> None:
        """Register (or replace) the JSON endpoint ``/api/<name>``.

        Every endpoint answers POST (JSON body); ``read_only`` ones (that change nothing) also GET.
        ``fn`` raises a :class:`~humim.exceptions.HumimError` for bad input (answered 400 with its
        message); it must validate everything before it changes any state.
        """
        if not re.fullmatch(r"[A-Za-z0-9_]+", name):
            raise InvalidParameter(f"API endpoint name {name!r} must be letters, digits and _")
        self._api[name] = fn
        if read_only:
            self._read_only.add(name)
        else:
            self._read_only.discard(name)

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
        if isinstance(seq, bool) or not isinstance(seq, int | np.integer) or seq < 0:
            raise InvalidParameter(f"update seq must be an integer >= 0, got {seq!r}")
        self._sent_seq = max(self._sent_seq, int(seq))  # acks up to here are valid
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

    def _refused(self, status: int, method: str, path: str, reason: str) -> None:
        self.refusals.append((int(status), str(method), str(path), reason))

    def _bad_message(self, reason: str) -> None:
        self.bad_messages += 1

    def _on_ack(self, seq: Any, t: Any) -> None:
        """A page showed update ``seq``: an int not beyond the last one sent (anything else is dropped)."""
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= self._sent_seq:
            self._bad_message(f"ack seq {seq!r}")
            return
        t_ok = isinstance(t, int | float) and not isinstance(t, bool) and math.isfinite(t)
        with self._ack:
            self._acked_seq = max(self._acked_seq, seq)
            self._ack_log.append((seq, time.time(), {"type": "ack", "seq": seq, "t": float(t) if t_ok else None}))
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
