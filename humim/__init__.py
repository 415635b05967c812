"""humim: 3-D human motion from one ordinary camera.

A URDF skeleton (Pinocchio), a projected-gradient IK solver with box joint limits, and
particle-filter trackers over joint angles or end-effector positions.
"""

from .exceptions import (
    ClipError as ClipError,
)
from .exceptions import (
    HumimError as HumimError,
)
from .exceptions import (
    InvalidFrame as InvalidFrame,
)
from .exceptions import (
    InvalidJoint as InvalidJoint,
)
from .exceptions import (
    InvalidParameter as InvalidParameter,
)
from .exceptions import (
    ShapeError as ShapeError,
)
from .exceptions import (
    URDFError as URDFError,
)
from .skeleton import Limb as Limb
from .skeleton import Skeleton as Skeleton

__version__ = "0.1.0"
