"""Turning an occupancy raster into the few boxes and walls a Map is made of."""

from __future__ import annotations

import numpy as np


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in a 1-D bool array."""
    edges = np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def merge_cells_into_boxes(occupied: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of occupied (nx, ny) with axis-aligned rectangles.

    Runs along x in each row are merged with the identical run of the row below, so walls and
    rooms become a handful of boxes. Returns [(i0, j0, i1, j1)], exclusive ends, in cells.
    """
    boxes: list[tuple[int, int, int, int]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (i0, i1) -> first row
    ny = occupied.shape[1]
    for j in range(ny + 1):
        row = set()
        if j < ny:
            starts, ends = _runs(occupied[:, j])
            row = set(zip(starts.tolist(), ends.tolist()))
        for run in list(open_runs):
            if run not in row:
                boxes.append((run[0], open_runs.pop(run), run[1], j))
        for run in row:
            open_runs.setdefault(run, j)
    return boxes


def boundary_edges(occupied: np.ndarray) -> list[tuple[int, int, int, int]]:
    """The borders between occupied and free cells, merged into maximal straight runs.

    The raster's outer edge is not included (a Map adds its bounds itself). Returns
    [(x0, y0, x1, y1)] in cell-corner units.
    """
    nx, ny = occupied.shape
    edges: list[tuple[int, int, int, int]] = []
    occ = occupied.astype(bool)
    for j in range(1, ny):  # horizontal line y = j, between rows j-1 and j
        starts, ends = _runs(occ[:, j - 1] != occ[:, j])
        edges.extend((int(a), j, int(b), j) for a, b in zip(starts, ends))
    for i in range(1, nx):  # vertical line x = i
        starts, ends = _runs(occ[i - 1, :] != occ[i, :])
        edges.extend((i, int(a), i, int(b)) for a, b in zip(starts, ends))
    return edges
