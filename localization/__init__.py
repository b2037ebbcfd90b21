"""State estimation: the generic discrete estimator, the pose grid and the grid Bayes filter.

Runs on recorded data alone: nothing here imports a robot driver or the simulator.
"""

from .errors import LocalizationError
from .estimator import EstimatorError, ImpossibleObservation, ModelError, StateEstimator, UnknownValueError
from .estimate import PoseEstimate
from .filter import Correction, GridFilter, PoseSpread
from .grid import PoseGrid
from .gridworld import GridWorldError, World, named_world
from .metrics import Quality, quality
from .motion import MotionModel
from .ranges import expected_ranges
from .render import render_frame
from .sensor import (BeamSensor, GaussianSensor, SensorModel, SensorModelError, load_sensor_model,
                     save_sensor_model, sensor_model_from_spec)

__all__ = ["LocalizationError", "PoseGrid", "StateEstimator", "EstimatorError", "ModelError",
           "UnknownValueError", "ImpossibleObservation", "World", "GridWorldError", "named_world",
           "expected_ranges", "GridFilter", "Correction", "PoseSpread", "PoseEstimate", "MotionModel",
           "SensorModel",
           "GaussianSensor", "BeamSensor", "SensorModelError", "load_sensor_model", "save_sensor_model",
           "sensor_model_from_spec",
           "Quality", "quality", "render_frame"]
