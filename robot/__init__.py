"""The hardware abstraction: the Robot interface, robot URLs, run logs, record and replay."""

from .base import Robot
from .errors import ConnectionLost, ForeignLogError, LogError, NotSupported, ReplayError, RobotError, RobotURLError
from .log import GapRecord, LogHeader, LogWriter, RunLog, StepRecord, read_log
from .p2os import P2OSError
from .pioneer import MotionLimits, PioneerRobot
from .reconnect import ReconnectingRobot, ReconnectPolicy
from .recording import RecordingRobot, ReplayRobot
from .urls import open_robot, register_scheme, split_query, split_url

__all__ = [
    "Robot", "RobotError", "RobotURLError", "NotSupported", "ConnectionLost", "LogError", "ReplayError", "ForeignLogError",
    "GapRecord", "LogHeader", "LogWriter", "RunLog", "StepRecord", "read_log", "RecordingRobot", "ReplayRobot",
    "ReconnectingRobot", "ReconnectPolicy",
    "open_robot", "register_scheme", "split_query", "split_url",
    "P2OSError", "PioneerRobot", "MotionLimits",
]
