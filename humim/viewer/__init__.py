"""Browser viewer on meshcat: skeleton, goals, ground truth, camera frustum and the video frame.

* :class:`~humim.viewer.server.ViewerServer` — loopback web server speaking meshcat's protocol,
  in-process in a thread (no subprocess, closes cleanly).
* :class:`~humim.viewer.scene.SkeletonScene` — the meshcat commands of the scene; axes conventions.
* :class:`~humim.viewer.live.LiveViewer` — non-blocking live view for a tracker.
* :mod:`humim.viewer.playback` — ``humim view``: a finished result with a time slider.
* :mod:`humim.viewer.posing` — ``humim pose``: interactive IK posing page; seen through a camera
  over a video frame, ``humim init`` (the first pose by hand).

Every server obeys only its own pages: a per-session token in the printed URL, the Host header
checked, state changes by JSON POST from the same origin only (see ``server.py`` and docs/viewer.md).

The pages live in ``humim/viewer/static`` and are served under ``/viewer/``.
"""

from .live import LiveStats as LiveStats
from .live import LiveViewer as LiveViewer
from .scene import SceneStyle as SceneStyle
from .scene import SkeletonScene as SkeletonScene
from .server import ViewerServer as ViewerServer
