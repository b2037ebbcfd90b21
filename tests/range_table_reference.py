"""A brute-force expected-range table for filter tests: every ray against every wall, in numpy."""

import numpy as np


def brute_force_table(world, grid, geometry) -> np.ndarray:
    """float32 (nx, ny, ntheta, n_sonars) metres: each sonar's centre ray to the nearest wall,
    or max_range; fine for the small grids of the tests (memory grows as cells x sonars x walls)."""
    x, y, th = np.meshgrid(grid.xs, grid.ys, grid.thetas, indexing="ij")
    mounts = geometry.sonar_array()  # (S, 3)
    c, s = np.cos(th)[..., None], np.sin(th)[..., None]
    ox = x[..., None] + c * mounts[:, 0] - s * mounts[:, 1]
    oy = y[..., None] + s * mounts[:, 0] + c * mounts[:, 1]
    heading = th[..., None] + mounts[:, 2]
    dx, dy = np.cos(heading)[..., None], np.sin(heading)[..., None]
    ax, ay, bx, by = (world.walls[:, i] for i in range(4))
    ex, ey = bx - ax, by - ay
    rx, ry = ax - ox[..., None], ay - oy[..., None]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (rx * ey - ry * ex) / den
        u = (rx * dy - ry * dx) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0) & (u >= -1e-12) & (u <= 1 + 1e-12)
    dist = np.where(hit, t, np.inf).min(axis=-1)
    return np.minimum(dist, geometry.max_range).astype(np.float32)
