"""Browser viewer on meshcat: skeleton, goals, ground truth, camera frustum and the video frame.

* :class:`~humim.viewer.server.ViewerServer` — loopback web server speaking meshcat's protocol,
  in-process in a thread (no subprocess, closes cleanly).
* :class:`~humim.viewer.scene.SkeletonScene` — the meshcat commands of the scene; axes conventions.
* :class:`~humim.viewer.live.LiveViewer` — non-blocking live view for a tracker.
* :mod:`humim.viewer.playback` — ``humim view``: a finished result with a time slider.
* :mod:`humim.viewer.posing` — ``humim pose``: interactive IK posing page.

The pages live in ``humim/viewer/static`` and are served under ``/viewer/``.
"""

from .live import LiveStats as LiveStats
from .live import LiveViewer as LiveViewer
from .scene import SceneStyle as SceneStyle
from .scene import SkeletonScene as SkeletonScene
from .server import ViewerServer as ViewerServer
