"""``beliefbot run``: the main job, a robot wandering with grid localization, and ``beliefbot replay``."""

from __future__ import annotations

import argparse
import math
import sys
from contextlib import ExitStack
from pathlib import Path

from beliefbot.behaviors.hooks import FrameCache, describe_gaps, describe_learnt
from beliefbot.behaviors.live import LiveHook, LiveSlot
from beliefbot.behaviors.runs import (DEFAULT_GRID, DEFAULT_SENSOR_NAME, DEFAULT_UPDATE_EVERY, FILTERS, STARTS,
                                      ReplaySettings, RunConfig, RunError, RunPlan, choose_out_dir, frame_renderer,
                                      plan, plan_replay, replay, run, run_bytes)
from beliefbot.localization import sensor_model_from_spec
from beliefbot.localization.grid import describe_grid
from beliefbot.localization.mcl import MclConfig
from beliefbot.localization.particles_render import particles_panel_transform
from beliefbot.localization.render import belief_panel_transform
from beliefbot.localization.sensor import NAMED_MODELS
from beliefbot.localization.video import FORMATS as VIDEO_FORMATS
from beliefbot.maps import LAB_TYPE, robot_types
from beliefbot.robot import ReconnectPolicy

from .args import checked, parse_grid, positive_float, positive_int, seconds, seed
from .live import LiveServer, parse_serve

#: --reconnect N: attempts (>= 0), or "forever" (None)
_reconnect_attempts = checked(lambda t: None if t.strip().lower() == "forever" else int(t),
                              lambda v: v is None or v >= 0, "a number of attempts >= 0, or forever")


def add_filter_options(parser: argparse.ArgumentParser, *, defaults: bool) -> None:
    """Options that decide the filter; a replay defaults them to what the log recorded."""
    parser.add_argument("--world", metavar="NAME|PATH", help="the map to localize in (default: the "
                        "simulated robot's world, else tutorial)" if defaults else "(default: the log's)")
    parser.add_argument("--grid", type=parse_grid, metavar="G", help="K for K x K x K, or NXxNYxNT (default "
                        + (f"{DEFAULT_GRID[0]} on the lab's rooms, cells of about 10 cm and 5 degrees on larger maps)"
                           if defaults else "the log's, else as `run` would choose on its map)"))
    parser.add_argument("--update-every", type=positive_int, default=DEFAULT_UPDATE_EVERY if defaults else None,
                        metavar="N", help="steps between filter updates (default "
                        + ("5)" if defaults else "the log's)"))
    parser.add_argument("--sensor-model", metavar="|".join(NAMED_MODELS) + "|FILE",
                        help="sonar model: lab (the lab's Gaussian, sigma 0.5 m), gauss (with --sigma), beam (the "
                             "textbook mixture), calibrated (the shipped range_beam model), adaptive (that model "
                             "re-estimated by the filter as it runs) or a model file from `beliefbot calibrate` "
                             "(default " + (f"{DEFAULT_SENSOR_NAME}, any ring" if defaults else
                                            f"the log's, else {DEFAULT_SENSOR_NAME}") + ")")
    parser.add_argument("--sigma", type=positive_float, metavar="M",
                        help="sigma of the gauss model [m] (default 0.5)")
    parser.add_argument("--filter", choices=FILTERS, default="grid" if defaults else None,
                        help="the grid Bayes filter or Monte Carlo localization (default "
                        + ("grid)" if defaults else "the log's)"))
    parser.add_argument("--particles", type=positive_int, metavar="N",
                        help=f"mcl: at most N particles (default {MclConfig().max_particles})")
    parser.add_argument("--min-particles", type=positive_int, metavar="N",
                        help=f"mcl: at least N particles (default {MclConfig().min_particles}, or N of "
                             "--particles if that is fewer)")


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="wander with grid localization; write log, video and metrics",
                       description="The main job. With no arguments: the simulated Pioneer in the tutorial "
                                   "world from an unknown pose, kidnapped halfway, written under runs/.")
    p.add_argument("--robot", default=None, metavar="URL",
                   help="sim:WORLD (default sim:tutorial), serial:///dev/ttyUSB0, tcp://HOST:PORT")
    p.add_argument("--robot-type", default=None, metavar="NAME|FILE.p",
                   help=f"the robot's type, whose sonars the filter hears: {', '.join(robot_types())} "
                        "or an ARIA .p file (default: the URL's robot=, else the type a Pioneer "
                        f"(serial:, tcp:) names in its SYNC2 reply, else {LAB_TYPE}, the lab's front ring of 8)")
    add_filter_options(p, defaults=True)
    p.add_argument("--steps", type=positive_int, default=500, help="steps after the first (default 500)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the simulation, the wanderer, the kidnapping")
    kidnap = p.add_mutually_exclusive_group()
    kidnap.add_argument("--kidnap-at", type=positive_int, metavar="STEP",
                        help="kidnap the simulated robot before this step (default: halfway)")
    kidnap.add_argument("--no-kidnap", action="store_true", help="do not kidnap the robot")
    p.add_argument("--start", choices=STARTS, default="random",
                   help="where a simulated robot starts: a seeded random free pose (default) or the "
                        "map's start pose; the filter starts from a uniform belief either way")
    p.add_argument("--no-video", action="store_true", help="skip belief.mp4 and belief.png")
    p.add_argument("--video-format", choices=VIDEO_FORMATS, default="mp4",
                   help="belief.mp4 (H.264, the default) or belief.webm (VP9)")
    p.add_argument("--fps", type=positive_float, default=5.0, help="video frames (updates) per second (default 5)")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/WORLD-seedS, numbered if taken)")
    p.add_argument("--serve", type=parse_serve, metavar="[HOST:]PORT",
                   help="serve a live view of the run at http://HOST:PORT/ (HOST default 127.0.0.1, PORT 0: "
                        "any free one); its URL carries the token that Stop and kidnapping need")
    default = ReconnectPolicy()
    p.add_argument("--reconnect", type=_reconnect_attempts, nargs="?", const=default.attempts,
                   default=default.attempts, metavar="N|forever",
                   help=f"when the link to a serial:// or tcp:// robot is lost, reopen it up to N times, keeping "
                        f"the belief (default {default.attempts}, over about 30 s; 0: the run ends)")
    p.add_argument("--reconnect-wait", type=seconds, default=default.first_wait_s, metavar="S",
                   help=f"wait before the first reconnection attempt, doubling up to "
                        f"{default.max_wait_s / default.first_wait_s:g}x (default {default.first_wait_s:g} s)")
    p.set_defaults(func=_run)

    r = sub.add_parser("replay", help="re-run the filter over a recorded run, printing each update")
    r.add_argument("log", metavar="LOG", help="a run's log.jsonl")
    add_filter_options(r, defaults=False)
    r.add_argument("--video", metavar="FILE.mp4",
                   help="also write the belief video of the replay (.mp4: H.264, .webm: VP9; no suffix: "
                        "--video-format's), and its report page beside it, FILE.html")
    r.add_argument("--video-format", choices=VIDEO_FORMATS, default=None,
                   help="with --video: mp4 (H.264, the default) or webm (VP9)")
    r.add_argument("--fps", type=positive_float, default=5.0, help="video frames per second (default 5)")
    r.set_defaults(func=_replay)


