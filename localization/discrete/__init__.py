"""The lab's discrete state estimation: the generic Bayes estimator over a finite set of states
with actions and observations, the colored grid world built on it, and the diagnosis models
(the copier, the ventilated patient).

The pose filter (the grid over (x, y, theta), its models, tables and pictures, and the particle
filter) is the rest of ``beliefbot.localization``; it does not use this package.
"""

from .estimator import EstimatorError, ImpossibleObservation, ModelError, StateEstimator, UnknownValueError
from .gridworld import GridWorldError, World, named_world

__all__ = ["StateEstimator", "EstimatorError", "ModelError", "UnknownValueError", "ImpossibleObservation",
           "World", "GridWorldError", "named_world"]
