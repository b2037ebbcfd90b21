"""Errors of the robot layer: one root, RobotError, and what a brain can catch by kind."""

from beliefbot.maps.errors import BeliefbotError


class RobotError(BeliefbotError):
    """Root of everything the robot layer raises."""


class RobotURLError(RobotError):
    """A robot URL with an unknown scheme or a malformed body."""


class NotSupported(RobotError):
    """The robot cannot do this (true_pose on hardware, kidnap outside a simulator)."""


class ConnectionLost(RobotError):
    """The robot stopped talking (no packets for too long, or the link closed)."""


class LogError(RobotError):
    """A run log that cannot be read: wrong format or version, or a malformed line."""


class ReplayError(RobotError):
    """A replay asked for something its log does not hold, or does not match."""


class ForeignLogError(RobotError):
    """A recording made by another system (a CARMEN log) that cannot be read or converted."""
