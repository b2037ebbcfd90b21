"""State estimation, in two parts.

- ``discrete/``: the lab's generic discrete Bayes estimator, its grid world and the diagnosis
  models (``beliefbot.localization.discrete``).
- The rest: pose estimation for the robot: ``grid`` (the (x, y, theta) cells), ``ranges`` (the
  expected-range table), ``motion`` and ``sensor`` (the models; ``adaptive``, the sonar model the filters re-estimate as they run), ``filter`` (the grid Bayes
  filter; its numpy reference ``filter_reference``, compiled ``filter_kernels``, fast backend
  ``filter_numba`` and ``selective`` updates), ``mcl`` (the particle filter), ``protocol``
  (``Filter``, what both satisfy), ``estimate`` (the sub-cell estimate both report),
  ``metrics``, ``calibration``, and the pictures (``render``, ``particles_render``, ``video``).

Runs on recorded data alone: nothing here imports a robot driver or the simulator.
"""

from .adaptive import AdaptiveSensor
from .errors import LocalizationError
from .discrete import (EstimatorError, GridWorldError, ImpossibleObservation, ModelError, StateEstimator,
                       UnknownValueError, World, named_world)
from .estimate import PoseEstimate
from .filter import Correction, GridFilter, PoseSpread
from .grid import PoseGrid
from .metrics import Quality, quality
from .motion import MotionModel
from .protocol import Filter
from .ranges import expected_ranges
from .render import render_frame
from .sensor import (BeamSensor, GaussianSensor, SensorModel, SensorModelError, load_sensor_model,
                     save_sensor_model, sensor_model_from_spec)

__all__ = ["LocalizationError", "PoseGrid", "StateEstimator", "EstimatorError", "ModelError",
           "UnknownValueError", "ImpossibleObservation", "World", "GridWorldError", "named_world",
           "expected_ranges", "Filter", "GridFilter", "Correction", "PoseSpread", "PoseEstimate", "MotionModel",
           "SensorModel", "AdaptiveSensor",
           "GaussianSensor", "BeamSensor", "SensorModelError", "load_sensor_model", "save_sensor_model",
           "sensor_model_from_spec",
           "Quality", "quality", "render_frame"]
