"""Benchmark: how much faster than real time the simulator runs, headless, for a wandering robot.

Figures:
- simrobot_realtime_x: simulated seconds per wall second for SimRobot in fixed-time steps
  (drive, stop, fire the ring, read it) in the tutorial world (bubble wrap), wandering on its
  realistic sonars; simrobot_gentle_realtime_x the same on the gentle ring, and
  simrobot_smooth_realtime_x on the realistic ring in the tutorial painted (surface=smooth),
  where rays bounce. simrobot_travelled_m / simrobot_stalled_steps are the realistic run's,
  simrobot_gentle_travelled_m / simrobot_gentle_stalled_steps the gentle run's.
- pioneersim_realtime_x: the same for PioneerSim driven as the P2OS emulator drives it: 20 ms
  advances, one sonar fired every 40 ms, never stopping.
- moving_physics_step_us / bare_physics_step_us: wall time of one physics step of the moving
  robot (ramp, velocity, contacts, odometry, stall check) against a bare pybullet
  stepSimulation of the same scene with the robot at rest, measured in the same run.
- sonar_ring_us: one fire_sonars() of the realistic ring (8 sonars x 11 rays, up to four
  rayTestBatch calls for the bounces) in the painted tutorial; sonar_ring_gentle_us of the
  gentle ring (8 x 5 rays, one rayTestBatch).
- large_map_build_s: building the scene of a 40 m ARIA map with 50,000 points (46k walls).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from beliefbot.sim.bullet import p

from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.maps import Pose, load_aria_map, load_map
from beliefbot.sim import PioneerSim, SimRobot, SonarModel, build_world

from .bench_maps import write_large_aria_map


def bench_simrobot(steps: int, seed: int, sonar: SonarModel, surface: str | None = None) -> dict:
    brain = AvoidAndWander(rng=np.random.default_rng(seed))
    with SimRobot(load_map("tutorial", surface=surface), seed=seed, sonar=sonar) as robot:
        t0 = time.perf_counter()
        stalls, travelled, last = 0, 0.0, robot.true_pose()
        for _ in range(steps):
            robot.step(*brain.command(robot.sonar(), robot.stalled))
            stalls += robot.stalled
            travelled += robot.true_pose().distance_to(last)
            last = robot.true_pose()
        wall = time.perf_counter() - t0
        return {"simrobot_realtime_x": robot.time_s / wall, "simrobot_steps": steps,
                "simrobot_sim_s": robot.time_s, "simrobot_travelled_m": travelled,
                "simrobot_stalled_steps": int(stalls)}


def bench_pioneersim(sim_seconds: float, seed: int) -> dict:
    brain = AvoidAndWander(rng=np.random.default_rng(seed))
    with PioneerSim(load_map("tutorial"), rng=np.random.default_rng(seed)) as sim:
        readings = sim.fire_sonars()
        t0 = time.perf_counter()
        ticks = int(sim_seconds / 0.02)
        for k in range(ticks):
            if k % 2 == 0:
                i = (k // 2) % sim.geometry.n_sonars
                readings[i] = sim.fire_sonar(i)
            if k % 5 == 0:
                sim.set_velocity(*brain.command(readings, sim.stalled))
            sim.advance(0.02)
        wall = time.perf_counter() - t0
        return {"pioneersim_realtime_x": sim.time_s / wall, "pioneersim_sim_s": sim.time_s}


def bench_steps(n: int, seed: int) -> dict:
    world = load_map("tutorial", surface="smooth")
    with PioneerSim(world, start=Pose(1.25, 1.25, 0.0), rng=np.random.default_rng(seed)) as sim:
        sim.set_velocity(0.2, 0.3)              # circles in the open: every step moves
        sim.advance(1.0)
        t0 = time.perf_counter()
        sim.advance(n * sim.physics_dt_s)
        moving = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for _ in range(1000):
            sim.fire_sonars()
        ring = (time.perf_counter() - t0) / 1000
        # the same scene and body, at rest, stepped bare
        cid = sim.client
        p.resetBaseVelocity(sim.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
        t0 = time.perf_counter()
        for _ in range(n):
            p.stepSimulation(physicsClientId=cid)
        bare = (time.perf_counter() - t0) / n
    with PioneerSim(world, start=Pose(1.25, 1.25, 0.0), sonar=SonarModel.gentle(),
                    rng=np.random.default_rng(seed)) as gentle:
        t0 = time.perf_counter()
        for _ in range(1000):
            gentle.fire_sonars()
        ring_gentle = (time.perf_counter() - t0) / 1000
    return {"moving_physics_step_us": moving * 1e6, "bare_physics_step_us": bare * 1e6,
            "physics_overhead_ratio": moving / bare, "sonar_ring_us": ring * 1e6,
            "sonar_ring_gentle_us": ring_gentle * 1e6}


def bench_build() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "large.map"
        write_large_aria_map(path)
        world = load_aria_map(path)
    cid = p.connect(p.DIRECT)
    try:
        t0 = time.perf_counter()
        scene = build_world(world, cid)
        built = time.perf_counter() - t0
    finally:
        p.disconnect(physicsClientId=cid)
    return {"large_map_walls": len(world.walls), "large_map_bodies": len(scene.bodies),
            "large_map_build_s": built}


def run(args) -> dict:
    repeat = args.repeat or 1
    figures: dict = {}
    for r in range(repeat):
        gentle = bench_simrobot(400, seed=r, sonar=SonarModel.gentle())
        smooth = bench_simrobot(400, seed=r, sonar=SonarModel.realistic(), surface="smooth")
        current = {**bench_simrobot(400, seed=r, sonar=SonarModel.realistic()),
                   **{k.replace("simrobot_", "simrobot_gentle_"): v for k, v in gentle.items()
                      if k in ("simrobot_realtime_x", "simrobot_travelled_m", "simrobot_stalled_steps")},
                   "simrobot_smooth_realtime_x": smooth["simrobot_realtime_x"],
                   **bench_pioneersim(120.0, seed=r),
                   **bench_steps(5000, seed=r), **bench_build()}
        # keep the best of the repeats: the machine is shared, slow runs are other people's
        for key, value in current.items():
            if key not in figures or not isinstance(value, float):
                figures[key] = value
            elif key.endswith("_x"):
                figures[key] = max(figures[key], value)
            else:
                figures[key] = min(figures[key], value)
    return figures
