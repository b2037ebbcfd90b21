"""Pictures of the grid filter, as the lab draws them: pure functions returning BGR images.

Each panel shows the map from above, one square per (x, y) cell, colored by the value at that
square's best heading relative to the panel's largest value, in decades:

    red     from the maximum down to 1/10 of it
    green   from 1/10 down to 1/100
    blue    from 1/100 down to 1/1000
    purple  below 1/1000 (including zero)
    black   cells the robot cannot occupy

with the walls drawn over them in grey. The belief panel adds the best pose as an orange robot
with a nose, a short black line from the previous best square along the update's odometry,
and optionally the true pose as a cyan robot; the Pr(o|s) panel adds an orange robot at the
pose that explains the reading best. ``render_frame`` puts both side by side under a title
line with the update and step numbers, above a legend; its size depends only on the map and
``width_px``, so frames of one run make a video.
"""

from __future__ import annotations

import cv2
import numpy as np

from beliefbot.maps import Pose
from beliefbot.maps.render import ORANGE, MapView, draw_robot, draw_walls

from .errors import LocalizationError
from .grid import PoseGrid

RED = (40, 40, 220)
GREEN = (60, 180, 60)
BLUE = (230, 130, 40)
PURPLE = (190, 110, 160)
BLACK = (0, 0, 0)
WHITE = (255, 255, 255)
WALL = (170, 170, 170)
TRUE_POSE = (230, 230, 0)
#: colors from more to less likely, and the lower edge of each but the last, relative to the max
LEVEL_COLORS = (RED, GREEN, BLUE, PURPLE)
LEVEL_EDGES = (1e-1, 1e-2, 1e-3)

