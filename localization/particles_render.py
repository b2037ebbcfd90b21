"""Pictures of the particle filter, in the grid's frame layout: pure functions returning BGR images.

Each panel shows the map from above with a dot per particle, colored by its value relative
to the panel's largest, in the grid pictures' decades (red from the max to 1/10 of it, green
to 1/100, blue to 1/1000, purple below); where dots overlap the larger value shows. Places
the robot cannot be are light grey, walls grey. The particles panel adds, as the grid's
belief panel does, the best pose as an orange robot, the estimate as a magenta dot in its
2-sigma ellipse, the odometry line from the previous best pose and the true pose in cyan; the
Pr(o|s) panel shows the particles as the last reading weighed them (before resampling; those
moved where the robot cannot be are left out) and an orange robot at the best of them.
``render_particle_frame`` lays them out with ``render.compose_frame`` in panels of
``render.panel_view``'s size, so either filter's frames of one map have the same size.
"""

from __future__ import annotations

import cv2
import numpy as np

from beliefbot.maps import Map, Pose
from beliefbot.maps.render import ORANGE, MapView, draw_robot, draw_walls

from .estimate import PoseEstimate
from .mcl import ParticleFilter
from .render import (BLACK, ESTIMATE, LEVEL_COLORS, LEVEL_EDGES, TRUE_POSE, WALL, ZOOM_TITLE, PanelTransform,
                     compose_frame, draw_marks, frame_window, panel_transform, panel_view, panel_walls,
                     pixel_centres, wants_zoom, zoom_view)

BLOCKED = (225, 225, 225)
#: dots are squares of this side [px]
DOT_PX = 3
#: the marks the particle frame's legend explains
PARTICLE_MARKS = ((ORANGE, "best particle", "robot"), (ESTIMATE, "estimate, 2 sigma", "ellipse"),
                  (TRUE_POSE, "true pose", "robot"), (BLACK, "odometry since the last update", "line"))


def _view(pf: ParticleFilter, width_px: int) -> tuple[np.ndarray, MapView]:
    """The blank panel: white where the robot can be, light grey elsewhere, walls on top."""
    view = panel_view(pf.map, width_px)
    img = view.blank()
    fs = pf.free_space
    xmin, ymin, xmax, ymax = pf.map.bounds
    (c0, r0), (c1, r1) = view.to_px(np.array([[xmin, ymax], [xmax, ymin]]))
    blocked = np.ascontiguousarray((~fs.free).T[::-1]).astype(np.uint8)
    mask = cv2.resize(blocked, (c1 - c0, r1 - r0), interpolation=cv2.INTER_NEAREST).astype(bool)
    img[r0:r1, c0:c1][mask] = BLOCKED
    panel_walls(view, pf.map).on(img, WALL)
    return img, view


def zoom_panel(pf: ParticleFilter, *, true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
               width_px: int = 400) -> np.ndarray:
    """The particles panel of the square around the estimate (render.zoom_view; default
    ``pf.estimate()``), the dots colored relative to the heaviest particle anywhere. Returns
    (W, W, 3) uint8 BGR."""
    estimate = pf.estimate() if estimate is None else estimate
    view = zoom_view(pf.map, estimate.pose, width_px=width_px)
    img = view.blank()
    xs, ys = pixel_centres(view)
    gx, gy = np.meshgrid(xs, ys)
    m, n = view.margin_px, len(xs)
    img[m:m + n, m:m + n][~pf.free_space.contains(gx, gy)] = BLOCKED
    draw_walls(img, view, pf.map, color=WALL)
    order = np.argsort(pf.weights, kind="stable")
    draw_dots(img, view, pf.x[order], pf.y[order], pf.weights[order], top=float(pf.weights.max()))
    draw_marks(img, view, pf.geometry.radius, pf.best_pose(), true_pose=true_pose, estimate=estimate)
    frame_window(img, view)
    return img


