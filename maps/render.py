"""Pictures of maps: pure functions that return BGR images; saving them is the caller's job."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import PIONEER_3DX, RobotGeometry
from .map import Map
from .pose import Pose

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
GREY = (200, 200, 200)
WALL = (40, 40, 40)
ORANGE = (0, 140, 255)


@dataclass(frozen=True)
class MapView:
    """How world metres map to image pixels: y up in the world, rows down in the image."""

    bounds: tuple[float, float, float, float]
    px_per_m: float
    margin_px: int = 10

    @classmethod
    def fit(cls, map: Map, width_px: int = 500, margin_px: int = 10) -> MapView:
        """A view of ``map`` whose longer side spans ``width_px`` pixels (plus margins)."""
        return cls(map.bounds, (width_px - 2 * margin_px) / max(map.width, map.height), margin_px)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        xmin, ymin, xmax, ymax = self.bounds
        return (int(round((xmax - xmin) * self.px_per_m)) + 2 * self.margin_px,
                int(round((ymax - ymin) * self.px_per_m)) + 2 * self.margin_px)

    def to_px(self, points: np.ndarray) -> np.ndarray:
        """points (N, 2) metres -> pixel (column, row), int32 (N, 2)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        col = self.margin_px + (p[:, 0] - self.bounds[0]) * self.px_per_m
        row = self.margin_px + (self.bounds[3] - p[:, 1]) * self.px_per_m
        return np.round(np.stack([col, row], axis=1)).astype(np.int32)

    def blank(self, color=WHITE) -> np.ndarray:
        w, h = self.size
        img = np.empty((h, w, 3), dtype=np.uint8)
        img[:] = color
        return img


def draw_walls(img: np.ndarray, view: MapView, map: Map, color=WALL, thickness: int = 2) -> None:
    """Draw the boxes (filled) and every wall of ``map`` onto ``img`` in place.

    The walls go to OpenCV in one call, those wholly outside the image left out (a building's
    tens of thousands of walls drawn far faster than one call a wall, to the same pixels)."""
    for x0, y0, x1, y1 in map.boxes:
        a, b = view.to_px(np.array([[x0, y1], [x1, y0]]))
        cv2.rectangle(img, tuple(int(v) for v in a), tuple(int(v) for v in b), color, thickness=-1)
    if len(map.walls) == 0:
        return
    ends = view.to_px(map.walls.reshape(-1, 2)).reshape(-1, 2, 2)
    lo, hi = ends.min(axis=1), ends.max(axis=1)
    h, w = img.shape[:2]
    seen = ((hi[:, 0] >= -thickness) & (lo[:, 0] < w + thickness)
            & (hi[:, 1] >= -thickness) & (lo[:, 1] < h + thickness))
    cv2.polylines(img, list(ends[seen]), False, color, thickness, cv2.LINE_AA)


@dataclass(frozen=True, eq=False)
class WallLayer:
    """The walls of a map in one view drawn once, to be laid on many images (the frames of a
    run): the pixels draw_walls touches, ``rows`` and ``cols``, and how much of each it covers,
    ``alpha`` (n, 1) in (0, 1] (the anti-aliased edges less than 1). Laying it blends the color
    in as OpenCV's anti-aliased drawing does, to within a few levels where edges overlap
    (OpenCV rounds after each line, the layer once)."""

    rows: np.ndarray
    cols: np.ndarray
    alpha: np.ndarray

    @classmethod
    def draw(cls, view: MapView, map: Map, thickness: int = 2) -> WallLayer:
        w, h = view.size
        cover = np.zeros((h, w, 3), dtype=np.uint8)
        draw_walls(cover, view, map, color=WHITE, thickness=thickness)
        rows, cols = np.nonzero(cover[:, :, 0])
        return cls(rows, cols, (cover[rows, cols, :1] / np.float32(255.0)).astype(np.float32))

    def on(self, img: np.ndarray, color=WALL) -> None:
        """Lay the walls on ``img`` (the view's size) in ``color``, in place."""
        px = img[self.rows, self.cols].astype(np.float32)
        px += (np.asarray(color, dtype=np.float32) - px) * self.alpha
        img[self.rows, self.cols] = np.rint(px).astype(np.uint8)


def draw_robot(img: np.ndarray, view: MapView, pose: Pose, radius_m: float, color=ORANGE,
               thickness: int = 2) -> None:
    """Draw a robot as a circle with a nose line pointing along its heading, in place."""
    centre = view.to_px(np.array([[pose.x, pose.y]]))[0]
    nose = view.to_px(np.array([[pose.x + radius_m * math.cos(pose.theta),
                                 pose.y + radius_m * math.sin(pose.theta)]]))[0]
    r = max(2, int(round(radius_m * view.px_per_m)))
    cv2.circle(img, (int(centre[0]), int(centre[1])), r, color, thickness, cv2.LINE_AA)
    cv2.line(img, (int(centre[0]), int(centre[1])), (int(nose[0]), int(nose[1])), color, thickness, cv2.LINE_AA)


def render_map(map: Map, *, width_px: int = 600, geometry: RobotGeometry = PIONEER_3DX) -> np.ndarray:
    """The map: walls, the obstacles grown by the robot's radius shaded, the start pose.

    Returns ndarray (H, W, 3) uint8 BGR.
    """
    view = MapView.fit(map, width_px)
    img = view.blank()
    resolution = 1.0 / view.px_per_m
    cspace = map.configuration_space(resolution, geometry.radius)
    shade = cspace.to_image()  # one cell per pixel
    x0, y0 = view.to_px(np.array([[map.bounds[0], map.bounds[3]]]))[0]
    h, w = shade.shape
    region = img[y0:y0 + h, x0:x0 + w]
    region[shade[:region.shape[0], :region.shape[1]] > 0] = GREY
    draw_walls(img, view, map)
    draw_robot(img, view, map.start, geometry.radius)
    return img
