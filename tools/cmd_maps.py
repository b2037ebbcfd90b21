"""``beliefbot maps list`` and ``beliefbot maps show NAME|PATH --png FILE``."""

from __future__ import annotations

import argparse
from collections import Counter

from beliefbot.maps import builtin_worlds, load_map
from beliefbot.maps.render import render_map

from beliefbot.maps.files import write_png

from .args import checked


def add_parser(sub) -> None:
    parser = sub.add_parser("maps", help="list the built-in worlds, or draw a map")
    maps_sub = parser.add_subparsers(dest="maps_command", metavar="ACTION", required=True)
    listing = maps_sub.add_parser("list", help="the built-in worlds with their sizes")
    listing.set_defaults(func=_list)
    show = maps_sub.add_parser("show", help="describe a map and draw it to a PNG")
    show.add_argument("map", metavar="NAME|PATH", help="a built-in world or a .toml/.yaml/.map file")
    show.add_argument("--png", metavar="FILE", help="write a picture: walls, grown obstacles shaded, start")
    show.add_argument("--width", type=checked(int, lambda v: v >= 100, "a width of at least 100 pixels"),
                      default=600, help="picture width in pixels (default 600)")
    show.set_defaults(func=_show)


def _surfaces(world) -> str:
    """'diffuse' for a room of one surface, else 'smooth (12 walls), diffuse (4 walls)'."""
    counts = Counter(world.wall_surfaces)
    if len(counts) == 1:
        return next(iter(counts))
    return ", ".join(f"{name} ({n} walls)" for name, n in sorted(counts.items()))


def _describe(world) -> str:
    s = world.start
    return (f"{world.name}: {world.width:g} x {world.height:g} m, {len(world.boxes)} boxes, "
            f"{len(world.segments)} segments, {len(world.walls)} walls of {_surfaces(world)}, "
            f"start {s}, hash {world.content_hash}")


def _list(args: argparse.Namespace) -> int:
    for name in builtin_worlds():
        print(_describe(load_map(name)))
    return 0


def _show(args: argparse.Namespace) -> int:
    world = load_map(args.map)
    print(_describe(world))
    if args.png:
        write_png(args.png, render_map(world, width_px=args.width))
        print(f"wrote {args.png}")
    return 0
