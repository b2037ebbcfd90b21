"""Space itself: poses, the robot's geometry, robot types, maps of rooms and their rasters."""

from .errors import BeliefbotError, MapError
from .geometry import PIONEER_3DX, RobotGeometry
from .loaders import builtin_worlds, load_aria_map, load_map, load_map_server, load_toml_world, map_from_raster
from .map import DEFAULT_SURFACE, SURFACES, Map, OccupancyGrid, Surface
from .pose import Pose, compose_poses, wrap_angle, wrap_angles
from .robots import LAB_TYPE, RobotType, robot_type, robot_types

__all__ = [
    "BeliefbotError", "MapError", "PIONEER_3DX", "RobotGeometry", "Map", "OccupancyGrid", "Pose",
    "Surface", "SURFACES", "DEFAULT_SURFACE",
    "wrap_angle", "wrap_angles", "compose_poses", "builtin_worlds", "load_map", "load_toml_world", "load_map_server",
    "load_aria_map", "map_from_raster", "RobotType", "robot_type", "robot_types", "LAB_TYPE",
]
