"""``beliefbot emulate``: serve the Pioneer's P2OS protocol from the simulator, on a pty or TCP."""

from __future__ import annotations

import argparse
import signal
import time

from beliefbot.maps import load_map, robot_type, robot_types
from beliefbot.robot.pioneer import DEFAULT_TCP_PORT

from .args import checked, probability, seconds, seed, tcp_port

count = checked(int, lambda v: v >= 0, "a count, an integer >= 0")


def add_parser(sub) -> None:
    parser = sub.add_parser(
        "emulate", help="serve P2OS from a simulated Pioneer on a pty or TCP",
        description="Serve the Pioneer's P2OS protocol from the PyBullet simulator, so that a "
                    "P2OS client (this project's serial:// or tcp:// robot, or an ARIA program) "
                    "drives a simulated robot. Prints the URL to connect to; runs until Ctrl-C. On TCP "
                    "each connection is a session of its own and one client is served at a time, "
                    "as by the manufacturer's simulator.")
    parser.add_argument("--world", default="tutorial", metavar="NAME|PATH",
                        help="a built-in world or a .toml/.yaml/.map file (default tutorial)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true",
                       help="serve on a pseudo-terminal (the default); prints serial:///dev/pts/N")
    where.add_argument("--tcp", type=tcp_port, nargs="?", const=DEFAULT_TCP_PORT, metavar="PORT",
                       help=f"serve on TCP (port {DEFAULT_TCP_PORT} if not given; "
                            "0 picks a free one)")
    parser.add_argument("--link", metavar="PATH",
                        help="with a pty: also make PATH a symbolic link to it (replacing an old one), so "
                             "that an emulator restarted with the same PATH is found where the last one was")
    parser.add_argument("--host", default="127.0.0.1",
                        help="TCP address to listen on (default 127.0.0.1)")
    parser.add_argument("--seed", type=seed, default=0,
                        help="seeds the simulator's noise and the faults")
    parser.add_argument("--robot-type", default="p3dx", metavar="NAME|FILE.p",
                        help=f"the robot: one of {', '.join(robot_types())} or an ARIA .p parameter "
                             "file (default p3dx, both sonar rings, as AMRISim)")
    parser.add_argument("--sonar", default="realistic", metavar="PRESET",
                        help="the simulated sonar ring: realistic (default), gentle or ideal")
    parser.add_argument("--surface", metavar="NAME",
                        help="what the walls are made of where the map does not say (smooth, diffuse)")
    parser.add_argument("--name", default="beliefbot", help="the robot name in the SYNC2 reply")
    parser.add_argument("--duration", type=seconds, metavar="S",
                        help="stop after S seconds (default: until Ctrl-C or SIGTERM)")
    faults = parser.add_argument_group("faults (all off by default; seeded by --seed)")
    faults.add_argument("--drop-bytes", type=probability, default=0.0, metavar="P",
                        help="lose each byte sent with probability P")
    faults.add_argument("--corrupt", type=probability, default=0.0, metavar="P",
                        help="send each packet with a wrong checksum with probability P")
    faults.add_argument("--sip-delay", type=seconds, default=0.0, metavar="S",
                        help="send every SIP S seconds late")
    faults.add_argument("--pause-sips-after", type=seconds, metavar="S",
                        help="stop the SIP stream S seconds after OPEN")
    faults.add_argument("--drop-connection-after", type=seconds, metavar="S",
                        help="drop the link S seconds after each OPEN "
                             "(TCP: close the socket; pty: dead for 5 s)")
    faults.add_argument("--drop-connection-count", type=count, metavar="N",
                        help="drop the link at most N times in all (default: after every OPEN)")
    parser.set_defaults(func=_emulate)


def _emulate(args: argparse.Namespace) -> int:
    # the simulator (and PyBullet) load only for this command
    from beliefbot.sim.emulator import Faults, PtyLink, TcpLink, serve
    from beliefbot.sim.errors import SimError
    from beliefbot.sim.sonar import PRESETS

    if args.sonar not in PRESETS:
        raise SimError(f"--sonar {args.sonar!r}: expected one of {', '.join(PRESETS)}")

    faults = Faults(drop_byte_prob=args.drop_bytes, corrupt_checksum_prob=args.corrupt,
                    sip_delay_s=args.sip_delay, pause_sips_after_s=args.pause_sips_after,
                    drop_connection_after_s=args.drop_connection_after,
                    drop_connection_count=args.drop_connection_count)
    world = load_map(args.world, surface=args.surface)
    kind = robot_type(args.robot_type)
    if args.link is not None and args.tcp is not None:
        raise SimError("--link is for a pty; a TCP emulator is found by its port")
    link = TcpLink(args.host, args.tcp) if args.tcp is not None else PtyLink(args.link)
    emulator = serve(world, link=link, seed=args.seed, faults=faults, robot=kind, name=args.name,
                     sonar=PRESETS[args.sonar]())
    # Ctrl-C and SIGTERM are taken synchronously, by this thread, between two looks at the
    # emulator: blocked before its thread starts (which inherits the mask), so no
    # KeyboardInterrupt lands in the middle of serving or of stopping
    before = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        with emulator:
            print(f"emulating a {kind.name} ({kind.n_sonars} sonars) in '{world.name}' on "
                  f"{emulator.url}", flush=True)
            _serve_until_told(emulator, args.duration)
        print(f"stopped emulating on {emulator.url}", flush=True)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)
    return 0


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
#: how often the wait for a stop signal looks whether the emulator has failed [s]
_LOOK_S = 0.2


def _serve_until_told(emulator, duration_s: float | None) -> None:
    """Return on SIGINT or SIGTERM, or after duration_s (None: never); raise if the emulator
    stopped on an error."""
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while True:
        left = _LOOK_S if deadline is None else min(_LOOK_S, deadline - time.monotonic())
        if left <= 0.0 or signal.sigtimedwait(_STOP_SIGNALS, left) is not None:
            return
        emulator.wait(0.0)
