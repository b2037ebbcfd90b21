import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from beliefbot.maps.raster import boundary_edges, merge_cells_into_boxes


@settings(max_examples=50, deadline=None)
@given(arrays(bool, st.tuples(st.integers(1, 9), st.integers(1, 9))))
def test_boxes_tile_the_occupied_cells_exactly(occ):
    cover = np.zeros(occ.shape, int)
    for i0, j0, i1, j1 in merge_cells_into_boxes(occ):
        assert i0 < i1 and j0 < j1
        cover[i0:i1, j0:j1] += 1
    np.testing.assert_array_equal(cover, occ.astype(int))  # no gaps, no overlaps


def test_rooms_merge_into_few_boxes():
    occ = np.zeros((50, 40), bool)
    occ[:, 0] = occ[:, -1] = occ[0, :] = occ[-1, :] = True
    occ[20:30, 10:30] = True
    assert len(merge_cells_into_boxes(occ)) == 5


@settings(max_examples=50, deadline=None)
@given(arrays(bool, st.tuples(st.integers(1, 8), st.integers(1, 8))))
def test_boundary_edges_are_exactly_the_borders_between_occupied_and_free(occ):
    nx, ny = occ.shape
    horizontal = np.zeros((nx, ny + 1), bool)  # unit edge below cell (i, j): y = j
    vertical = np.zeros((nx + 1, ny), bool)
    for x0, y0, x1, y1 in boundary_edges(occ):
        if y0 == y1:
            assert not horizontal[x0:x1, y0].any()
            horizontal[x0:x1, y0] = True
        else:
            assert x0 == x1
            assert not vertical[x0, y0:y1].any()
            vertical[x0, y0:y1] = True
    expected_h = np.zeros_like(horizontal)
    expected_h[:, 1:ny] = occ[:, :-1] != occ[:, 1:]
    expected_v = np.zeros_like(vertical)
    expected_v[1:nx, :] = occ[:-1, :] != occ[1:, :]
    np.testing.assert_array_equal(horizontal, expected_h)
    np.testing.assert_array_equal(vertical, expected_v)
