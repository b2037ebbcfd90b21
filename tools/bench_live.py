"""Benchmark: what serving the live view costs a run, against the same run with video only.

Both runs are the same seeded run (sim:tutorial, the default 20 x 20 x 20 grid, an update
every 5 steps, the belief video written), alternated ``--repeat`` times in one process. The
served one also has the live hook, the aiohttp server in its thread, and a client in another
process (as a browser is) that reads /state five times a second and fetches /frame.jpg whenever the frame is new,
as the page does.

Figures:
- video_run_s, served_run_s: median wall time of the run, steps and updates included.
- served_over_video: their ratio (1.0: serving costs nothing).
- video_brain_cpu_s, served_brain_cpu_s, served_over_video_brain_cpu: the same for the CPU
  time of the brain's own thread (what the brain does, apart from waiting for a core that
  the server, its client or anything else on the machine is using).
- frames_served: PNG frames the client fetched in the last served run; updates: per run.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from beliefbot.behaviors.brain import Brain
from beliefbot.behaviors.hooks import FrameCache, VideoHook
from beliefbot.behaviors.live import LiveHook, LiveSlot
from beliefbot.behaviors.runs import DEFAULT_GRID, default_sensor, frame_renderer, make_filter
from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.localization import MotionModel
from beliefbot.localization.render import belief_panel_transform
from beliefbot.maps import load_map
from beliefbot.robot import open_robot

from .live import LiveServer

STEPS = 150
UPDATE_EVERY = 5
#: the page's poll interval [s]
POLL_S = 0.2


#: the page's part, in a process of its own as a browser would be: poll /state every POLL_S,
#: fetch the frame when its version changes; "ready" after the first poll; when stdin closes
#: (the run is over), one last poll, then the number of frames it fetched
_CLIENT = """
import json, sys, threading, urllib.request
base, poll_s = sys.argv[1], float(sys.argv[2])
done = threading.Event()
shown = fetched = 0
ready = False
while True:
    last = done.is_set()
    with urllib.request.urlopen(base + "/state", timeout=30) as r:
        version = json.loads(r.read())["frame_version"]
    if version != shown:
        with urllib.request.urlopen(base + "/frame.jpg", timeout=30) as r:
            r.read()
        shown, fetched = version, fetched + 1
    if last:
        break
    if not ready:
        ready = True
        print("ready", flush=True)
        threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    done.wait(poll_s)
print(fetched)
"""


def _one_run(world, out: Path, *, served: bool, seed: int = 0) -> tuple[float, float, int, int]:
    """(wall seconds, the brain thread's CPU seconds, updates, frames fetched) of one run."""
    with open_robot("sim:tutorial", seed=seed) as robot:
        filt = make_filter(world, DEFAULT_GRID, default_sensor(robot.geometry), MotionModel(),
                           robot.geometry)
        frames = FrameCache(frame_renderer)
        hooks = [VideoHook(out / "belief.mp4", None, frames)]
        server = client = None
        fetched = 0
        if served:
            slot = LiveSlot(steps_total=STEPS + 1)
            live = LiveHook(slot, frames, map=world, clearance_m=robot.geometry.radius, can_kidnap=True)
            hooks.insert(0, live)
            server = LiveServer(live, slot, host="127.0.0.1", port=0, transform=belief_panel_transform(world),
                                world=world).open()
            client = subprocess.Popen([sys.executable, "-c", _CLIENT, f"http://127.0.0.1:{server.port}", str(POLL_S)],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            client.stdout.readline()  # "ready": polling before the run starts
        brain = Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(seed)),
                      update_every=UPDATE_EVERY, hooks=hooks)
        try:
            t0, cpu0 = time.perf_counter(), time.thread_time()
            brain.run(STEPS)
            wall, cpu = time.perf_counter() - t0, time.thread_time() - cpu0
        finally:
            if client is not None:
                fetched = int(client.communicate("", timeout=120)[0])
            if server is not None:
                server.close()
    return wall, cpu, len(brain.updates), fetched


def run(args) -> dict:
    repeat = args.repeat or 3
    world = load_map("tutorial")
    video, served = [], []
    with tempfile.TemporaryDirectory() as tmp:
        _one_run(world, Path(tmp), served=False)  # warm numba's kernels and the table cache outside the timing
        frames = updates = 0
        for _ in range(repeat):
            video.append(_one_run(world, Path(tmp), served=False)[:2])
            wall, cpu, updates, frames = _one_run(world, Path(tmp), served=True)
            served.append((wall, cpu))
    (v, vc), (s, sc) = ((statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs))
                        for runs in (video, served))
    return {"video_run_s": v, "served_run_s": s, "served_over_video": s / v,
            "video_brain_cpu_s": vc, "served_brain_cpu_s": sc, "served_over_video_brain_cpu": sc / vc,
            "frames_served": frames, "updates": updates, "steps": STEPS + 1, "repeat": repeat}
