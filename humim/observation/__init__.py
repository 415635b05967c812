"""Observation model p(image | pose): limb projection, colour/texture histograms, EMD, background.

See :mod:`humim.observation.likelihood` for the model and its equations.
"""

from .background import align_background as align_background
from .background import complete_background as complete_background
from .background import foreground_mask as foreground_mask
from .background import median_background as median_background
from .emd import SlicedEMD as SlicedEMD
from .emd import emd_1d as emd_1d
from .emd import emd_circular as emd_circular
from .emd import emd_exact as emd_exact
from .emd import polar_marginal_emd as polar_marginal_emd
from .features import COLOUR_GRID as COLOUR_GRID
from .features import TEXTURE_GRID as TEXTURE_GRID
from .features import PolarGrid as PolarGrid
from .keypoints import DETECTION_MAP as DETECTION_MAP
from .keypoints import FrameKeypoints as FrameKeypoints
from .keypoints import KeypointEvidence as KeypointEvidence
from .keypoints import KeypointParams as KeypointParams
from .likelihood import LikelihoodParams as LikelihoodParams
from .likelihood import ObservationModel as ObservationModel
from .likelihood import PreparedFrame as PreparedFrame
from .projection import LimbProjector as LimbProjector
