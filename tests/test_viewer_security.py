"""The viewer obeys only its own page: raw HTTP and websocket requests with forged Host, Origin,
Content-Type and token, oversized bodies, malformed JSON and acks (issue #20 items 1, 2, 8).

The references are the attacks themselves, sent byte for byte as a hostile page (or DNS
rebinding) would make a browser send them, and the session's state read back afterwards: every
refused request must leave the pose exactly as it was, answer one line of JSON, and never 500.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from helpers import URDF_DIR
from viewer_http import api_get, api_post, own_headers, post_ok, raw, run_async, ws_url

from humim.viewer.posing import URDF_REFUSAL, PosingSession, UrdfChoices, load_skeleton
from humim.viewer.server import MAX_BODY_BYTES, TOKEN_HEADER, ViewerServer


@pytest.fixture(scope="module")
def posing() -> Iterator[tuple[ViewerServer, PosingSession]]:
    """``humim pose`` with the default model, offering tests/urdfs (one server for the module)."""
    with ViewerServer(port=0, home="/viewer/pose.html") as srv:
        yield srv, PosingSession(srv, load_skeleton(None), urdfs=UrdfChoices(folder=URDF_DIR))


def _q(session: PosingSession) -> np.ndarray:
    return session.q.copy()


def _error(body: bytes) -> str:
    msg = json.loads(body)["error"]
    assert "\n" not in msg and "Traceback" not in msg
    return msg


# ---------------------------------------------------------------------------- Host (DNS rebinding)
@pytest.mark.parametrize(
    "host",
    ["evil.example:{port}", "evil.example", "127.0.0.1.evil.example:{port}", "localhost.evil.example:{port}",
     "10.1.2.3:{port}", "", "[::ffff:7f00:1]x"],
)
def test_foreign_host_is_refused_even_with_the_token(posing: tuple[ViewerServer, PosingSession], host: str) -> None:
    srv, session = posing
    q0 = _q(session)
    h = own_headers(srv)
    h["Host"] = host.format(port=srv.port)
    h["Origin"] = f"http://{h['Host']}"  # a rebinding page's Origin matches its Host
    for method, path, body in (
        ("GET", "/api/state", None),
        ("POST", "/api/joint", b'{"name": "left_elbow_flexion", "value": 0.3}'),
        ("GET", "/viewer/pose.html", None),
        ("GET", "/static/", None),
    ):
        status, _, out = raw(srv.port, method, path, headers=h, body=body)
        assert status == 403, (host, path, status)
        assert "Host" in _error(out)
    np.testing.assert_array_equal(session.q, q0)


@pytest.mark.parametrize("host", ["127.0.0.1:{port}", "localhost:{port}", "LOCALHOST:{port}", "[::1]:{port}",
                                  "127.0.0.1:8000", "localhost"])
def test_loopback_hosts_on_any_port_are_accepted(posing: tuple[ViewerServer, PosingSession], host: str) -> None:
    """Any loopback name works, on any port: ``ssh -L 8000:127.0.0.1:PORT`` makes the browser send :8000."""
    srv, _ = posing
    h = own_headers(srv, json_body=False)
    h["Host"] = host.format(port=srv.port)
    status, _, out = raw(srv.port, "GET", "/api/state", headers=h)
    assert status == 200, out


def test_websocket_with_foreign_host_and_matching_origin_is_refused(posing: tuple[ViewerServer, PosingSession]) -> None:
    """What DNS rebinding needs: Host and Origin both evil.example; the handshake gets 403, no scene."""
    srv, _ = posing
    status, _, out = raw(
        srv.port,
        "GET",
        f"/?token={srv.token}",
        headers={
            "Host": f"evil.example:{srv.port}",
            "Origin": f"http://evil.example:{srv.port}",
            "Upgrade": "websocket",
            "Connection": "Upgrade",
            "Sec-WebSocket-Version": "13",
            "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
        },
    )
    assert status == 403 and b"meshcat" not in out


# ---------------------------------------------------------------------------- token
def test_api_and_websocket_need_the_token(posing: tuple[ViewerServer, PosingSession]) -> None:
    from tornado.httpclient import HTTPClientError, HTTPRequest
    from tornado.websocket import websocket_connect

    srv, session = posing
    base = own_headers(srv, json_body=False)
    no_token = {k: v for k, v in base.items() if k != TOKEN_HEADER}
    wrong = {**base, TOKEN_HEADER: srv.token[:-1] + ("A" if srv.token[-1] != "A" else "B")}
    for headers, path in ((no_token, "/api/state"), (wrong, "/api/state"), (no_token, "/api/state?token=x" * 1)):
        status, _, out = raw(srv.port, "GET", path, headers=headers)
        assert status == 403 and "token" in _error(out)
    assert raw(srv.port, "GET", f"/api/state?token={srv.token}", headers=no_token)[0] == 200  # query argument
    assert raw(srv.port, "GET", "/api/state", headers=base)[0] == 200  # header
    assert srv.token in srv.url and len(srv.token) >= 24

    async def connect(url: str) -> int:
        req = HTTPRequest(url, headers={"Origin": f"http://127.0.0.1:{srv.port}"})
        try:
            ws = await websocket_connect(req)
        except HTTPClientError as e:
            return e.code
        first = await asyncio.wait_for(ws.read_message(), 10)
        ws.close()
        return 101 if first else 0

    assert run_async(connect, f"ws://127.0.0.1:{srv.port}/") == 403
    assert run_async(connect, f"ws://127.0.0.1:{srv.port}/?token=guess") == 403
    assert run_async(connect, ws_url(srv)) == 101  # gets the scene
    # two sessions never share a token
    with ViewerServer(port=0) as other:
        assert other.token != srv.token


# ---------------------------------------------------------------------------- state changes: POST + JSON + Origin
def test_cross_site_requests_do_not_change_the_pose(posing: tuple[ViewerServer, PosingSession]) -> None:
    """The requests a link, an <img>, a form or a no-cors fetch on another site can make, even knowing the token."""
    srv, session = posing
    q0 = _q(session)
    body = b'{"name": "left_elbow_flexion", "value": 0.3}'
    own = own_headers(srv)
    attacks = {
        # <img src=".../api/joint?name=...&value=0.3"> or a link
        "GET": ("GET", f"/api/joint?name=left_elbow_flexion&value=0.3&token={srv.token}", {**own}, None, 405),
        # fetch(..., {method: "POST", mode: "no-cors", body}) from another site: text/plain, foreign Origin
        "text/plain cross-origin": (
            "POST", "/api/joint", {**own, "Content-Type": "text/plain", "Origin": "http://127.0.0.1:9"}, body, 403),
        # the same from a page of this origin (a stock form): still not JSON
        "text/plain": ("POST", "/api/joint", {**own, "Content-Type": "text/plain;charset=UTF-8"}, body, 415),
        "form": ("POST", "/api/joint", {**own, "Content-Type": "application/x-www-form-urlencoded"}, body, 415),
        "no content type": ("POST", "/api/joint", {k: v for k, v in own.items() if k != "Content-Type"}, body, 415),
        # a JSON body from another origin (what a CORS preflight would have to allow first)
        "json cross-origin": ("POST", "/api/joint", {**own, "Origin": "http://localhost:1234"}, body, 403),
        "json null origin": ("POST", "/api/joint", {**own, "Origin": "null"}, body, 403),
        "preflight": ("OPTIONS", "/api/joint", {**own, "Origin": "http://evil.example",
                                                "Access-Control-Request-Method": "POST"}, None, 403),
    }
    for name, (method, path, headers, data, want) in attacks.items():
        status, hdrs, out = raw(srv.port, method, path, headers=headers, body=data)
        assert status == want, (name, status, out)
        assert "access-control-allow-origin" not in hdrs, name
        _error(out)
        np.testing.assert_array_equal(session.q, q0, err_msg=name)
    # the page's own request does change it
    assert post_ok(srv, "joint", {"name": "left_elbow_flexion", "value": 0.3})["q"]["left_elbow_flexion"] == 0.3
    post_ok(srv, "reset", {})


def test_read_only_endpoints_answer_get(posing: tuple[ViewerServer, PosingSession]) -> None:
    srv, _ = posing
    assert "q" in api_get(srv, "state") and "joints" in api_get(srv, "model")
    for name in ("goals", "joint", "reset", "snap", "load"):
        status, _, out = raw(srv.port, "GET", f"/api/{name}", headers=own_headers(srv, json_body=False))
        assert status == 405 and "POST" in _error(out)


def test_pages_send_no_referrer_and_refuse_framing(posing: tuple[ViewerServer, PosingSession]) -> None:
    srv, _ = posing
    for path in ("/viewer/pose.html", "/api/state", "/static/"):
        _, hdrs, _ = raw(srv.port, "GET", path, headers=own_headers(srv, json_body=False))
        assert hdrs["referrer-policy"] == "no-referrer", path
        assert hdrs["x-frame-options"] == "DENY" and "frame-ancestors 'none'" in hdrs["content-security-policy"]


def test_stock_meshcat_page_passes_its_token_to_the_websocket(posing: tuple[ViewerServer, PosingSession]) -> None:
    srv, _ = posing
    status, _, page = raw(srv.port, "GET", "/static/", headers=own_headers(srv, json_body=False))
    assert status == 200 and b"viewer.connect(`ws://${location.host}/${location.search}`)" in page


# ---------------------------------------------------------------------------- /api/load: offered files only
def test_load_refuses_unoffered_paths_alike(posing: tuple[ViewerServer, PosingSession], tmp_path: Path) -> None:
    """An existing file, a missing one, a traversal, a directory: one answer, byte for byte."""
    srv, session = posing
    existing = tmp_path / "robot.urdf"
    existing.write_text((URDF_DIR / "planar_2link.urdf").read_text())
    answers = set()
    for urdf in (str(existing), str(tmp_path / "missing.urdf"), "/etc/passwd", "../urdfs/planar_2link.urdf",
                 str(URDF_DIR / "planar_2link.urdf"), str(tmp_path), "meshes", "nope.urdf"):
        status, _, out = raw(srv.port, "POST", "/api/load", headers=own_headers(srv),
                             body=json.dumps({"urdf": urdf}).encode())
        answers.add((status, out))
    assert answers == {(400, json.dumps({"error": URDF_REFUSAL}).encode())}
    assert session.skeleton.nq == load_skeleton(None).nq  # still the default model


def test_urdf_choices_skip_links_out_of_the_folder(tmp_path: Path) -> None:
    folder = tmp_path / "offered"
    (folder / "sub").mkdir(parents=True)
    (folder / "sub" / "arm.urdf").write_text((URDF_DIR / "planar_2link.urdf").read_text())
    outside = tmp_path / "secret.urdf"
    outside.write_text("<robot/>")
    (folder / "link.urdf").symlink_to(outside)
    choices = UrdfChoices(folder=folder)
    assert choices.labels() == ["", "sub/arm.urdf"]
    assert choices.resolve("sub/arm.urdf") == (folder / "sub" / "arm.urdf").resolve()
    with pytest.raises(Exception, match="not one of the URDFs"):
        choices.resolve("link.urdf")


# ---------------------------------------------------------------------------- bounded sizes
def test_oversized_body_gets_413_before_it_is_read(posing: tuple[ViewerServer, PosingSession]) -> None:
    srv, session = posing
    q0 = _q(session)
    big = json.dumps({"urdf": "x" * (MAX_BODY_BYTES + 10)}).encode()
    status, _, out = raw(srv.port, "POST", "/api/load", headers=own_headers(srv), body=big)
    assert status == 413 and str(MAX_BODY_BYTES) in _error(out)
    np.testing.assert_array_equal(session.q, q0)
    assert api_get(srv, "state")["q"]  # the server goes on


# ---------------------------------------------------------------------------- handlers validate before they store
BAD_BODIES = [
    ("joint", {"name": "left_elbow_flexion", "value": [1]}, "value"),
    ("joint", {"name": "left_elbow_flexion", "value": "abc"}, "value"),
    ("joint", {"name": "left_elbow_flexion", "value": True}, "value"),
    ("joint", {"name": "left_elbow_flexion", "value": 1e300}, "value"),
    ("joint", {"name": ["left_elbow_flexion"], "value": 0.1}, "name"),
    ("joint", {"name": "tail", "value": 0.1}, "tail"),
    ("joint", {}, "name"),
    ("goals", {"goals": [1, 2]}, "goals[0]"),
    ("goals", {"goals": "right_hand"}, "goals"),
    ("goals", {"goals": [{"role": "right_hand", "target": [1e300, 0, 0]}]}, "target"),
    ("goals", {"goals": [{"role": "right_hand", "target": ["a", 0, 0]}]}, "target"),
    ("goals", {"goals": [{"role": "right_hand", "target": [0, 0]}]}, "target"),
    ("goals", {"goals": [{"role": "right_hand", "target": [0.3, -0.2, 0.4]}, {"role": "right_hand", "weight": -1}]},
     "weight"),
    ("goals", {"goals": [{"role": "right_hand", "enabled": "yes"}]}, "enabled"),
    ("goals", {"goals": [{"role": 7}]}, "role"),
    ("load", {"urdf": 123}, "urdf"),
    ("load", {"urdf": "", "end_effectors": ["head"]}, "end_effectors"),
    ("load", {"urdf": "", "end_effectors": "head"}, "role=frame"),
]


@pytest.mark.parametrize(("name", "payload", "word"), BAD_BODIES)
def test_malformed_bodies_get_400_and_change_nothing(
    posing: tuple[ViewerServer, PosingSession], name: str, payload: dict, word: str
) -> None:
    srv, session = posing
    q0 = _q(session)
    targets = {r: g.target.copy() for r, g in session.goals.items()}
    status, out = api_post(srv, name, payload)
    assert status == 400, out
    assert word in out["error"] and "\n" not in out["error"]
    np.testing.assert_array_equal(session.q, q0)
    for r, g in session.goals.items():  # a bad second edit did not let the first one through
        np.testing.assert_array_equal(g.target, targets[r])
    state = api_get(srv, "state")  # the session is not stuck
    assert all(np.isfinite(g["error_mm"]) for g in state["goals"])


@pytest.mark.parametrize(
    "body", [b"{", b"[1, 2]", b'"x"', b'{"value": NaN}', b'{"value": Infinity}', b"\xff\xfe", b"[" * 100_000]
)
def test_bodies_that_are_not_json_objects_get_400(posing: tuple[ViewerServer, PosingSession], body: bytes) -> None:
    srv, _ = posing
    status, _, out = raw(srv.port, "POST", "/api/joint", headers=own_headers(srv), body=body)
    assert status == 400 and _error(out)


def test_handler_bug_is_a_one_line_500_and_the_server_goes_on() -> None:
    def broken(payload: dict) -> dict:
        raise ZeroDivisionError("boom")

    with ViewerServer(port=0, api={"broken": broken, "ok": lambda p: {"ok": True}}) as srv:
        status, out = api_post(srv, "broken", {})
        assert status == 500 and out["error"] == "internal error in /api/broken: ZeroDivisionError"
        assert post_ok(srv, "ok", {}) == {"ok": True}


# ---------------------------------------------------------------------------- acks
def test_bad_acks_are_dropped_not_raised() -> None:
    """seq "abc", NaN, a list, a bool, negative, or beyond the last update sent: ignored, the socket lives on."""
    from tornado.websocket import websocket_connect

    with ViewerServer(port=0) as srv:
        srv.send_update([], 3, 0.0)

        async def client() -> tuple[int, int]:
            ws = await websocket_connect(ws_url(srv))
            await ws.write_message(json.dumps({"type": "hello"}))
            for text in ('{"type": "ack", "seq": "abc"}', '{"type": "ack", "seq": NaN}', '{"type": "ack", "seq": [1]}',
                         '{"type": "ack", "seq": true}', '{"type": "ack", "seq": -5}', '{"type": "ack", "seq": 4}',
                         '{"type": "ack", "seq": 1e400}', '{"type": "ack", "seq": 99999999999999999999}',
                         '{"type": "ack"}', "not json", "[1, 2]", "[" * 50_000):
                await ws.write_message(text)
            await ws.write_message(json.dumps({"type": "ack", "seq": 2, "t": "x"}))
            for _ in range(200):
                if srv.acked_seq == 2:
                    break
                await asyncio.sleep(0.01)
            bad = srv.bad_messages
            ws.close()
            return srv.acked_seq, bad

        acked, bad = run_async(client)
        assert acked == 2  # only the valid ack counted
        assert bad == 12
        assert srv.acks()[-1][0] == 2 and srv.acks()[-1][2]["t"] is None
        assert srv.wait_ack(3, 0.05) is False  # a huge seq never pretended update 3 was shown


def test_host_and_origin_rules() -> None:
    with ViewerServer(port=0, allowed_hosts=["MyBox.lan"]) as srv:
        ok = ["127.0.0.1:1", "127.9.9.9:7000", "localhost:7000", "localhost.:7000", "[::1]:7000", "mybox.lan:80"]
        bad = ["evil.example", "mybox.lan.evil:80", "192.168.1.5:7000", "[::1", "127.0.0.1:x", "a b",
               "localhost:7000:1"]
        assert all(srv.host_allowed(h) for h in ok), [h for h in ok if not srv.host_allowed(h)]
        assert not any(srv.host_allowed(h) for h in bad), [h for h in bad if srv.host_allowed(h)]
        assert srv.origin_ok("http://127.0.0.1:8000", "127.0.0.1:8000")  # through ssh -L 8000:...
        assert srv.origin_ok("HTTP://LOCALHOST:7000", "localhost:7000")
        for origin, host in (("http://127.0.0.1:8000", "127.0.0.1:7000"), ("null", "127.0.0.1:7000"),
                             ("http://evil.example:7000", "evil.example:7000"), ("file://", "127.0.0.1:7000"),
                             ("http://127.0.0.1:7000/x", "127.0.0.1:7000")):
            assert not srv.origin_ok(origin, host), origin
    with pytest.raises(Exception, match="16 characters"):
        ViewerServer(port=0, token="short")
