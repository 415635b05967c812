"""Plain HTTP / websocket clients for the viewer tests: as the pages talk, and as a hostile page would.

``raw`` sends exactly the headers given (http.client adds only Host when not given and
Content-Length), so forged Host / Origin / Content-Type headers reach the server as written.
"""

from __future__ import annotations

import http.client
import json
from typing import Any

from humim.viewer.server import TOKEN_HEADER, ViewerServer


def raw(
    port: int,
    method: str,
    path: str,
    *,
    headers: dict[str, str] | None = None,
    body: bytes | None = None,
    timeout: float = 10.0,
) -> tuple[int, dict[str, str], bytes]:
    """(status, headers, body) of one request to 127.0.0.1:port with exactly these headers."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        hdrs = dict(headers or {})
        skip_host = any(k.lower() == "host" for k in hdrs)
        conn.putrequest(method, path, skip_host=skip_host, skip_accept_encoding=True)
        for k, v in hdrs.items():
            conn.putheader(k, v)
        if body is not None:
            conn.putheader("Content-Length", str(len(body)))
        conn.endheaders(body)
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


def own_headers(srv: ViewerServer, *, json_body: bool = True) -> dict[str, str]:
    """The headers humim's own page sends: its Host and Origin, the token, a JSON content type."""
    host = f"127.0.0.1:{srv.port}"
    h = {"Host": host, "Origin": f"http://{host}", TOKEN_HEADER: srv.token}
    if json_body:
        h["Content-Type"] = "application/json"
    return h


def api_get(srv: ViewerServer, name: str) -> Any:
    """GET /api/<name> as the page does (token header); raises AssertionError with the body on failure."""
    status, _, body = raw(srv.port, "GET", f"/api/{name}", headers=own_headers(srv, json_body=False))
    if status != 200:
        raise AssertionError(f"GET /api/{name}: {status} {body[:300]!r}")
    return json.loads(body)


def api_post(srv: ViewerServer, name: str, payload: Any) -> tuple[int, Any]:
    """(status, decoded JSON answer) of POST /api/<name> as the page sends it."""
    status, _, body = raw(
        srv.port, "POST", f"/api/{name}", headers=own_headers(srv), body=json.dumps(payload).encode()
    )
    return status, json.loads(body)


def post_ok(srv: ViewerServer, name: str, payload: Any) -> Any:
    """POST /api/<name> that must succeed."""
    status, out = api_post(srv, name, payload)
    if status != 200:
        raise AssertionError(f"POST /api/{name}: {status} {out}")
    return out


def ws_url(srv: ViewerServer) -> str:
    """The websocket URL a page opens (with the token)."""
    return f"ws://127.0.0.1:{srv.port}/?token={srv.token}"


def run_async(coro_fn: Any, *args: Any) -> Any:
    """``asyncio.run(coro_fn(*args))`` in a thread of its own: Playwright's sync API keeps an event loop
    running in the main thread once a browser test has run, where asyncio.run() would refuse."""
    import asyncio
    import threading

    out: dict[str, Any] = {}

    def target() -> None:
        try:
            out["value"] = asyncio.run(coro_fn(*args))
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller
            out["error"] = e

    t = threading.Thread(target=target)
    t.start()
    t.join(60)
    if "error" in out:
        raise out["error"]
    return out.get("value")
