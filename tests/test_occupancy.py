import math

import cv2
import numpy as np
import pytest

from beliefbot.maps import MapError, load_map
from beliefbot.maps.occupancy import (LOG_ODDS_HIT, LOG_ODDS_MISS, PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN,
                                      build_occupancy, write_map_server)


def _reference(origins, angles, ranges, resolution, max_range, lo, shape):
    """The obvious loop: march each beam in half-cell steps, collect each scan's free and hit
    cells as sets (hit wins), add up the evidence."""
    log_odds = np.zeros(shape)
    step = resolution / 2
    for (ox, oy), scan_angles, scan_ranges in zip(origins, angles, ranges):
        free, hit = set(), set()
        for a, r in zip(scan_angles, scan_ranges):
            returned = math.isfinite(r) and r < max_range
            reach = r if returned else max_range
            k = 0
            while (k + 0.5) * step < reach:
                s = (k + 0.5) * step
                cell = (math.floor((ox + s * math.cos(a) - lo[0]) / resolution),
                        math.floor((oy + s * math.sin(a) - lo[1]) / resolution))
                if 0 <= cell[0] < shape[0] and 0 <= cell[1] < shape[1]:
                    free.add(cell)
                k += 1
            if returned:
                hit.add((math.floor((ox + r * math.cos(a) - lo[0]) / resolution),
                         math.floor((oy + r * math.sin(a) - lo[1]) / resolution)))
        for cell in free - hit:
            log_odds[cell] += LOG_ODDS_MISS
        for cell in hit:
            log_odds[cell] += LOG_ODDS_HIT
    return log_odds


def test_one_beam_clears_the_cells_before_its_return_and_marks_the_return():
    # a beam east from (0.05, 0.05) returning at 1.0 m, 0.1 m cells, 1 m margin: the grid starts
    # at (-1.0, -1.0), so the beam runs along row iy 10 from cell ix 10 (x 0.0-0.1)
    grid = build_occupancy([[0.05, 0.05]], [[0.0]], [[1.0]], resolution_m=0.1, max_range_m=5.0)
    assert grid.origin == pytest.approx((-1.0, -1.0))
    expected = np.zeros_like(grid.log_odds)
    expected[10:20, 10] = LOG_ODDS_MISS          # x 0.0 to 1.0: the cells the beam passed
    expected[20, 10] = LOG_ODDS_HIT              # x 1.0-1.1 holds the return at x 1.05
    np.testing.assert_allclose(grid.log_odds, expected)


def test_evidence_adds_once_per_scan():
    # three beams of one scan cross the origin's cell: it is cleared once for that scan, and a
    # second identical scan adds the same evidence again
    angles = [[0.0, 0.1, -0.1]]
    once = build_occupancy([[0.05, 0.05]], angles, [[1.0, 1.0, 1.0]], resolution_m=0.1, max_range_m=5.0)
    twice = build_occupancy([[0.05, 0.05]] * 2, angles * 2, [[1.0, 1.0, 1.0]] * 2, resolution_m=0.1,
                            max_range_m=5.0)
    ix, iy = once.cell_of(np.array([0.05, 0.05]))
    assert once.log_odds[ix, iy] == pytest.approx(LOG_ODDS_MISS)
    np.testing.assert_allclose(twice.log_odds, 2 * once.log_odds)


def test_no_return_clears_up_to_max_range_and_marks_nothing():
    grid = build_occupancy([[0.0, 0.0]], [[0.0]], [[np.inf]], resolution_m=0.1, max_range_m=0.5)
    assert (grid.log_odds <= 0).all()
    # the grid spans the origin with its margin only: the cleared cells are x 0.0-0.5
    assert np.count_nonzero(grid.log_odds) == 5
    assert grid.log_odds.shape == (20, 20)


def test_matches_the_loop_reference_on_random_scans(rng):
    n_scans, n_beams = 7, 40
    origins = rng.uniform(-2, 2, size=(n_scans, 2))
    angles = rng.uniform(-math.pi, math.pi, size=(n_scans, 1)) + np.linspace(-1.5, 1.5, n_beams)
    ranges = rng.uniform(0.2, 4.0, size=(n_scans, n_beams))
    ranges[rng.random(ranges.shape) < 0.1] = np.inf
    grid = build_occupancy(origins, angles, ranges, resolution_m=0.07, max_range_m=3.0)
    expected = _reference(origins, angles, ranges, 0.07, 3.0, grid.origin, grid.log_odds.shape)
    np.testing.assert_allclose(grid.log_odds, expected, atol=1e-12)
    assert (grid.log_odds > 0).any() and (grid.log_odds < 0).any()


def test_mismatched_shapes_are_refused():
    with pytest.raises(MapError, match="do not agree"):
        build_occupancy([[0.0, 0.0]], [[0.0, 0.1]], [[1.0]], resolution_m=0.1, max_range_m=1.0)


def test_written_map_reads_back_through_load_map(tmp_path):
    # a ring of returns at 1 m seen 20 times from the centre: a closed round room
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)[None, :].repeat(20, axis=0)
    ranges = np.full(angles.shape, 1.0)
    grid = build_occupancy(np.zeros((20, 2)), angles, ranges, resolution_m=0.05, max_range_m=5.0)
    yaml_path = tmp_path / "room.yaml"
    pgm_path = write_map_server(yaml_path, grid, name="room.yaml")
    assert pgm_path == tmp_path / "room.pgm"
    image = cv2.imread(str(pgm_path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(image, grid.image())
    # the image's top row is the largest y: the cell at the room's top edge (0, 1.0) is occupied
    ix, iy = grid.cell_of(np.array([0.01, 1.0]))
    assert image[image.shape[0] - 1 - iy, ix] == PGM_OCCUPIED
    assert set(np.unique(image)) <= {PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN}
    world = load_map(yaml_path)
    assert world.name == "room.yaml"
    inside = np.array([[0.0, 0.0], [0.5, 0.3], [-0.4, -0.6]])
    outside = np.array([[0.0, 1.5], [1.6, 0.0]])
    assert not world.inside_boxes(inside).any()
    assert world.inside_boxes(outside).all()       # never seen: unknown, solid to load_map
    assert world.content_hash == load_map(yaml_path).content_hash
    assert sorted(p.name for p in tmp_path.iterdir()) == ["room.pgm", "room.yaml"]  # no temporaries
