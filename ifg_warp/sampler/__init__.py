"""Stage 4, the learned sampler: what a depth camera sees of an object (observations) and its basis point set
(BPS) features, the input of the BPS-conditioned diffusion model; training it on a dataset folder (:func:`train`) and
sampling grasps from a checkpoint (:func:`sample_grasps`). docs/sampler.md."""

from .bps import Bps, BpsCfg, BpsError, BpsResult, ball_points
from .data import TrainError, TrainingData, prepare_data
from .observations import (DepthNoiseCfg, Observation, ObservationCfg, ObservationError, add_depth_noise,
                           backproject, centre_cloud, load_point_cloud, observation_cameras, observe, observe_scene,
                           subsample)
from .refine import refine_grasps
from .sample import SampleError, sample_grasps
from .scene_sample import SceneSampleResult, sample_scene_grasps
from .training import TrainCfg, TrainResult, train

__all__ = [
    "Bps", "BpsCfg", "BpsError", "BpsResult", "ball_points",
    "DepthNoiseCfg", "Observation", "ObservationCfg", "ObservationError", "add_depth_noise", "backproject",
    "centre_cloud", "load_point_cloud", "observation_cameras", "observe", "observe_scene", "subsample",
    "TrainError", "TrainingData", "prepare_data", "SampleError", "sample_grasps", "refine_grasps", "SceneSampleResult", "sample_scene_grasps", "TrainCfg", "TrainResult", "train",
]
