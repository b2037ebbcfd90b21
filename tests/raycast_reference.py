"""A slow, obvious ray caster over wall segments: the reference the simulator's rays must meet."""

import numpy as np


def cast(walls: np.ndarray, origins: np.ndarray, headings: np.ndarray,
         max_range: float) -> np.ndarray:
    """Distance along each ray to the nearest wall segment, or inf beyond max_range.

    walls (W, 4); origins (N, 2) metres; headings (N,) radians. Loops over walls, solving the
    2x2 system origin + t * dir = a + u * (b - a) for each.
    """
    out = np.full(len(origins), np.inf)
    for i, ((ox, oy), th) in enumerate(zip(origins, headings, strict=True)):
        dx, dy = np.cos(th), np.sin(th)
        for ax, ay, bx, by in walls:
            ex, ey = bx - ax, by - ay
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            t = ((ax - ox) * ey - (ay - oy) * ex) / den
            u = ((ax - ox) * dy - (ay - oy) * dx) / den
            if t >= 0 and -1e-12 <= u <= 1 + 1e-12 and t <= max_range:
                out[i] = min(out[i], t)
    return out
