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
the sub-cell estimate as a magenta dot inside its 2-sigma ellipse in x-y, and optionally the
true pose as a cyan robot; the Pr(o|s) panel adds an orange robot at the pose that explains
the reading best. ``render_frame`` puts both side by side under their titles (wrapped to the
panel's width), above a legend; on a building-sized map a third panel zooms in on the
estimate. A frame's size depends only on the map and ``width_px``, so frames of one run make
a video.

Panels are ``width_px`` wide and as tall as the map's aspect makes them, up to MAX_ASPECT
times the width (a taller map is fitted to that height instead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from beliefbot.maps import Map, Pose
from beliefbot.maps.render import ORANGE, MapView, WallLayer, draw_robot, draw_walls

from .errors import LocalizationError
from .estimate import PoseEstimate
from .grid import PoseGrid

RED = (40, 40, 220)
GREEN = (60, 180, 60)
BLUE = (230, 130, 40)
PURPLE = (190, 110, 160)
BLACK = (0, 0, 0)
WHITE = (255, 255, 255)
WALL = (170, 170, 170)
TRUE_POSE = (230, 230, 0)
ESTIMATE = (200, 0, 200)
#: colors from more to less likely, and the lower edge of each but the last, relative to the max
LEVEL_COLORS = (RED, GREEN, BLUE, PURPLE)
LEVEL_EDGES = (1e-1, 1e-2, 1e-3)

_LINE_PX = 20
_LEGEND_PX = 56
_GAP_PX = 10
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TITLE_SCALE = 0.5
#: a panel is at most this many times as tall as it is wide
MAX_ASPECT = 2.0
#: maps with a side longer than this [m] get the zoomed panel around the estimate
INSET_ABOVE_M = 12.0
#: the zoomed panel's side [m]
INSET_SIDE_M = 6.0


def panel_walls(view: MapView, map: Map) -> WallLayer:
    """The walls of ``map`` in a panel's ``view``, drawn once for every frame of a run: a
    building has tens of thousands of walls, and a frame has two panels. The last few
    (map, view) pairs are kept."""
    key = (id(map), view)
    kept = _WALL_LAYERS.get(key)
    if kept is None or kept[0] is not map:  # the map is held, so its id is not reused while kept
        while len(_WALL_LAYERS) >= _KEEP_WALL_LAYERS:
            _WALL_LAYERS.pop(next(iter(_WALL_LAYERS)))
        kept = _WALL_LAYERS[key] = (map, WallLayer.draw(view, map))
    return kept[1]


_WALL_LAYERS: dict[tuple[int, MapView], tuple[Map, WallLayer]] = {}
_KEEP_WALL_LAYERS = 4


def panel_view(map: Map, width_px: int, margin_px: int = 10) -> MapView:
    """The view of a panel: ``width_px`` wide, the map's aspect, at most MAX_ASPECT times as tall."""
    inner = width_px - 2 * margin_px
    px_per_m = min(inner / map.width, (MAX_ASPECT * width_px - 2 * margin_px) / map.height)
    return MapView(map.bounds, px_per_m, margin_px)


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
                 delta: Pose | None = None, true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                 width_px: int = 400) -> np.ndarray:
    """The belief: per (x, y) the probability at its best heading; belief (nx, ny, ntheta).

    previous_best and delta (the update's odometry, in the robot frame) draw the odometry line;
    true_pose, when known, is drawn in cyan; estimate, when given, as a magenta dot in its
    2-sigma ellipse. Returns (H, W, 3) uint8 BGR, panel_view's size.
    """
    b = _check(grid, belief, "belief")
    img, view = _cells(grid, b.max(axis=2), width_px)
    draw_marks(img, view, grid.geometry.radius, _best_pose(grid, b), previous_best=previous_best, delta=delta,
               true_pose=true_pose, estimate=estimate)
    return img


def zoom_view(map: Map, centre: Pose, side_m: float = INSET_SIDE_M, width_px: int = 400,
              margin_px: int = 10) -> MapView:
    """The view of a zoomed panel: a square of ``side_m`` around ``centre``, kept inside the map,
    ``width_px`` wide."""
    xmin, ymin, xmax, ymax = map.bounds
    half = side_m / 2
    x0 = min(max(centre.x - half, xmin), max(xmin, xmax - side_m))
    y0 = min(max(centre.y - half, ymin), max(ymin, ymax - side_m))
    return MapView((x0, y0, x0 + side_m, y0 + side_m), (width_px - 2 * margin_px) / side_m, margin_px)


def pixel_centres(view: MapView) -> tuple[np.ndarray, np.ndarray]:
    """The world coordinates [m] of a view's pixel columns (x) and rows (y) inside its margin."""
    xmin, _, xmax, ymax = view.bounds
    n = int(round((xmax - xmin) * view.px_per_m))
    steps = (np.arange(n) + 0.5) / view.px_per_m
    return xmin + steps, ymax - steps


def frame_window(img: np.ndarray, view: MapView) -> None:
    """In place: clear the margin of a zoomed panel (walls and marks run on past the window)
    and frame the window."""
    m = view.margin_px
    n = img.shape[1] - 2 * m
    inner = img[m:m + n, m:m + n].copy()
    img[:] = WHITE
    img[m:m + n, m:m + n] = inner
    cv2.rectangle(img, (m - 1, m - 1), (m + n, m + n), BLACK, 1)


def zoom_panel(grid: PoseGrid, belief: np.ndarray, centre: Pose, *, true_pose: Pose | None = None,
               estimate: PoseEstimate | None = None, side_m: float = INSET_SIDE_M, width_px: int = 400) -> np.ndarray:
    """The belief panel of a square of ``side_m`` around ``centre`` (kept inside the map), with
    the same colors (relative to the whole belief's maximum) and marks. Returns (W, W, 3) uint8."""
    b = _check(grid, belief, "belief")
    view = zoom_view(grid.map, centre, side_m, width_px)
    img = view.blank()
    colors = level_colors(b.max(axis=2), grid.free)
    # each pixel takes the color of the cell under its centre
    xs, ys = pixel_centres(view)
    ix = np.floor((xs - grid.map.bounds[0]) / grid.dx).astype(int)
    iy = np.floor((ys - grid.map.bounds[1]) / grid.dy).astype(int)
    inside = ((ix >= 0) & (ix < grid.nx))[None, :] & ((iy >= 0) & (iy < grid.ny))[:, None]
    block = colors[np.clip(ix, 0, grid.nx - 1)[None, :], np.clip(iy, 0, grid.ny - 1)[:, None]]
    m, n = view.margin_px, len(xs)
    img[m:m + n, m:m + n] = np.where(inside[:, :, None], block, WHITE)
    draw_walls(img, view, grid.map, color=WALL)
    draw_marks(img, view, grid.geometry.radius, _best_pose(grid, b), true_pose=true_pose, estimate=estimate)
    frame_window(img, view)
    return img


def wants_zoom(map: Map) -> bool:
    """Whether a frame of ``map`` gets the zoomed panel: a side over INSET_ABOVE_M."""
    return max(map.width, map.height) > INSET_ABOVE_M


ZOOM_TITLE = f"the {INSET_SIDE_M:g} m around the estimate"


def draw_marks(img: np.ndarray, view: MapView, radius_m: float, best: Pose, *, previous_best: Pose | None = None,
               delta: Pose | None = None, true_pose: Pose | None = None,
               estimate: PoseEstimate | None = None) -> None:
    """A belief panel's marks, in place: the odometry line from ``previous_best`` along ``delta``,
    the true pose (cyan), the best pose (orange), the estimate in its ellipse (magenta)."""
    if previous_best is not None and delta is not None:
        ends = np.array([[previous_best.x, previous_best.y], list(previous_best @ delta)[:2]])
        a, e = (tuple(int(v) for v in p) for p in view.to_px(ends))
        cv2.circle(img, a, 3, BLACK, -1, cv2.LINE_AA)
        cv2.line(img, a, e, BLACK, 2, cv2.LINE_AA)
    if true_pose is not None:
        draw_robot(img, view, true_pose, radius_m, color=TRUE_POSE)
    draw_robot(img, view, best, radius_m, color=ORANGE)
    if estimate is not None:
        draw_estimate(img, view, estimate)


def ellipse_axes(cov_xy: np.ndarray, n_sigma: float = 2.0) -> tuple[float, float, float]:
    """The n-sigma ellipse of a 2 x 2 covariance [m^2]: (major, minor) half-axes [m] and the
    major axis' direction [rad, counter-clockwise from +x]."""
    values, vectors = np.linalg.eigh(np.asarray(cov_xy, dtype=np.float64))
    major, minor = (n_sigma * math.sqrt(max(v, 0.0)) for v in values[::-1])
    return major, minor, math.atan2(vectors[1, 1], vectors[0, 1])


def draw_estimate(img: np.ndarray, view: MapView, estimate: PoseEstimate, color=ESTIMATE) -> None:
    """The estimate as a dot inside its 2-sigma x-y ellipse, in place."""
    if not np.isfinite(estimate.cov[:2, :2]).all():
        return
    major, minor, angle = ellipse_axes(estimate.cov[:2, :2])
    c = view.to_px(np.array([[estimate.pose.x, estimate.pose.y]]))[0]
    centre = (int(c[0]), int(c[1]))
    axes = (max(1, int(round(major * view.px_per_m))), max(1, int(round(minor * view.px_per_m))))
    # image rows run down: a counter-clockwise world angle is a clockwise one in the image
    cv2.ellipse(img, centre, axes, -math.degrees(angle), 0, 360, color, 2, cv2.LINE_AA)
    cv2.circle(img, centre, 3, color, -1, cv2.LINE_AA)


def likelihood_panel(grid: PoseGrid, likelihood: np.ndarray, *, width_px: int = 400) -> np.ndarray:
    """Pr(o|s): per (x, y) the likelihood at its best heading; likelihood (nx, ny, ntheta).

    The orange robot stands at the most likely pose. Returns (H, W, 3) uint8 BGR.
    """
    lik = _check(grid, likelihood, "likelihood")
    best_xy = lik.max(axis=2) * grid.free  # unoccupiable cells left out, without a copy of lik
    img, view = _cells(grid, best_xy, width_px)
    ix, iy = np.unravel_index(int(np.argmax(best_xy)), best_xy.shape)
    best = grid.indices_to_pose(int(ix), int(iy), int(np.argmax(lik[ix, iy])))
    draw_robot(img, view, best, grid.geometry.radius, color=ORANGE)
    return img


def render_frame(grid: PoseGrid, belief: np.ndarray, likelihood: np.ndarray, *, update: int | None = None,
                 step: int | None = None, previous_best: Pose | None = None, delta: Pose | None = None,
                 true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                 width_px: int = 400) -> np.ndarray:
    """The belief and Pr(o|s) panels side by side under their titles, above a legend; on a map
    with a side over INSET_ABOVE_M, a third panel zooms in on the estimate (the best pose
    without one).

    Returns (H, W, 3) uint8 BGR whose size depends only on the map and width_px.
    """
    panels = [belief_panel(grid, belief, previous_best=previous_best, delta=delta, true_pose=true_pose,
                           estimate=estimate, width_px=width_px),
              likelihood_panel(grid, likelihood, width_px=width_px)]
    numbers = "   ".join(f"{name} {value}" for name, value in (("update", update), ("step", step))
                         if value is not None)
    titles = [f"belief   {numbers}".rstrip(), GRID_SIZING[1]]
    sizing = list(GRID_SIZING)
    if wants_zoom(grid.map):
        centre = estimate.pose if estimate is not None else _best_pose(grid, _check(grid, belief, "belief"))
        panels.append(zoom_panel(grid, belief, centre, true_pose=true_pose, estimate=estimate,
                                 width_px=width_px))
        titles.append(ZOOM_TITLE)
        sizing.append(ZOOM_TITLE)
    return compose_frame(panels, titles, sizing=sizing)


#: the longest titles of a grid frame's belief and Pr(o|s) panels: the title block is as tall
#: as they need, whatever the numbers, so every frame of a run has one size
GRID_SIZING = ("belief   update 000000   step 0000000", "Pr(o|s): how well each pose explains the reading")


@dataclass(frozen=True)
class PanelTransform:
    """Where world points fall in a frame's first (belief) panel: pixel column
    ``col0_px + px_per_m * x`` and row ``row0_px - px_per_m * y`` (x, y in metres, the
    frame's top-left pixel's top-left corner at (0, 0), rows running down)."""

    col0_px: float
    row0_px: float
    px_per_m: float

    def to_px(self, points: np.ndarray) -> np.ndarray:
        """points (N, 2) metres -> (N, 2) float64 (column, row) pixels, unrounded."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.stack([self.col0_px + self.px_per_m * p[:, 0], self.row0_px - self.px_per_m * p[:, 1]], axis=1)

    def to_world(self, pixels: np.ndarray) -> np.ndarray:
        """pixels (N, 2) (column, row) -> (N, 2) float64 metres; the inverse of to_px."""
        q = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        return np.stack([(q[:, 0] - self.col0_px) / self.px_per_m, (self.row0_px - q[:, 1]) / self.px_per_m], axis=1)

    def to_dict(self) -> dict:
        return {"col0_px": self.col0_px, "row0_px": self.row0_px, "px_per_m": self.px_per_m}


def panel_transform(map: Map, sizing: list[str] | tuple[str, ...], width_px: int = 400) -> PanelTransform:
    """The world-to-pixel transform of the first panel of a frame that ``compose_frame`` lays
    out from panels of ``panel_view(map, width_px)`` and titles ``sizing`` (as long as they can be)."""
    view = panel_view(map, width_px)
    widths = [width_px] * (len(sizing) + (1 if wants_zoom(map) else 0))
    top = _title_px(list(sizing) + ([ZOOM_TITLE] if wants_zoom(map) else []), widths)
    xmin, _, _, ymax = view.bounds
    # MapView.to_px puts x at margin + (x - xmin) * k, rounded: the pixel whose centre is there
    col0 = view.margin_px - xmin * view.px_per_m + 0.5
    row0 = top + view.margin_px + ymax * view.px_per_m + 0.5
    return PanelTransform(col0, row0, view.px_per_m)


def belief_panel_transform(map: Map, width_px: int = 400) -> PanelTransform:
    """The world-to-pixel transform of a ``render_frame`` frame's belief panel."""
    return panel_transform(map, GRID_SIZING, width_px)


#: the marks the legend's second row explains: (color, label, kind of swatch)
GRID_MARKS = ((ORANGE, "best pose", "robot"), (ESTIMATE, "estimate, 2 sigma", "ellipse"),
              (TRUE_POSE, "true pose", "robot"), (BLACK, "odometry since the last update", "line"))


def compose_frame(panels: list[np.ndarray], titles: list[str], *, sizing: list[str] | None = None,
                  unoccupiable=BLACK, marks=GRID_MARKS) -> np.ndarray:
    """Panels side by side under their titles (wrapped to each panel's width), above a legend of
    the level colors, the ``unoccupiable`` color and ``marks``. ``sizing``: the longest titles
    each panel can have, so that the title block (and the frame) keeps its height over a run.
    Returns (H, W, 3) uint8 BGR."""
    sizing = sizing or titles
    widths = [p.shape[1] for p in panels]
    title_px = _title_px(sizing, widths)
    h = max(p.shape[0] for p in panels)
    frame = np.full((title_px + h + _LEGEND_PX, sum(widths) + _GAP_PX * (len(panels) - 1), 3), 255, dtype=np.uint8)
    x = 0
    for panel, title in zip(panels, titles):
        frame[title_px:title_px + panel.shape[0], x:x + panel.shape[1]] = panel
        for k, line in enumerate(_wrap(title, panel.shape[1] - 16)):
            _text(frame, line, (x + 8, _LINE_PX * (k + 1)), _TITLE_SCALE)
        x += panel.shape[1] + _GAP_PX
    _legend(frame, title_px + h + 8, unoccupiable, marks)
    return frame


def _title_px(sizing: list[str], widths: list[int]) -> int:
    """The height of the title block above panels ``widths`` wide titled at most ``sizing``."""
    return 10 + _LINE_PX * max(len(_wrap(t, w - 16)) for t, w in zip(sizing, widths))


def _wrap(text: str, width_px: int, scale: float = _TITLE_SCALE) -> list[str]:
    """``text`` in lines of words no wider than ``width_px`` (a word wider than that alone on its line)."""
    lines: list[str] = []
    for word in text.split(" "):
        trial = f"{lines[-1]} {word}" if lines else word
        if lines and cv2.getTextSize(trial, _FONT, scale, 1)[0][0] <= width_px:
            lines[-1] = trial
        else:
            lines.append(word)
    return lines


def _check(grid: PoseGrid, values: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != grid.shape:
        raise LocalizationError(f"{what} of shape {v.shape}; the grid {grid!r} needs {grid.shape}")
    return v


def _best_pose(grid: PoseGrid, values: np.ndarray) -> Pose:
    return grid.indices_to_pose(*np.unravel_index(int(np.argmax(values)), values.shape))


def _cells(grid: PoseGrid, values: np.ndarray, width_px: int) -> tuple[np.ndarray, MapView]:
    """The map view with one colored square per cell and the walls on top."""
    view = panel_view(grid.map, width_px)
    img = view.blank()
    colors = level_colors(values, grid.free)
    xmin, ymin, xmax, ymax = grid.map.bounds
    (c0, r0), (c1, r1) = view.to_px(np.array([[xmin, ymax], [xmax, ymin]]))
    # rows of the image run north to south: transpose to (ny, nx) and flip
    squares = np.ascontiguousarray(colors.transpose(1, 0, 2)[::-1])
    img[r0:r1, c0:c1] = cv2.resize(squares, (c1 - c0, r1 - r0), interpolation=cv2.INTER_NEAREST)
    panel_walls(view, grid.map).on(img, WALL)
    return img, view


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.5) -> None:
    cv2.putText(img, text, org, _FONT, scale, BLACK, 1, cv2.LINE_AA)


def _legend(frame: np.ndarray, top: int, unoccupiable, marks) -> None:
    """Swatches with labels, in two rows along the bottom of the frame."""
    entries = [(RED, "max to 1/10"), (GREEN, "1/10 to 1/100"), (BLUE, "1/100 to 1/1000"),
               (PURPLE, "below 1/1000"), (unoccupiable, "unoccupiable")]
    x = 8
    for color, label in entries:
        cv2.rectangle(frame, (x, top), (x + 14, top + 14), color, -1)
        _text(frame, label, (x + 20, top + 12), 0.42)
        x += 28 + cv2.getTextSize(label, _FONT, 0.42, 1)[0][0]
    x, y = 8, top + 28
    for color, label, kind in marks:
        if kind == "ellipse":
            cv2.ellipse(frame, (x + 7, y + 7), (8, 5), 0, 0, 360, color, 2, cv2.LINE_AA)
            cv2.circle(frame, (x + 7, y + 7), 2, color, -1, cv2.LINE_AA)
        elif kind == "robot":
            cv2.circle(frame, (x + 7, y + 7), 6, color, 2, cv2.LINE_AA)
            cv2.line(frame, (x + 7, y + 7), (x + 14, y + 7), color, 2, cv2.LINE_AA)
        else:
            cv2.line(frame, (x, y + 7), (x + 14, y + 7), color, 2, cv2.LINE_AA)
        _text(frame, label, (x + 20, y + 12), 0.42)
        x += 28 + cv2.getTextSize(label, _FONT, 0.42, 1)[0][0]
