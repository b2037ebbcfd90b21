"""The live view: the slot and hook in process, then a real run served over real HTTP."""

import argparse
import json
import math
import threading

import cv2
import numpy as np
import pytest

from beliefbot.behaviors.brain import Brain, Hook
from beliefbot.behaviors.hooks import FrameCache, MetricsHook
from beliefbot.behaviors.live import STOPPED_FROM_PAGE, LiveError, LiveHook, LiveSlot
from beliefbot.behaviors.runs import frame_renderer, make_filter
from beliefbot.behaviors.wander import AvoidAndWander
from beliefbot.localization import GaussianSensor, MotionModel
from beliefbot.localization import PoseGrid
from beliefbot.localization.render import belief_panel_transform, render_frame
from beliefbot.maps import load_map
from beliefbot.robot import RecordingRobot, open_robot, read_log
from beliefbot.tools.live import parse_serve
from live_run import LiveRun

WORLD = load_map("tutorial")
RADIUS = 0.25


class Calls(Hook):
    """Calls ``action(brain, update)`` at update ``at``, from another thread (as a server would)."""

    def __init__(self, at, action):
        self.at, self.action = at, action
        self.steps_when_called = None

    def on_update(self, brain, update):
        if update.index == self.at:
            self.steps_when_called = brain.steps_taken
            worker = threading.Thread(target=self.action)
            worker.start()
            worker.join()


def live_brain(tmp_path, hooks, can_kidnap=True):
    robot = RecordingRobot(open_robot("sim:tutorial", seed=2), tmp_path / "log.jsonl", map_name=WORLD.name,
                           map_hash=WORLD.content_hash, url="sim:tutorial")
    filt = make_filter(WORLD, (10, 10, 12), GaussianSensor(sigma_m=0.5), MotionModel(), robot.geometry)
    slot = LiveSlot(steps_total=41)
    live = LiveHook(slot, FrameCache(frame_renderer), map=WORLD, clearance_m=robot.geometry.radius,
                    can_kidnap=can_kidnap)
    brain = Brain(robot, filt, behavior=AvoidAndWander(rng=np.random.default_rng(2)), update_every=4,
                  hooks=[live, *hooks(live)])
    return robot, brain, live, slot


def test_a_kidnap_asked_from_another_thread_happens_before_the_next_step_and_is_in_the_log(tmp_path):
    target = (3.5, 1.5, math.pi / 2)
    calls = Calls(2, lambda: live.request_kidnap(*target))
    robot, brain, live, slot = live_brain(tmp_path, lambda live: [calls])
    with robot:
        brain.run(20)
    log = read_log(tmp_path / "log.jsonl")
    k = calls.steps_when_called  # the kidnap comes before the step of this index
    assert live.kidnaps() == [{"before_step": k, "update": 3, "pose": list(target)}]
    before, after = log.steps[k - 1].true_pose, log.steps[k].true_pose
    # one step from the target: at most cruise speed x step length away (0.3 m/s x 0.5 s)
    assert math.hypot(after.x - target[0], after.y - target[1]) <= 0.3 * 0.5 + 0.01
    assert math.hypot(before.x - target[0], before.y - target[1]) > 0.5
    state, frame = slot.read()
    assert state.kidnaps == tuple(live.kidnaps()) and state.finished and state.stopped_by is None
    assert state.frame_version == len(brain.updates) and frame.shape == frame_renderer(brain, brain.updates[-1]).shape


def test_a_kidnap_keeping_the_heading_and_refused_kidnaps(tmp_path):
    calls = Calls(1, lambda: live.request_kidnap(1.0, 1.0))
    robot, brain, live, slot = live_brain(tmp_path, lambda live: [calls])
    with pytest.raises(LiveError, match="not a free point"):
        live.request_kidnap(0.3, 4.5)  # inside the box in the north-west corner
    with pytest.raises(LiveError, match="not a free point"):
        live.request_kidnap(2.55, 1.0)  # on the wall at x = 2.5..2.6
    with pytest.raises(LiveError, match="finite numbers"):
        live.request_kidnap(float("nan"), 1.0)
    with robot:
        brain.run(10)
    log = read_log(tmp_path / "log.jsonl")
    k = live.kidnaps()[0]["before_step"]
    assert live.kidnaps()[0]["pose"][2] == pytest.approx(log.steps[k - 1].true_pose.theta, abs=1e-6)
    off_sim = LiveHook(LiveSlot(), frame_renderer, map=WORLD, clearance_m=RADIUS, can_kidnap=False)
    with pytest.raises(LiveError, match="only a simulated robot"):
        off_sim.request_kidnap(1.0, 1.0)


