"""The PyBullet simulation of a Pioneer in a map, and the P2OS emulator served from it."""

from .emulator import Emulator, EmulatorError, Faults, P2OSServer, PtyLink, TcpLink
from .errors import SimError
from .odometry import OdometryModel
from .pioneer import DriveModel, PioneerSim
from .robot import SimRobot, open_sim_url
from .sonar import PRESETS, SonarModel
from .world import Scene, build_world

__all__ = ["DriveModel", "OdometryModel", "PioneerSim", "SimError", "SimRobot", "SonarModel",
           "PRESETS", "Scene", "build_world", "open_sim_url",
           "Emulator", "EmulatorError", "Faults", "P2OSServer", "PtyLink", "TcpLink"]
