"""``beliefbot precompute --world W --grid G``: build the filter's range bins of a world and grid, cached."""

from __future__ import annotations

import argparse
import time

from beliefbot.localization import PoseGrid
from beliefbot.localization.range_cache import bins_cache_path
from beliefbot.localization.ranges import expected_range_bins
from beliefbot.maps import PIONEER_3DX, load_map
from beliefbot.maps.files import OutputError

from .args import parse_grid


def add_parser(sub) -> None:
    parser = sub.add_parser("precompute", help="build the expected-range table of a world and "
                            "grid into the cache, as the filter keeps it (range bins)")
    parser.add_argument("--world", required=True, metavar="NAME|PATH",
                        help="a built-in world or a .toml/.yaml/.map file")
    parser.add_argument("--grid", required=True, type=parse_grid, metavar="G",
                        help="K for a K x K x K grid, or NXxNYxNT (e.g. 100x100x72)")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    world = load_map(args.world)
    grid = PoseGrid(world, *args.grid)
    what = f"{world.name} {grid.nx}x{grid.ny}x{grid.ntheta}"
    path = bins_cache_path(world, grid, PIONEER_3DX)
    if path.is_file():
        print(f"{what}: already cached in {path}")
        return 0
    try:  # before building anything
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write the cache {path.parent} ({exc.strerror}); set BELIEFBOT_CACHE "
                          "to a writable folder") from None
    start = time.perf_counter()
    # built a few heading bins at a time: a building's float32 table never sits whole in memory
    expected_range_bins(world, grid, PIONEER_3DX, cache=True)
    seconds = time.perf_counter() - start
    if not path.is_file():
        raise OutputError(f"cannot write the cache {path}; set BELIEFBOT_CACHE to a writable folder")
    rays = grid.size * PIONEER_3DX.n_sonars
    print(f"{what}: {rays:,} rays in {seconds:.2f} s ({len(world.walls)} walls), "
          f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0