def test_stop_from_another_thread_ends_the_run_within_a_step_with_whole_outputs(tmp_path):
    calls = Calls(3, lambda: live.request_stop())
    metrics = MetricsHook(tmp_path / "metrics.json", hand_kidnaps=lambda: live.kidnaps())
    robot, brain, live, slot = live_brain(tmp_path, lambda live: [calls, metrics])
    with robot:
        brain.run(40)
    assert brain.stopped_by == STOPPED_FROM_PAGE
    # stop asked during the update after step 13: no further step was taken
    assert brain.steps_taken == calls.steps_when_called == 13
    log = read_log(tmp_path / "log.jsonl")
    assert len(log.steps) == 13 and not log.truncated
    summary = json.loads((tmp_path / "metrics.json").read_text())["summary"]
    assert summary["completed"] is False and summary["stopped_by"] == STOPPED_FROM_PAGE
    assert summary["steps"] == 13 and "hand_kidnaps" not in summary
    state, _ = slot.read()
    assert state.finished and state.stopped_by == STOPPED_FROM_PAGE and state.step == 13


def test_the_slot_hands_out_a_consistent_state_and_frame():
    slot = LiveSlot()
    assert slot.read() == (slot.read()[0], None) and slot.read()[0].frame_version == 0
    a, b = np.zeros((2, 2, 3), np.uint8), np.ones((2, 2, 3), np.uint8)
    slot.change(frame=a, update=0)
    slot.change(step=7)
    slot.change(frame=b, update=1)
    state, frame = slot.read()
    assert (state.frame_version, state.update, state.step) == (2, 1, 7) and frame is b


@pytest.mark.parametrize("text, expected", [("8765", ("127.0.0.1", 8765)), ("0", ("127.0.0.1", 0)),
                                            ("0.0.0.0:80", ("0.0.0.0", 80)), ("[::1]:9000", ("::1", 9000))])
def test_serve_addresses(text, expected):
    assert parse_serve(text) == expected


@pytest.mark.parametrize("text", ["", "x", "host:", ":80", "70000", "localhost:-1"])
def test_bad_serve_addresses_are_one_line_errors(text):
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected \[HOST:\]PORT"):
        parse_serve(text)


def test_a_served_run_over_http_token_stop_and_kidnap(tmp_path):
    out = tmp_path / "r"
    run = LiveRun(out, "--steps", "100000", "--no-kidnap", "--no-video", "--seed", "4")
    try:
        assert run.base.startswith("http://127.0.0.1:") and len(run.token) >= 32
        # frames are rendered for the page even with --no-video
        first = run.wait_state(lambda s: s["frame_version"] >= 1, "a first frame")
        status, jpeg = run.request("/frame.jpg")
        frame = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        # the frame the video gets: the run's 20 x 20 x 20 grid's render_frame, whatever it shows
        grid = PoseGrid(WORLD, 20, 20, 20)
        uniform = np.full(grid.shape, 1.0 / grid.size)
        assert status == 200 and frame.shape == render_frame(grid, uniform, uniform).shape
        assert len(first["sonar"]) == 8 and first["error_m"] is not None
        assert first["transform"] == belief_panel_transform(WORLD).to_dict()
        # without the token (or with a wrong one) nothing that drives the robot is done
        for token in (None, "", run.token[:-1] + ("A" if run.token[-1] != "A" else "B")):
            assert run.request("/stop", token=token, method="POST")[0] == 403
            assert run.request("/kidnap", {"x": 1.0, "y": 1.0}, token=token, method="POST")[0] == 403
        assert run.request("/kidnap", {"x": 0.3, "y": 4.5}, token=run.token, method="POST")[0] == 400
        assert run.request("/kidnap", {"y": 1.0}, token=run.token, method="POST")[0] == 400
        later = run.wait_state(lambda s: s["step"] > first["step"] + 10, "steps after the refused requests")
        assert later["kidnaps"] == [] and not later["finished"]
        # a kidnap with the token moves the simulated robot there
        status, _ = run.request("/kidnap", {"x": 3.5, "y": 1.2, "theta": 1.0}, token=run.token, method="POST")
        assert status == 202
        kidnapped = run.wait_state(lambda s: s["kidnaps"], "the kidnapping")["kidnaps"][0]
        status, body = run.request("/stop", token=run.token, method="POST")
        assert status == 200
        stop_step = body["step"]
        assert run.wait_exit() == 0
    finally:
        run.kill()
    log = read_log(out / "log.jsonl")
    assert not log.truncated and len(log.steps) <= stop_step + 1  # within a step of the request
    truth = log.steps[kidnapped["before_step"]].true_pose
    cell = WORLD.width / 20
    assert math.hypot(truth.x - 3.5, truth.y - 1.2) <= cell
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["stopped_by"] == STOPPED_FROM_PAGE and summary["steps"] == len(log.steps)
    assert summary["hand_kidnaps"] == [kidnapped] and summary["kidnap_update"] == kidnapped["update"]
    assert any(STOPPED_FROM_PAGE in line for line in run.stdout)
    assert not (out / "belief.mp4").exists()