def _sensor(args, default: str | None):
    """The model the options name (--sigma alone means gauss; neither: ``default``, None for the
    log's); its per-sonar fields are checked against the robot's ring once that is known (the
    run's plan, the replayed log's filter)."""
    spec = args.sensor_model or ("gauss" if args.sigma is not None else default)
    return None if spec is None else sensor_model_from_spec(spec, sigma_m=args.sigma)


def _mcl(args) -> MclConfig | None:
    if args.particles is None and args.min_particles is None:
        return None
    base = MclConfig()
    top = args.particles or max(base.max_particles, args.min_particles)
    return MclConfig(min_particles=args.min_particles or min(base.min_particles, top), max_particles=top)


_OUTPUTS = ("log.jsonl", "metrics.json", "belief.mp4", "belief.webm", "belief.png")


def _new_folders(path: Path) -> list[Path]:
    """The folders that making ``path`` would create, deepest first."""
    new = []
    while not path.exists():
        new.append(path)
        path = path.parent
    return new


def _discard_if_nothing_ran(out: Path, new_folders: list[Path]) -> None:
    """After a failed start: remove what the run made, unless it recorded at least one step."""
    log = out / "log.jsonl"
    if log.exists() and len(log.read_text(encoding="utf-8", errors="replace").splitlines()) > 1:
        return
    for name in _OUTPUTS:
        (out / name).unlink(missing_ok=True)
    for folder in new_folders:
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


def _reconnect(args) -> ReconnectPolicy:
    """The attempts asked for, their waits the default schedule scaled to --reconnect-wait."""
    default = ReconnectPolicy()
    scale = args.reconnect_wait / default.first_wait_s
    return ReconnectPolicy(attempts=args.reconnect, first_wait_s=args.reconnect_wait,
                           max_wait_s=default.max_wait_s * scale)


