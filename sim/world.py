"""The static PyBullet scene of a Map: its boxes, its thin walls, the solid outside, a floor.

Every face a ray can hit lies exactly where the Map puts it: boxes are boxes, the outside of
the bounds is four boxes whose inner faces are the bounds, and a thin wall that is not on a
box's boundary becomes a box THIN_WALL_M thick centred on it (a ray reads it THIN_WALL_M / 2
short). All static geometry is one compound body, so a map of thousands of boxes builds in
milliseconds and a ray batch stays fast.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from beliefbot.maps import Map

#: thickness of the box that stands for a zero-thickness wall [m]
THIN_WALL_M = 1e-4
#: thickness of the solid around the bounds [m]
OUTSIDE_M = 1.0
# Collision filter groups. Bullet gives every ray group 1 (RAYS); a body is seen by rays only
# if its mask has that bit. The robot's mask lacks it, so no ray ever hits the robot itself.
RAYS = 1
WORLD = 2
ROBOT = 4
FLOOR = 8
_TOL = 1e-9


def uncovered_walls(walls: np.ndarray, boxes: np.ndarray, tol: float = _TOL) -> np.ndarray:
    """The parts of walls that do not lie on or inside any box.

    walls shape (W, 4), boxes shape (B, 4), metres. Returns shape (K, 4): for each wall, the
    stretches outside every closed box (grown by ``tol``), in the wall's direction; stretches
    shorter than ``tol`` are dropped.
    """
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if len(walls) == 0 or len(boxes) == 0:
        return walls.copy()
    out = []
    chunk = max(1, 1_000_000 // len(boxes))
    for start in range(0, len(walls), chunk):
        part = walls[start:start + chunk]
        t0, t1 = _clip_to_boxes(part, boxes, tol)
        for wall, a, b in zip(part, t0, t1):
            keep = a < b
            out.extend(_gaps(wall, a[keep], b[keep], tol))
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def _clip_to_boxes(walls: np.ndarray, boxes: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Liang-Barsky: the parameter interval [t0, t1] of each wall inside each box, (W, B) each."""
    p0 = walls[:, None, 0:2]
    d = walls[:, None, 2:4] - p0
    lo = boxes[None, :, 0:2] - tol
    hi = boxes[None, :, 2:4] + tol
    t0 = np.zeros(d.shape[:2])
    t1 = np.ones(d.shape[:2])
    for axis in range(2):
        da, pa = d[..., axis], p0[..., axis]
        la, ha = lo[..., axis], hi[..., axis]
        parallel = np.abs(da) < 1e-15
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (la - pa) / da
            tb = (ha - pa) / da
        enter = np.where(parallel, np.where((pa >= la) & (pa <= ha), -np.inf, np.inf), np.minimum(ta, tb))
        leave = np.where(parallel, np.where((pa >= la) & (pa <= ha), np.inf, -np.inf), np.maximum(ta, tb))
        t0 = np.maximum(t0, enter)
        t1 = np.minimum(t1, leave)
    return t0, t1


def _gaps(wall: np.ndarray, starts: np.ndarray, ends: np.ndarray, tol: float) -> list[np.ndarray]:
    """The pieces of ``wall`` outside the union of parameter intervals [starts, ends]."""
    length = math.hypot(wall[2] - wall[0], wall[3] - wall[1])
    min_t = tol / max(length, tol)
    pieces, t = [], 0.0
    for a, b in sorted(zip(starts.tolist(), ends.tolist())):
        if a - t > min_t:
            pieces.append((t, a))
        t = max(t, b)
    if 1.0 - t > min_t:
        pieces.append((t, 1.0))
    p0, d = wall[0:2], wall[2:4] - wall[0:2]
    return [np.r_[p0 + a * d, p0 + b * d] for a, b in pieces]


def world_boxes(map: Map) -> tuple[np.ndarray, np.ndarray]:
    """What build_world builds, as arrays.

    Returns (boxes, thin): boxes shape (B, 4) [x0, y0, x1, y1], the map's boxes plus four
    around the bounds; thin shape (T, 4), the wall stretches that become thin boxes.
    """
    xmin, ymin, xmax, ymax = map.bounds
    m = OUTSIDE_M
    outside = np.array([
        [xmin - m, ymin - m, xmax + m, ymin],
        [xmin - m, ymax, xmax + m, ymax + m],
        [xmin - m, ymin, xmin, ymax],
        [xmax, ymin, xmax + m, ymax],
    ])
    boxes = np.concatenate([map.boxes, outside])
    lines = np.concatenate([map.walls, map.segments])
    if len(lines):
        # one copy of each wall, whichever way round it was given
        flip = (lines[:, 0] > lines[:, 2]) | ((lines[:, 0] == lines[:, 2]) & (lines[:, 1] > lines[:, 3]))
        lines = np.where(flip[:, None], lines[:, [2, 3, 0, 1]], lines)
        lines = np.unique(lines, axis=0)
    return boxes, uncovered_walls(lines, boxes)


def build_world(map: Map, client: int, *, wall_height_m: float = 0.5) -> list[int]:
    """Create the static bodies of ``map`` in physics client ``client``.

    Returns the body ids: [walls, floor]. The walls body (boxes, the solid outside the bounds,
    thin walls; all from z = 0 to ``wall_height_m``) is in collision group WORLD, the floor (a
    plane at z = 0) in FLOOR, which no body collides with. Both are seen by rays; a ray batch
    with ``collisionFilterMask=WORLD`` sees the walls only.
    """
    boxes, thin = world_boxes(map)
    half_z = wall_height_m / 2.0
    half_extents = [[(x1 - x0) / 2, (y1 - y0) / 2, half_z] for x0, y0, x1, y1 in boxes]
    positions = [[(x0 + x1) / 2, (y0 + y1) / 2, half_z] for x0, y0, x1, y1 in boxes]
    orientations = [[0.0, 0.0, 0.0, 1.0]] * len(boxes)
    for x0, y0, x1, y1 in thin:
        yaw = math.atan2(y1 - y0, x1 - x0)
        half_extents.append([math.hypot(x1 - x0, y1 - y0) / 2, THIN_WALL_M / 2, half_z])
        positions.append([(x0 + x1) / 2, (y0 + y1) / 2, half_z])
        orientations.append([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    shape = p.createCollisionShapeArray(
        [p.GEOM_BOX] * len(half_extents), halfExtents=half_extents, collisionFramePositions=positions,
        collisionFrameOrientations=orientations, physicsClientId=client)
    walls = p.createMultiBody(0.0, shape, -1, [0.0, 0.0, 0.0], physicsClientId=client)
    p.setCollisionFilterGroupMask(walls, -1, WORLD, RAYS | ROBOT, physicsClientId=client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    floor = p.createMultiBody(0.0, plane, -1, [0.0, 0.0, 0.0], physicsClientId=client)
    p.setCollisionFilterGroupMask(floor, -1, FLOOR, RAYS, physicsClientId=client)
    return [walls, floor]
