"""How a run recovers from a lost link: runs on the emulator, scored against the emulator's
truth (which a P2OS client never sees) before and after one gap.

    python -m beliefbot.tools.study_reconnect --seeds 0 1 2 3 --filter grid --link pty

The link is dropped once the estimate has been within the tolerance (scoring.within) for
HOLD_UPDATES updates, so the gap meets a filter that was tracking. On a pty the line goes dead
for 5 s and the robot drives on until its watchdog stops it; on TCP the session ends and the
robot stops at once. Prints one line per seed and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from beliefbot.behaviors.brain import Brain, Hook
from beliefbot.behaviors.runs import DEFAULT_GRID, default_sensor, make_filter
from beliefbot.behaviors.scoring import HOLD_UPDATES, first_held, within
from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.localization import MotionModel
from beliefbot.maps import load_map, robot_type
from beliefbot.maps.pose import wrap_angle
from beliefbot.robot import ReconnectingRobot, ReconnectPolicy, open_robot


class TruthHook(Hook):
    """The emulated body's pose at each update, the estimate's error against it, and the
    drop of the link once the estimate has held within the tolerance."""

    def __init__(self, emulator):
        self.emulator = emulator
        self.errors: list[tuple[float, float]] = []
        self.truths = []
        self.dropped_at: int | None = None

    def on_update(self, brain, update) -> None:
        with self.emulator.hold() as sim:
            truth = sim.true_pose()
        e = update.estimate.pose
        self.truths.append(truth)
        self.errors.append((math.hypot(e.x - truth.x, e.y - truth.y), abs(wrap_angle(e.theta - truth.theta))))
        recent = self.errors[-HOLD_UPDATES:]
        if self.dropped_at is None and len(recent) == HOLD_UPDATES and all(within(*r) for r in recent):
            self.emulator.drop_connection()
            self.dropped_at = update.index


def one_run(seed: int, filter_kind: str, link_kind: str, steps: int) -> dict:
    from beliefbot.sim.emulator import PtyLink, TcpLink, serve

    world = load_map("tutorial")
    kind = robot_type("p3dx-front")
    rng = np.random.default_rng(seed)
    start = world.random_free_pose(rng, kind.geometry.radius + 0.15)
    link = PtyLink() if link_kind == "pty" else TcpLink("127.0.0.1", 0)
    with serve(world, link=link, seed=seed, start=start, robot=kind,
               sip_period_s=0.05, sonar_period_s=0.01) as emulator:
        url = f"{emulator.url}?step_duration_s=0.2&robot=p3dx-front"
        with ReconnectingRobot(open_robot(url), lambda: open_robot(url), ReconnectPolicy(first_wait_s=0.2),
                               name=url) as robot:
            filt = make_filter(world, DEFAULT_GRID, default_sensor(robot.geometry), MotionModel(),
                               robot.geometry, kind=filter_kind, seed=seed)
            truth = TruthHook(emulator)
            brain = Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(seed + 1000)),
                          update_every=5, hooks=[truth])
            brain.run(steps)
    gap_update = next((u.index for u in brain.updates if u.gaps), None)
    ok = [within(*e) for e in truth.errors]
    result = {"seed": seed, "gaps": len(brain.gaps), "gap_update": gap_update,
              "gap_s": None if not brain.gaps else round(brain.gaps[0].duration_s, 2),
              "max_motion": None if not brain.gaps else [round(m, 3) for m in brain.gaps[0].max_motion]}
    if gap_update is not None:
        before = truth.errors[gap_update - 1]
        back = first_held(ok, gap_update)
        # how far the body went between the two updates around the gap, unseen in part
        moved = truth.truths[gap_update].distance_to(truth.truths[gap_update - 1])
        result.update({"error_before_m": round(before[0], 3), "tracking_before": ok[gap_update - 1],
                       "truth_moved_m": round(moved, 3),
                       "error_at_gap_m": round(truth.errors[gap_update][0], 3),
                       "updates_to_relocalize": None if back is None else back - gap_update})
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--filter", choices=("grid", "mcl"), default="grid")
    parser.add_argument("--link", choices=("pty", "tcp"), default="pty")
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args(argv)
    results = []
    for seed in args.seeds:
        r = one_run(seed, args.filter, args.link, args.steps)
        results.append(r)
        print(json.dumps(r), flush=True)
    back = [r.get("updates_to_relocalize") for r in results]
    print(json.dumps({"filter": args.filter, "link": args.link, "runs": len(results),
                      "updates_to_relocalize": back}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
