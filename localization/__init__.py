"""State estimation: the generic discrete estimator, the pose grid and the grid Bayes filter.

Runs on recorded data alone: nothing here imports a robot driver or the simulator.
"""

from .errors import LocalizationError
from .grid import PoseGrid
from .ranges import expected_ranges

__all__ = ["LocalizationError", "PoseGrid", "expected_ranges"]
