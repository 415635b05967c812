"""Live view of a running tracker: latest frame wins, never blocks the caller.

``update()`` only stores references to its arguments under a lock (copying the image) and
wakes a sender thread; the sender builds the scene commands (forward kinematics, JPEG
encoding) and sends at most ``max_rate`` updates per second, and — when a humim page is
connected — waits until that page has shown the previous update (its ack) before sending the
next one, so the browser's lag stays about one frame however slowly it renders. Updates that
arrive meanwhile replace each other; only the newest is drawn. While no page is connected
nothing is encoded or sent at all.
"""

from __future__ import annotations

import functools
import json
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter
from ..skeleton import Skeleton
from .scene import SceneStyle, SkeletonScene
from .server import ViewerServer, pack


@dataclass
class LiveStats:
    """Counters of a LiveViewer.

    Attributes:
        updates: calls of ``update()``.
        sent: updates sent to the browser (the others were superseded).
        acked: highest update number a page has shown (-1: none).
        update_seconds: total time spent inside ``update()`` in the caller's thread [s].
        send_seconds: total time the sender thread spent building and sending updates [s].
    """

    updates: int = 0
    sent: int = 0
    acked: int = -1
    update_seconds: float = 0.0
    send_seconds: float = 0.0


class LiveViewer:
    """Browser view of a tracker: skeleton, goals, ground truth and the current video frame.

    Args:
        skeleton: the tracked skeleton.
        camera: the clip's camera (frustum and the video plane); None shows the skeleton only.
        host, port: where the server listens (default loopback; port None tries 7000 upwards,
            0 any free port).
        max_rate: cap on updates sent per second.
        ack_timeout: longest wait [s] for a page to show an update before sending the next anyway.
        in_flight: updates sent but not yet shown by a connected page. 1 (default) is best with
            software WebGL: a second update in flight only competes for the same CPU (measured:
            half the frames shown and three times the lag).
        style: colours and sizes.
        print_url: print the page URL on stderr.
        home: the page the URL opens (``/viewer/live.html``; ``humim live`` serves ``/viewer/session.html``).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        camera: Camera | None = None,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        max_rate: float = 12.0,
        ack_timeout: float = 1.0,
        in_flight: int = 1,
        style: SceneStyle | None = None,
        print_url: bool = True,
        home: str = "/viewer/live.html",
        cameras: Sequence[Camera] = (),
    ) -> None:
        if not max_rate > 0:
            raise InvalidParameter(f"LiveViewer max_rate must be > 0 updates/s, got {max_rate}")
        self.scene = SkeletonScene(skeleton, camera, style=style, cameras=cameras)
        self._nq = skeleton.nq
        self.max_rate = float(max_rate)
        self.ack_timeout = float(ack_timeout)
        if int(in_flight) < 1:
            raise InvalidParameter(f"LiveViewer in_flight must be >= 1, got {in_flight}")
        self.in_flight = int(in_flight)
        self.server = ViewerServer(host=host, port=port, home=home)
        self.server.send(self.scene.setup_commands())
        self.server.send(self.scene.pose_commands(skeleton.rest()))
        self.stats = LiveStats()
        self._cond = threading.Condition()
        self._latest: tuple[Any, ...] | None = None
        self._closing = False
        self._seq = 0
        self._thread = threading.Thread(target=self._sender, name="humim-live-sender", daemon=True)
        self._thread.start()
        if print_url:
            print(f"humim viewer: {self.url}", file=sys.stderr)

    @property
    def url(self) -> str:
        """The live page, ``http://127.0.0.1:PORT/viewer/live.html``."""
        return self.server.url

    def update(
        self,
        image_bgr: np.ndarray | None,
        q: np.ndarray,
        goals: Mapping[str, Any] | Sequence[Any] | None = None,
        truth_q: np.ndarray | None = None,
        images: Sequence[np.ndarray | None] = (),
        *,
        info: Mapping[str, Any] | None = None,
        t: float | None = None,
    ) -> None:
        """Show a new frame (non-blocking; the newest update supersedes unsent ones).

        Args:
            image_bgr: video frame (H, W, 3) uint8 BGR, or None to keep the previous one.
            q: estimated joint vector (nq,) [rad].
            goals: end-effector goals: name -> world position (3,) [m], or objects with ``.target``.
            truth_q: ground-truth joint vector (nq,), or None to hide the truth skeleton.
            images: the further cameras' frames (``cameras``, in order; None keeps one's previous frame).
            info: data shown with this update (the page gets it as ``msg.live`` in its ``humim.onDisplay``
                listeners, when the update is on screen): JSON values, no NaN or infinity (use None).
            t: ``time.time()`` the update stands for, e.g. when its frame was captured [s] (default:
                now): the page's lag (``humim.lags``) is measured from it.
        """
        t0 = time.perf_counter()
        q = np.array(q, dtype=float)
        if q.shape != (self._nq,):
            raise InvalidParameter(f"LiveViewer.update: q must have shape ({self._nq},), got {q.shape}")
        img = None if image_bgr is None else np.array(image_bgr, copy=True)
        tq = None if truth_q is None else np.array(truth_q, dtype=float)
        gl = None if goals is None else (dict(goals) if isinstance(goals, Mapping) else list(goals))
        extra = None
        if info is not None:
            try:  # the page's JSON.parse refuses NaN: a bad value is the caller's error, not a frozen page
                json.dumps(info, allow_nan=False)
            except (TypeError, ValueError) as e:
                raise InvalidParameter(f"LiveViewer.update: info must be JSON without NaN or infinity ({e})") from None
            extra = {"live": dict(info)}
        stamp = time.time() if t is None else float(t)
        if len(images) > len(self.scene.cameras):
            raise InvalidParameter(f"LiveViewer.update: {len(images)} further images for "
                                   f"{len(self.scene.cameras)} further cameras")
        more = [None if m is None else np.array(m, copy=True) for m in images]
        more += [None] * (len(self.scene.cameras) - len(more))
        with self._cond:
            prev = self._latest
            if img is None and prev is not None:
                img = prev[0]  # an unsent image is not lost when the next update has none
            if prev is not None:  # a further camera's unsent image is not lost either
                more = [m if m is not None else p for m, p in zip(more, prev[6], strict=True)]
            self._latest = (img, q, gl, tq, stamp, extra, more)
            self.stats.updates += 1
            self._cond.notify()
        self.stats.update_seconds += time.perf_counter() - t0

    def _sender(self) -> None:
        interval = 1.0 / self.max_rate
        last_send = -1e9
        last_seq = -1
        while True:
            with self._cond:
                # nothing to do without a new update, or without anyone watching: the newest
                # update waits (costing nothing) until a page connects
                while (self._latest is None or self.server.n_clients == 0) and not self._closing:
                    self._cond.wait(0.2 if self._latest is not None else None)
                if self._closing:
                    return
            # pace: at most max_rate per second, and one update in flight per humim page
            wait = last_send + interval - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            need = last_seq - self.in_flight + 1
            if need >= 1 and self.server.n_humim_clients > 0:
                deadline = time.monotonic() + self.ack_timeout
                while not self._closing and time.monotonic() < deadline:
                    if self.server.wait_ack(need, 0.05):
                        break
            with self._cond:
                if self._closing:
                    return
                item, self._latest = self._latest, None
            if item is None:
                continue
            t0 = time.perf_counter()
            img, q, goals, tq, t_update, extra, more = item
            try:
                cmds = self.scene.pose_commands(q)
                cmds += self.scene.goal_commands(goals)
                cmds += self.scene.truth_commands(tq)
                cmds += [self.scene.frame_command(m, view=i) for i, m in enumerate(more, start=1) if m is not None]
                self._seq += 1
                last_seq = self._seq
                if img is not None and self.scene.camera is not None:
                    jpeg = self.scene.encode(img)
                    self.server.send_update(
                        [pack(c) for c in cmds],
                        last_seq,
                        t_update,
                        self.scene.image_path,
                        jpeg=jpeg,
                        image_command=functools.partial(self.scene.frame_command, jpeg),
                        **(extra or {}),
                    )
                else:
                    self.server.send_update([pack(c) for c in cmds], last_seq, t_update, **(extra or {}))
                self.stats.sent += 1
            except Exception as e:  # noqa: BLE001 - a bad update must not kill the viewer
                print(f"humim viewer: update failed: {e}", file=sys.stderr)
            last_send = time.monotonic()
            self.stats.send_seconds += time.perf_counter() - t0
            self.stats.acked = self.server.acked_seq

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until the latest update has been sent (and shown, if a page is connected)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._cond:
                idle = self._latest is None
            if idle and (self.server.n_humim_clients == 0 or self.server.acked_seq >= self._seq):
                return True
            time.sleep(0.01)
        return False

    def close(self) -> None:
        """Stop the sender thread and the server (idempotent)."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.server.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
