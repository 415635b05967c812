"""Synthetic clips with exact ground truth: one or several cameras, optional depth.

* :func:`make_clip` writes a clip folder (video, background.png, scene.json, init.json, truth.npz,
  truth_body.json; videos/ and backgrounds/ for several cameras; depth/); docs/synth.md.
* :class:`Renderer` ray-casts any skeleton's limbs through a :class:`~humim.camera.Camera`.
* :func:`make_motion` builds joint trajectories (seated exercises, CSV replay, and with a moving root:
  standing motions of the full body, seated shifts; :mod:`humim.synth.root_motions`).
* :mod:`humim.synth.people`: bodies, clothes and skin that are not the tracked model's.
* :mod:`humim.synth.depth`: a consumer depth sensor's noise, quantisation and holes.
"""

from .background import SceneLayout as SceneLayout
from .background import load_background_image as load_background_image
from .background import procedural_background as procedural_background
from .background import procedural_background_depth as procedural_background_depth
from .clip import CAMERA_RIG as CAMERA_RIG
from .clip import FULL_BODY_URDF as FULL_BODY_URDF
from .clip import SynthSettings as SynthSettings
from .clip import default_camera as default_camera
from .clip import load_skeleton as load_skeleton
from .clip import make_clip as make_clip
from .clip import rig_cameras as rig_cameras
from .depth import DepthSensor as DepthSensor
from .depth import DepthSimulator as DepthSimulator
from .motions import describe_motions as describe_motions
from .motions import load_motion_csv as load_motion_csv
from .motions import make_motion as make_motion
from .motions import motion_names as motion_names
from .people import PRESETS as PRESETS
from .people import Appearance as Appearance
from .people import Person as Person
from .people import person_preset as person_preset
from .people import random_person as random_person
from .render import DEFAULT_MATERIALS as DEFAULT_MATERIALS
from .render import Layers as Layers
from .render import Lighting as Lighting
from .render import Material as Material
from .render import Outfit as Outfit
from .render import Renderer as Renderer
from .root_motions import describe_root_motions as describe_root_motions
from .root_motions import root_motion_names as root_motion_names
