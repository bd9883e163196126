"""Stage 4, the learned sampler: what a depth camera sees of an object (observations) and its basis point set
(BPS) features, the input of the BPS-conditioned diffusion model."""

from .bps import Bps, BpsCfg, BpsError, BpsResult, ball_points
from .observations import (DepthNoiseCfg, Observation, ObservationCfg, ObservationError, add_depth_noise,
                           backproject, centre_cloud, load_point_cloud, observation_cameras, observe, subsample)

__all__ = [
    "Bps", "BpsCfg", "BpsError", "BpsResult", "ball_points",
    "DepthNoiseCfg", "Observation", "ObservationCfg", "ObservationError", "add_depth_noise", "backproject",
    "centre_cloud", "load_point_cloud", "observation_cameras", "observe", "subsample",
]