def test_a_port_in_use_is_a_one_line_error(tmp_path, capsys):
    import socket

    from beliefbot.tools.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code = main(["run", "--steps", "5", "--serve", f"127.0.0.1:{port}", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and f"--serve 127.0.0.1:{port}: cannot listen" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


FINGERPRINT = """() => {
  const img = document.getElementById('frame');
  if (!img.complete || !img.naturalWidth) return null;
  const canvas = document.createElement('canvas');
  canvas.width = img.naturalWidth; canvas.height = img.naturalHeight;
  const ctx = canvas.getContext('2d');
  ctx.drawImage(img, 0, 0);
  const data = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
  let h = 0;
  for (let i = 0; i < data.length; i += 1) h = (h * 31 + data[i]) >>> 0;
  return `${img.dataset.version}:${h}`;
}"""


def page_px(page, x, y):
    """Where world point (x, y) [m] is drawn on the page, in CSS pixels: the frame's own pixel
    from render's transform, scaled by the image's displayed size."""
    col, row = belief_panel_transform(WORLD).to_px(np.array([[x, y]]))[0]
    left, top, width, height, natural_w, natural_h = page.evaluate(
        "(() => { const i = document.getElementById('frame'), r = i.getBoundingClientRect();"
        " return [r.left + i.clientLeft, r.top + i.clientTop, i.clientWidth, i.clientHeight,"
        " i.naturalWidth, i.naturalHeight]; })()")
    return left + col * width / natural_w, top + row * height / natural_h


def click_world(page, x, y):
    page.mouse.click(*page_px(page, x, y))


def test_the_live_page_in_a_browser_frames_kidnap_clicks_token_and_stop(tmp_path, browser, page, page_errors):
    out = tmp_path / "r"
    run = LiveRun(out, "--steps", "100000", "--no-kidnap", "--seed", "5")
    try:
        # narrower than the frame: the image is shown scaled, and clicks must be scaled back
        page.set_viewport_size({"width": 700, "height": 1000})
        page.goto(run.page_url)
        first = page.wait_for_function(f"({FINGERPRINT})()").json_value()
        second = page.wait_for_function(
            f"(first) => {{ const f = ({FINGERPRINT})(); return f !== null && f !== first && f; }}",
            arg=first).json_value()
        assert second.split(":")[1] != first.split(":")[1]  # two different pictures, not one re-sent
        assert page.evaluate("document.getElementById('frame').getBoundingClientRect().width") < 700
        assert len(page.locator("#sonar").inner_text().split()) == 8
        assert page.locator("#error").inner_text().endswith("deg")

        # a page opened without the token can neither stop nor kidnap
        other = browser.new_context().new_page()
        other.goto(run.base + "/")
        other.wait_for_function(f"({FINGERPRINT})() !== null")
        other.click("#stop")
        other.wait_for_function("document.getElementById('note').textContent.includes('token')")
        with other.expect_response("**/kidnap") as refused:
            click_world(other, 1.0, 1.0)
        assert refused.value.status == 403
        other.context.close()
        state = run.state()
        run.wait_state(lambda s: s["step"] > state["step"] + 5, "steps after the refused requests")
        assert run.state()["kidnaps"] == []

        # a click kidnaps the robot there; the next click sets its heading, facing it
        truth = run.state()["true_pose"]
        target = max([(1.0, 1.0), (3.5, 1.2), (4.2, 4.2), (1.5, 3.3)],
                     key=lambda p: math.hypot(p[0] - truth[0], p[1] - truth[1]))
        click_world(page, *target)
        kidnap = run.wait_state(lambda s: len(s["kidnaps"]) >= 1, "the click's kidnapping")["kidnaps"][0]
        click_world(page, target[0] + 0.6, target[1])
        turned = run.wait_state(lambda s: len(s["kidnaps"]) >= 2, "the heading click")["kidnaps"][1]
        # pixels are about 1.3 cm: the heading's direction to within a few of them over 0.6 m
        assert turned["pose"][:2] == kidnap["pose"][:2] and abs(turned["pose"][2]) < 0.05
        # a drag: one kidnapping to where it began, facing where it ended (here north)
        start, end = page_px(page, 2.0, 1.0), page_px(page, 2.0, 1.8)
        page.mouse.move(*start)
        page.mouse.down()
        page.mouse.move(*end, steps=5)
        page.mouse.up()
        dragged = run.wait_state(lambda s: len(s["kidnaps"]) >= 3, "the drag")["kidnaps"][2]
        np.testing.assert_allclose(dragged["pose"], [2.0, 1.0, math.pi / 2], atol=0.03)
        assert page_errors == []

        with page.expect_response("**/stop") as stopped:
            page.click("#stop")
        stop_step = stopped.value.json()["step"]
        assert run.wait_exit() == 0
    finally:
        run.kill()
    log = read_log(out / "log.jsonl")
    assert not log.truncated and len(log.steps) <= stop_step + 1
    cell = WORLD.width / 20
    landed = log.steps[kidnap["before_step"]].true_pose
    assert math.hypot(landed.x - target[0], landed.y - target[1]) <= cell
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["summary"]["stopped_by"] == STOPPED_FROM_PAGE
    assert "stopped from the live page" in (out / "report.html").read_text()
    assert int(cv2.VideoCapture(str(out / "belief.mp4")).get(cv2.CAP_PROP_FRAME_COUNT)) == len(metrics["updates"])
