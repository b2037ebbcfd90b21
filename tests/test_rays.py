import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from beliefbot.maps.rays import cast_rays


def _loop(origins, directions, walls, max_length=math.inf):
    """The same question by one explicit 2x2 solve per ray and wall, in plain Python."""
    out = []
    for (ox, oy), (dx, dy) in zip(origins, directions, strict=True):
        best = (math.inf, -1)
        for k, (ax, ay, bx, by) in enumerate(walls):
            ex, ey = bx - ax, by - ay
            den = dx * ey - dy * ex
            if abs(den) <= 1e-12 * (abs(ex) + abs(ey)):
                continue
            t = ((ax - ox) * ey - (ay - oy) * ex) / den
            u = ((ax - ox) * dy - (ay - oy) * dx) / den
            if 0 <= t <= max_length and -1e-9 <= u <= 1 + 1e-9 and t < best[0]:
                best = (t, k)
        out.append(best)
    return np.array([d for d, _ in out]), np.array([k for _, k in out])


def test_hand_placed_rays():
    walls = np.array([[2.0, -1.0, 2.0, 1.0],     # a wall across the x axis at x = 2
                      [3.0, -1.0, 3.0, 1.0],     # one behind it
                      [0.0, 1.0, 1.0, 2.0]])     # a diagonal, up and to the left
    origins = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [2.5, 0.0], [0.0, 0.0]])
    s = math.sqrt(0.5)
    directions = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [s, s]])
    distance, wall = cast_rays(origins, directions, walls)
    # along +x the nearer wall at 2 m; backwards nothing; straight up the diagonal at (0, 1);
    # from between the walls the rear one at 0.5 m; along 45 degrees: x = y meets y = x + 1 never
    # (parallel), and x = 2 at (2, 2), outside that wall's span
    assert_allclose(distance, [2.0, math.inf, 1.0, 0.5, math.inf])
    assert_array_equal(wall, [0, -1, 2, 1, -1])


def test_length_limit_and_wall_ends():
    walls = np.array([[1.0, 0.0, 1.0, 1.0]])  # its lower end on the ray
    distance, wall = cast_rays([[0.0, 0.0], [0.0, 0.0]], [[1.0, 0.0]], walls, np.array([2.0, 0.5]))
    assert_allclose(distance, [1.0, math.inf])
    assert_array_equal(wall, [0, -1])
    # a ray grazing the end by 1e-10 m still hits (the slack), one 1e-6 m past it does not
    near, _ = cast_rays([[0.0, -1e-10], [0.0, -1e-6]], [[1.0, 0.0]], walls)
    assert near[0] == pytest.approx(1.0) and near[1] == math.inf


def test_equals_an_explicit_loop(rng):
    walls = rng.uniform(-3, 3, size=(40, 4))
    origins = rng.uniform(-3, 3, size=(300, 2))
    headings = rng.uniform(-math.pi, math.pi, size=300)
    directions = np.stack([np.cos(headings), np.sin(headings)], axis=1)
    distance, wall = cast_rays(origins, directions, walls, 2.5)
    want_distance, want_wall = _loop(origins, directions, walls, 2.5)
    assert_allclose(distance, want_distance, rtol=1e-12, atol=1e-12)
    assert_array_equal(wall, want_wall)
    assert np.isfinite(distance).sum() > 50  # the case is not all misses


def test_chunks_do_not_change_the_answer(rng, monkeypatch):
    from beliefbot.maps import rays
    walls = rng.uniform(-3, 3, size=(30, 4))
    origins = rng.uniform(-3, 3, size=(100, 2))
    directions = np.array([[0.6, 0.8]])
    whole = cast_rays(origins, directions, walls)
    monkeypatch.setattr(rays, "_CHUNK_ENTRIES", 7 * len(walls))
    assert_array_equal(cast_rays(origins, directions, walls)[1], whole[1])
    assert_allclose(cast_rays(origins, directions, walls)[0], whole[0], rtol=0, atol=0)


def test_degenerate_inputs():
    d, k = cast_rays(np.empty((0, 2)), [[1.0, 0.0]], [[0, 0, 1, 1]])
    assert d.shape == (0,) and k.shape == (0,)
    d, k = cast_rays([[0.0, 0.0]], [[1.0, 0.0]], np.empty((0, 4)))
    assert d[0] == math.inf and k[0] == -1
    d, k = cast_rays([[0.0, 0.0]], [[1.0, 0.0]], [[1.0, 0.0, 1.0, 0.0]])  # a wall of no length
    assert d[0] == math.inf and k[0] == -1
