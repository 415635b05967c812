"""humim: 3-D human motion from one ordinary camera.

A URDF skeleton (Pinocchio), a projected-gradient IK solver with box joint limits, and
particle-filter trackers over joint angles or end-effector positions. Submodules, one per stage of
the data flow: skeleton, ik, camera, synth, io, observation, motion, filter, trackers, pipeline,
export, metrics, angles, clinical, formats, report, viewer, cli.
"""

from .camera import Camera as Camera
from .exceptions import ClipError as ClipError
from .exceptions import HumimError as HumimError
from .exceptions import InvalidFrame as InvalidFrame
from .exceptions import InvalidJoint as InvalidJoint
from .exceptions import InvalidParameter as InvalidParameter
from .exceptions import ShapeError as ShapeError
from .exceptions import URDFError as URDFError
from .ik import IKOptions as IKOptions
from .ik import IKResult as IKResult
from .ik import IKSolver as IKSolver
from .ik import LineGoal as LineGoal
from .ik import OrientationGoal as OrientationGoal
from .ik import PositionGoal as PositionGoal
from .ik import PostureGoal as PostureGoal
from .ik import solve_ik as solve_ik
from .skeleton import Limb as Limb
from .skeleton import Skeleton as Skeleton

__version__ = "0.1.0"