_TITLE_PX = 30
_LEGEND_PX = 56
_GAP_PX = 10
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def level_colors(values: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Per-cell colors of ``values`` (nx, ny) >= 0 by decade below their max over ``free`` cells.

    Returns ndarray (nx, ny, 3) uint8 BGR; cells outside ``free`` are black.
    """
    v = np.asarray(values, dtype=np.float64)
    top = float(v[free].max()) if free.any() else 0.0
    level = np.full(v.shape, len(LEVEL_COLORS) - 1)
    if top > 0:
        ratio = v / top
        for i, edge in reversed(list(enumerate(LEVEL_EDGES))):
            level[ratio >= edge] = i
    colors = np.array(LEVEL_COLORS, dtype=np.uint8)[level]
    colors[~free] = BLACK
    return colors


def belief_panel(grid: PoseGrid, belief: np.ndarray, *, previous_best: Pose | None = None,
                 delta: Pose | None = None, true_pose: Pose | None = None, width_px: int = 400) -> np.ndarray:
    """The belief: per (x, y) the probability at its best heading; belief (nx, ny, ntheta).

    previous_best and delta (the update's odometry, in the robot frame) draw the odometry line;
    true_pose, when known, is drawn in cyan. Returns (H, W, 3) uint8 BGR, MapView.fit's size.
    """
    b = _check(grid, belief, "belief")
    img, view = _cells(grid, b.max(axis=2), width_px)
    if previous_best is not None and delta is not None:
        ends = np.array([[previous_best.x, previous_best.y], list(previous_best @ delta)[:2]])
        a, e = (tuple(int(v) for v in p) for p in view.to_px(ends))
        cv2.circle(img, a, 3, BLACK, -1, cv2.LINE_AA)
        cv2.line(img, a, e, BLACK, 2, cv2.LINE_AA)
    if true_pose is not None:
        draw_robot(img, view, true_pose, grid.geometry.radius, color=TRUE_POSE)
    draw_robot(img, view, _best_pose(grid, b), grid.geometry.radius, color=ORANGE)
    return img


def likelihood_panel(grid: PoseGrid, likelihood: np.ndarray, *, width_px: int = 400) -> np.ndarray:
    """Pr(o|s): per (x, y) the likelihood at its best heading; likelihood (nx, ny, ntheta).

    The orange robot stands at the most likely pose. Returns (H, W, 3) uint8 BGR.
    """
    lik = _check(grid, likelihood, "likelihood") * grid.free[:, :, None]
    img, view = _cells(grid, lik.max(axis=2), width_px)
    draw_robot(img, view, _best_pose(grid, lik), grid.geometry.radius, color=ORANGE)
    return img


def render_frame(grid: PoseGrid, belief: np.ndarray, likelihood: np.ndarray, *, update: int | None = None,
                 step: int | None = None, previous_best: Pose | None = None, delta: Pose | None = None,
                 true_pose: Pose | None = None, width_px: int = 400) -> np.ndarray:
    """The belief and Pr(o|s) panels side by side, a title line and a legend.

    Returns (H, W, 3) uint8 BGR whose size depends only on the map and width_px.
    """
    left = belief_panel(grid, belief, previous_best=previous_best, delta=delta, true_pose=true_pose,
                        width_px=width_px)
    right = likelihood_panel(grid, likelihood, width_px=width_px)
    h, w = left.shape[:2]
    frame = np.full((_TITLE_PX + h + _LEGEND_PX, 2 * w + _GAP_PX, 3), 255, dtype=np.uint8)
    frame[_TITLE_PX:_TITLE_PX + h, :w] = left
    frame[_TITLE_PX:_TITLE_PX + h, w + _GAP_PX:] = right
    numbers = "   ".join(f"{name} {value}" for name, value in (("update", update), ("step", step))
                         if value is not None)
    _text(frame, f"belief   {numbers}".rstrip(), (8, 20))
    _text(frame, "Pr(o|s): how well each pose explains the reading", (w + _GAP_PX + 8, 20))
    _legend(frame, _TITLE_PX + h + 8)
    return frame


def _check(grid: PoseGrid, values: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != grid.shape:
        raise LocalizationError(f"{what} of shape {v.shape}; the grid {grid!r} needs {grid.shape}")
    return v


def _best_pose(grid: PoseGrid, values: np.ndarray) -> Pose:
    return grid.indices_to_pose(*np.unravel_index(int(np.argmax(values)), values.shape))


def _cells(grid: PoseGrid, values: np.ndarray, width_px: int) -> tuple[np.ndarray, MapView]:
    """The map view with one colored square per cell and the walls on top."""
    view = MapView.fit(grid.map, width_px)
    img = view.blank()
    colors = level_colors(values, grid.free)
    xmin, ymin, xmax, ymax = grid.map.bounds
    (c0, r0), (c1, r1) = view.to_px(np.array([[xmin, ymax], [xmax, ymin]]))
    # rows of the image run north to south: transpose to (ny, nx) and flip
    squares = np.ascontiguousarray(colors.transpose(1, 0, 2)[::-1])
    img[r0:r1, c0:c1] = cv2.resize(squares, (c1 - c0, r1 - r0), interpolation=cv2.INTER_NEAREST)
    draw_walls(img, view, grid.map, color=WALL)
    return img, view


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.5) -> None:
    cv2.putText(img, text, org, _FONT, scale, BLACK, 1, cv2.LINE_AA)


def _legend(frame: np.ndarray, top: int) -> None:
    """Swatches with labels, in two rows along the bottom of the frame."""
    entries = [(RED, "max to 1/10"), (GREEN, "1/10 to 1/100"), (BLUE, "1/100 to 1/1000"),
               (PURPLE, "below 1/1000"), (BLACK, "unoccupiable")]
    x = 8
    for color, label in entries:
        cv2.rectangle(frame, (x, top), (x + 14, top + 14), color, -1)
        _text(frame, label, (x + 20, top + 12), 0.42)
        x += 28 + cv2.getTextSize(label, _FONT, 0.42, 1)[0][0]
    x, y = 8, top + 28
    for color, label, kind in ((ORANGE, "best pose", "robot"), (TRUE_POSE, "true pose", "robot"),
                               (BLACK, "odometry since the last update", "line")):
        if kind == "robot":
            cv2.circle(frame, (x + 7, y + 7), 6, color, 2, cv2.LINE_AA)
            cv2.line(frame, (x + 7, y + 7), (x + 14, y + 7), color, 2, cv2.LINE_AA)
        else:
            cv2.line(frame, (x, y + 7), (x + 14, y + 7), color, 2, cv2.LINE_AA)
        _text(frame, label, (x + 20, y + 12), 0.42)
        x += 28 + cv2.getTextSize(label, _FONT, 0.42, 1)[0][0]