def draw_dots(img: np.ndarray, view: MapView, x: np.ndarray, y: np.ndarray, values: np.ndarray, *,
              top: float | None = None) -> None:
    """A dot per point (x, y) [m] (n,), colored by values (n,) >= 0 in decades below ``top``
    (default: the largest value of a dot inside the image)."""
    h, w = img.shape[:2]
    px = view.to_px(np.stack([x, y], axis=1))
    inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    v = np.asarray(values, dtype=np.float64)[inside]
    if top is None:
        top = float(v.max()) if len(v) else 0.0
    ratio = v / top if top > 0 else np.zeros_like(v)
    # the largest value per pixel, then each dot grown to DOT_PX by a max filter
    level_img = np.full((h, w), -1.0, dtype=np.float32)
    np.maximum.at(level_img, (px[inside, 1], px[inside, 0]), ratio.astype(np.float32))
    level_img = cv2.dilate(level_img, np.ones((DOT_PX, DOT_PX), np.uint8))
    drawn = level_img >= 0
    level = np.full((h, w), len(LEVEL_COLORS) - 1)
    for i, edge in reversed(list(enumerate(LEVEL_EDGES))):
        level[level_img >= edge] = i
    img[drawn] = np.array(LEVEL_COLORS, dtype=np.uint8)[level[drawn]]


def particles_panel(pf: ParticleFilter, *, previous_best: Pose | None = None, delta: Pose | None = None,
                    true_pose: Pose | None = None, estimate: PoseEstimate | None = None,
                    width_px: int = 400) -> np.ndarray:
    """The particles by weight, the estimate (default ``pf.estimate()``) and its ellipse.
    Returns (H, W, 3) uint8 BGR."""
    img, view = _view(pf, width_px)
    order = np.argsort(pf.weights, kind="stable")
    draw_dots(img, view, pf.x[order], pf.y[order], pf.weights[order])
    draw_marks(img, view, pf.geometry.radius, pf.best_pose(), previous_best=previous_best, delta=delta,
               true_pose=true_pose, estimate=pf.estimate() if estimate is None else estimate)
    return img


def likelihood_panel(pf: ParticleFilter, *, width_px: int = 400) -> np.ndarray:
    """Pr(o|s) of each particle the last reading weighed; the best of them as an orange robot."""
    img, view = _view(pf, width_px)
    weighed = pf.weighed
    if weighed is not None:
        # as the grid's panel leaves out unoccupiable cells: particles moved into walls are out
        free = pf.free_space.contains(weighed.x, weighed.y)
        if free.any():
            x, y, theta, lik = (a[free] for a in (weighed.x, weighed.y, weighed.theta, weighed.likelihood))
            draw_dots(img, view, x, y, lik)
            best = int(np.argmax(lik))
            draw_robot(img, view, Pose(x[best], y[best], theta[best]), pf.geometry.radius, color=ORANGE)
    return img


#: the longest titles of a particle frame's panels (render.compose_frame's sizing)
PARTICLE_SIZING = ("particles   update 000000   step 0000000", "Pr(o|s) of the 000000 particles weighed")


def particles_panel_transform(map: Map, width_px: int = 400) -> PanelTransform:
    """The world-to-pixel transform of a ``render_particle_frame`` frame's particles panel."""
    return panel_transform(map, PARTICLE_SIZING, width_px)


def render_particle_frame(pf: ParticleFilter, *, update: int | None = None, step: int | None = None,
                          previous_best: Pose | None = None, delta: Pose | None = None,
                          true_pose: Pose | None = None, width_px: int = 400) -> np.ndarray:
    """The particles and Pr(o|s) panels side by side under their titles, above a legend; on a
    building-sized map (render.wants_zoom) a third panel zooms in on the estimate.

    Returns (H, W, 3) uint8 BGR whose size depends only on the map and width_px.
    """
    estimate = pf.estimate()
    panels = [particles_panel(pf, previous_best=previous_best, delta=delta, true_pose=true_pose, estimate=estimate,
                              width_px=width_px),
              likelihood_panel(pf, width_px=width_px)]
    numbers = "   ".join(f"{name} {value}" for name, value in (("update", update), ("step", step))
                         if value is not None)
    titles = [f"particles   {numbers}".rstrip(), f"Pr(o|s) of the {pf.n} particles weighed"]
    sizing = list(PARTICLE_SIZING)
    if wants_zoom(pf.map):
        panels.append(zoom_panel(pf, true_pose=true_pose, estimate=estimate, width_px=width_px))
        titles.append(ZOOM_TITLE)
        sizing.append(ZOOM_TITLE)
    return compose_frame(panels, titles, sizing=sizing, unoccupiable=BLOCKED, marks=PARTICLE_MARKS)
