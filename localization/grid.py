"""The discretised pose space: a uniform (x, y, theta) grid embedded in a map's bounds."""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry

from .errors import LocalizationError
from .sensor import RANGE_BINS


class PoseGrid:
    """nx x ny x ntheta cells over a map; arrays over it are indexed [ix, iy, itheta].

    Cell (ix, iy) covers x in [xmin + ix*dx, xmin + (ix+1)*dx) (likewise y) and has its
    centre in the middle; heading bin itheta is centred on -pi + itheta*dtheta. ``PoseGrid(map,
    k)`` is the lab's k x k x k grid.
    """

    def __init__(self, map: Map, nx: int, ny: int | None = None, ntheta: int | None = None, *,
                 geometry: RobotGeometry = PIONEER_3DX):
        ny = nx if ny is None else ny
        ntheta = nx if ntheta is None else ntheta
        for name, value in (("nx", nx), ("ny", ny), ("ntheta", ntheta)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise LocalizationError(f"grid size {name}={value!r}: expected a positive integer")
        self.map = map
        self.geometry = geometry
        self.nx, self.ny, self.ntheta = int(nx), int(ny), int(ntheta)
        xmin, ymin, xmax, ymax = map.bounds
        self.dx = (xmax - xmin) / self.nx
        self.dy = (ymax - ymin) / self.ny
        self.dtheta = 2.0 * math.pi / self.ntheta
        #: cell-centre coordinates: xs (nx,), ys (ny,) metres, thetas (ntheta,) radians
        self.xs = xmin + (np.arange(self.nx) + 0.5) * self.dx
        self.ys = ymin + (np.arange(self.ny) + 0.5) * self.dy
        self.thetas = -math.pi + np.arange(self.ntheta) * self.dtheta

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.nx, self.ny, self.ntheta)

    @property
    def size(self) -> int:
        return self.nx * self.ny * self.ntheta

    @cached_property
    def free(self) -> np.ndarray:
        """Cells the robot can occupy: bool (nx, ny), centre outside the grown obstacles."""
        free = ~self.map.blocked(self.xs, self.ys, self.geometry.radius)
        free.setflags(write=False)
        return free

    def pose_to_indices(self, pose: Pose) -> tuple[int, int, int]:
        """The cell holding ``pose``; a pose outside the map's bounds is an error."""
        xmin, ymin, xmax, ymax = self.map.bounds
        if not (xmin <= pose.x <= xmax and ymin <= pose.y <= ymax):
            raise LocalizationError(f"pose {pose} is outside the map's bounds {self.map.bounds}")
        ix = min(self.nx - 1, int((pose.x - xmin) / self.dx))
        iy = min(self.ny - 1, int((pose.y - ymin) / self.dy))
        ith = int(math.floor((pose.theta + math.pi) / self.dtheta + 0.5)) % self.ntheta
        return ix, iy, ith

    def indices_to_pose(self, ix: int, iy: int, itheta: int) -> Pose:
        """The centre of cell (ix, iy, itheta)."""
        if not (0 <= ix < self.nx and 0 <= iy < self.ny and 0 <= itheta < self.ntheta):
            raise LocalizationError(f"cell ({ix}, {iy}, {itheta}) is outside the grid {self.shape}")
        return Pose(self.xs[ix], self.ys[iy], self.thetas[itheta])

    def __repr__(self) -> str:
        return f"PoseGrid({self.map.name!r}, {self.nx}, {self.ny}, {self.ntheta})"


#: the lab's grid, for the lab's rooms: maps no larger than LAB_ROOM_M either way
LAB_GRID = (20, 20, 20)
LAB_ROOM_M = 6.0
#: cells of about this size on a map that is not one of the lab's rooms (``default_shape``)
DEFAULT_CELL_M = 0.10
DEFAULT_HEADING_BINS = 72


def default_shape(map: Map, *, cell_m: float = DEFAULT_CELL_M,
                  ntheta: int = DEFAULT_HEADING_BINS) -> tuple[int, int, int]:
    """The grid for a map nobody chose one for: the lab's 20 x 20 x 20 on a room of at most
    LAB_ROOM_M a side (the lab's rooms), else cells of about ``cell_m`` (10 cm) and ``ntheta``
    heading bins (72: 5 degrees)."""
    if max(map.width, map.height) <= LAB_ROOM_M:
        return LAB_GRID
    return (max(1, round(map.width / cell_m)), max(1, round(map.height / cell_m)), ntheta)


def describe_grid(map: Map, shape: tuple[int, int, int], n_sonars: int) -> str:
    """One line: the grid, its cell size and what a filter over it holds in memory."""
    nx, ny, nt = shape
    cells = nx * ny * nt
    count = f"{cells / 1e6:.1f} M cells" if cells >= 100_000 else f"{cells:,} cells"
    return (f"{map.name}: grid {nx}x{ny}x{nt} ({count} of {100 * map.width / nx:.1f} x "
            f"{100 * map.height / ny:.1f} cm, {360 / nt:.1f} deg), filter memory {filter_bytes(shape, n_sonars) / 1e6:,.0f} MB")


def filter_bytes(shape: tuple[int, int, int], n_sonars: int) -> int:
    """Bytes a fast GridFilter over ``shape`` holds: the range bins (one byte per sonar, the
    ring padded to a multiple of eight), the belief and its one scratch buffer (float64 each),
    three float64 (x, y) marginals, and the sensor model's log table (n_sonars x 256 x 256
    float64). The process around it (Python, numpy, numba, the map) comes on top."""
    nx, ny, nt = shape
    cells = nx * ny * nt
    return (cells * (-(-n_sonars // 8) * 8) + 2 * 8 * cells + 3 * 8 * nx * ny
            + n_sonars * RANGE_BINS * RANGE_BINS * 8)


def available_memory_bytes() -> int | None:
    """The memory this machine can give a new process (MemAvailable), None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None
