"""Rays against wall segments: the one ray-segment intersection of the project.

The simulator's sonar, the expected-range table's reference and the tests cast rays through
this function; the compiled kernels of ``localization.ranges`` keep their own copy of the same
arithmetic for speed and are tested against it.

A ray ``p + t d`` (t >= 0, d a unit vector) meets wall ``a + u e`` (e = b - a, u in [0, 1]) at
t = cross(a - p, e) / cross(d, e) and u = cross(a - p, d) / cross(d, e).
"""

from __future__ import annotations

import numpy as np

#: slack on the segment parameter u in [0, 1], so that a ray through a vertex that two walls
#: share hits one of them however the rounding falls
U_SLACK = 1e-9
#: a ray is parallel to a wall (and never meets it) when |cross(d, e)| <= this times |e|_1
PARALLEL = 1e-12
#: rays cast at once, at most, times the number of walls: bounds the (rays, walls) temporaries
_CHUNK_ENTRIES = 4_000_000


def cast_rays(origins: np.ndarray, directions: np.ndarray, walls: np.ndarray,
              max_length: np.ndarray | float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The nearest wall along each ray.

    origins (N, 2) [m]; directions (N, 2) or (1, 2), unit vectors; walls (W, 4) [x0, y0, x1, y1]
    [m]; max_length (N,) or a scalar [m], None for no limit. Returns (distance (N,) float64 [m],
    inf where no wall is met within the length; wall (N,) int64, the index of the wall met, -1
    where none). Of walls met at the same distance, the lowest index.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 2)
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    n = len(origins)
    limit = np.broadcast_to(np.inf if max_length is None else np.asarray(max_length, dtype=np.float64), (n,))
    distance = np.full(n, np.inf)
    wall = np.full(n, -1, dtype=np.int64)
    if n == 0 or len(walls) == 0:
        return distance, wall
    a, e = walls[:, 0:2], walls[:, 2:4] - walls[:, 0:2]
    tiny = PARALLEL * np.abs(e).sum(axis=1)
    step = max(1, _CHUNK_ENTRIES // len(walls))
    for i in range(0, n, step):
        p = origins[i:i + step]
        d = directions if len(directions) == 1 else directions[i:i + step]
        dx, dy = d[:, 0:1], d[:, 1:2]
        denom = dx * e[None, :, 1] - dy * e[None, :, 0]
        parallel = np.abs(denom) <= tiny[None, :]
        denom = np.where(parallel, 1.0, denom)
        ap = a[None, :, :] - p[:, None, :]
        t = (ap[..., 0] * e[None, :, 1] - ap[..., 1] * e[None, :, 0]) / denom
        u = (ap[..., 0] * dy - ap[..., 1] * dx) / denom
        hit = ~parallel & (t >= 0.0) & (u >= -U_SLACK) & (u <= 1.0 + U_SLACK) & (t <= limit[i:i + step, None])
        t = np.where(hit, t, np.inf)
        nearest = np.argmin(t, axis=1)
        best = t[np.arange(len(t)), nearest]
        distance[i:i + step] = best
        wall[i:i + step] = np.where(np.isfinite(best), nearest, -1)
    return distance, wall
