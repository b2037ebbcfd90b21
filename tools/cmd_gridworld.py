"""``beliefbot gridworld NAME --moves "east east stay" --seed N [--png F] [--video F] [--quiet]``."""

from __future__ import annotations

import argparse
import contextlib

from beliefbot.localization.discrete.gridworld import NAMED_WORLDS, named_world, parse_moves
from beliefbot.localization.video import VideoWriter

from beliefbot.maps.files import write_png

from .args import checked, seed


def add_parser(sub) -> None:
    worlds = "\n".join(f"  {name:<7} {f.__doc__}" for name, f in NAMED_WORLDS.items())
    parser = sub.add_parser(
        "gridworld", help="move a robot in the lab's colored grid world and print its belief",
        description="Move the true robot by sampling the world's motion model, let it see a color\n"
                    "sampled from the sensor model, and print the belief after the transition and\n"
                    "after the observation.",
        epilog=f"worlds:\n{worlds}\n\npictures: each square's border is its color; the interior's gray is its\n"
               "probability relative to the most likely square (lighter = more likely), written in;\n"
               "the orange dot is the robot's true square.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("name", metavar="NAME", help="one of: " + ", ".join(NAMED_WORLDS))
    parser.add_argument("--moves", default="", help='moves among north south east west stay, '
                        'separated by spaces, e.g. "east east stay"')
    parser.add_argument("--seed", type=seed, default=0, help="seed of the true moves and observations (default 0)")
    parser.add_argument("--png", metavar="FILE", help="write a picture of the final belief")
    parser.add_argument("--video", metavar="FILE.mp4",
                        help="write a video (.mp4: H.264, .webm: VP9): the start, then each move after the "
                             "transition and after the observation")
    parser.add_argument("--fps", type=float, default=2.0, help="video frames per second (default 2)")
    parser.add_argument("--cell", type=checked(int, lambda v: v >= 16, "at least 16 pixels"), default=64, help="square size in pixels (default 64)")
    parser.add_argument("--quiet", action="store_true", help="print only the final line")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    moves = parse_moves(args.moves)
    world = named_world(args.name, args.seed, verbose=not args.quiet)
    if not args.quiet:
        print(f"{args.name}: {NAMED_WORLDS[args.name].__doc__}\n{world.describe()}\n")
    video = VideoWriter(args.video, fps=args.fps) if args.video else None
    with video or contextlib.nullcontext():
        if video:
            video.write(world.render(caption="start: uniform belief", cell_px=args.cell))
        for k, move in enumerate(moves, 1):
            step = world.move(move)
            if video:
                video.write(world.render(step.predicted, caption=f"{k}. {move}: after the move", cell_px=args.cell))
                video.write(world.render(caption=f"{k}. {move}: sees {step.observed}", cell_px=args.cell))
    best = world.estimator.most_likely()
    plural = "" if len(moves) == 1 else "s"
    print(f"after {len(moves)} move{plural} the robot is at {world.robot}; the most likely square is "
          f"{best} ({world.estimator.belief[best]:.3f})")
    if video:
        print(f"wrote {args.video} ({video.frames_written} frames)")
    if args.png:
        write_png(args.png, world.render(caption=f"{args.name} after {len(moves)} moves", cell_px=args.cell))
        print(f"wrote {args.png}")
    return 0
