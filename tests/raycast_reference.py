"""The tests' ray caster: the project's one ray-segment intersection (``maps.rays.cast_rays``),
itself checked against hand geometry and an explicit loop in ``tests/test_rays.py``."""

import numpy as np

from beliefbot.maps.rays import cast_rays


def cast(walls: np.ndarray, origins: np.ndarray, headings: np.ndarray,
         max_range: float) -> np.ndarray:
    """Distance along each ray to the nearest wall segment, or inf beyond max_range.

    walls (W, 4); origins (N, 2) metres; headings (N,) radians.
    """
    headings = np.asarray(headings, dtype=np.float64)
    directions = np.stack([np.cos(headings), np.sin(headings)], axis=1)
    return cast_rays(origins, directions, walls, max_range)[0]
