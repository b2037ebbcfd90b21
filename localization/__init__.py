"""State estimation: the generic discrete estimator, the pose grid and the grid Bayes filter.

Runs on recorded data alone: nothing here imports a robot driver or the simulator.
"""

from .errors import LocalizationError
from .estimator import EstimatorError, ImpossibleObservation, ModelError, StateEstimator, UnknownValueError
from .grid import PoseGrid
from .gridworld import GridWorldError, World, named_world
from .ranges import expected_ranges

__all__ = ["LocalizationError", "PoseGrid", "StateEstimator", "EstimatorError", "ModelError",
           "UnknownValueError", "ImpossibleObservation", "World", "GridWorldError", "named_world",
           "expected_ranges"]