def _run(args: argparse.Namespace) -> int:
    if args.filter != "mcl" and (args.particles or args.min_particles):
        raise RunError("--particles and --min-particles are for --filter mcl")
    robot = args.robot or f"sim:{args.world or 'tutorial'}"
    config = RunConfig(robot=robot, world=args.world, grid=args.grid, update_every=args.update_every,
                       steps=args.steps, seed=args.seed, sensor=_sensor(args, None),
                       kidnap_at=None if args.no_kidnap else (args.kidnap_at or "auto"),
                       video=not args.no_video, video_format=args.video_format, fps=args.fps, start=args.start,
                       robot_type=args.robot_type, filter=args.filter, mcl=_mcl(args) or MclConfig(),
                       reconnect=_reconnect(args))
    checked = plan(config)  # every option checked before anything is created
    name = Path(checked.sim_world).stem if checked.sim_world else robot.split(":", 1)[0]
    out = choose_out_dir(args.out, f"{Path(args.world).stem if args.world else name}-seed{args.seed}")
    new_folders = _new_folders(out)
    if checked.config.filter == "grid":
        need = run_bytes(checked.config.grid, checked.robot_type.n_sonars, checked.config.video or bool(args.serve))
        print(f"{describe_grid(checked.world, checked.config.grid, checked.robot_type.n_sonars)}, "
              f"the run about {need / 1e6:,.0f} MB; {checked.describe_ring()}", flush=True)
    else:
        mcl = checked.config.mcl
        print(f"{checked.world.name}: mcl, {mcl.min_particles}-{mcl.max_particles} particles; "
              f"{checked.describe_ring()}", flush=True)
    try:
        with ExitStack() as stack:
            live = _serve(stack, args.serve, checked) if args.serve else None
            result = run(checked, out, live=live)
    except KeyboardInterrupt:
        _discard_if_nothing_ran(out, new_folders)
        if out.exists():
            print(f"beliefbot: interrupted; {out} holds the steps taken so far (metrics.json says "
                  "\"completed\": false)", file=sys.stderr)
        else:
            print("beliefbot: interrupted before the first step; nothing written", file=sys.stderr)
        return 130
    except BaseException:
        _discard_if_nothing_ran(out, new_folders)
        raise
    stopped = f"; {result.stopped_by}" if result.stopped_by else ""
    print(f"{out}: {result.summary.describe()}{describe_gaps(result.gaps)}{describe_learnt(result.sensor_learnt)}"
          f"{stopped}")
    files = (["log.jsonl", "metrics.json"] + ([] if args.no_video else [f"belief.{args.video_format}", "belief.png"])
             + (["report.html"] if (out / "report.html").exists() else []))
    print("wrote " + ", ".join(str(out / f) for f in files))
    return 0


def _serve(stack: ExitStack, address: tuple[str, int], checked: RunPlan) -> LiveHook:
    """Start the live view of the run ``checked`` plans (closed with ``stack``); print its URL."""
    transform = (belief_panel_transform if checked.config.filter == "grid" else particles_panel_transform)(
        checked.world)
    slot = LiveSlot(steps_total=checked.config.steps + 1)
    hook = LiveHook(slot, FrameCache(frame_renderer), map=checked.world,
                    clearance_m=checked.robot_type.geometry.radius, can_kidnap=checked.sim_world is not None)
    server = stack.enter_context(LiveServer(hook, slot, host=address[0], port=address[1], transform=transform,
                                            world=checked.world))
    print(f"live view: {server.url}", flush=True)
    return hook


def _replay(args: argparse.Namespace) -> int:
    settings = ReplaySettings(world=args.world, grid=args.grid, update_every=args.update_every,
                              sensor=_sensor(args, None), filter=args.filter, mcl=_mcl(args))
    video = _replay_video(args)
    page = None if video is None else video.with_suffix(".html")
    checked = plan_replay(args.log, settings, video=video is not None)
    print(checked.describe(video=video is not None), flush=True)
    result = replay(checked, video_path=video, fps=args.fps, report_path=page)
    for u in result.updates:
        line = f"update {u.index:4d}  step {u.step:5d}  best {u.best_pose}"
        if u.estimate is not None:
            e, (sx, sy, st) = u.estimate.pose, u.estimate.sigmas()
            line += (f"  estimate ({e.x:.3f}, {e.y:.3f}, {math.degrees(e.theta):6.1f} deg)"
                     f" sd ({100 * sx:.1f} cm, {100 * sy:.1f} cm, {math.degrees(st):.1f} deg)")
        if u.quality is not None:
            line += (f"  error {u.quality.estimate_error_m:.2f} m "
                     f"{math.degrees(u.quality.estimate_error_rad):5.1f} deg")
        print(line)
    print(result.summary.describe() + describe_gaps(result.gaps) + describe_learnt(result.sensor_learnt))
    if video:
        print(f"wrote {video}, {page}")
    return 0


def _replay_video(args: argparse.Namespace) -> Path | None:
    """The replay's video file: --video, given the suffix --video-format names if it has none."""
    if args.video is None:
        if args.video_format is not None:
            raise RunError("--video-format goes with --video FILE")
        return None
    video = Path(args.video)
    if not video.suffix:
        return video.with_name(f"{video.name}.{args.video_format or 'mp4'}")
    if args.video_format is not None and video.suffix.lower() != f".{args.video_format}":
        raise RunError(f"--video {video} is not a .{args.video_format} file, as --video-format {args.video_format} says")
    return video
