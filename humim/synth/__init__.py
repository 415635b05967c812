"""Synthetic monocular clips with exact ground truth.

* :func:`make_clip` writes a clip folder (video, background.png, scene.json, init.json, truth.npz).
* :class:`Renderer` ray-casts any skeleton's limbs through a :class:`~humim.camera.Camera`.
* :func:`make_motion` builds joint trajectories (seated exercises, CSV replay).
"""

from .background import SceneLayout as SceneLayout
from .background import load_background_image as load_background_image
from .background import procedural_background as procedural_background
from .clip import SynthSettings as SynthSettings
from .clip import default_camera as default_camera
from .clip import load_skeleton as load_skeleton
from .clip import make_clip as make_clip
from .motions import describe_motions as describe_motions
from .motions import load_motion_csv as load_motion_csv
from .motions import make_motion as make_motion
from .motions import motion_names as motion_names
from .render import DEFAULT_MATERIALS as DEFAULT_MATERIALS
from .render import Layers as Layers
from .render import Lighting as Lighting
from .render import Material as Material
from .render import Renderer as Renderer
