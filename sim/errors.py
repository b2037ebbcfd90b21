"""Errors of the simulator: SimError, a RobotError, so a brain catches it like any robot's."""

from beliefbot.robot.errors import RobotError


class SimError(RobotError):
    """A simulator asked for something impossible: a bad knob, a pose inside a wall."""


class EmulatorError(SimError):
    """An emulator that cannot be set up as asked (bad fault option, port in use, ...)."""
