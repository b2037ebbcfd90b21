"""A lost link is a gap, not the end: the reconnecting robot and `beliefbot run --reconnect`,
over real TCP and a real pty against the emulator."""

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from beliefbot.behaviors.brain import Brain
from beliefbot.behaviors.hooks import describe_gaps, update_record
from beliefbot.behaviors.runs import make_filter, replay
from beliefbot.localization import GaussianSensor, MotionModel
from beliefbot.maps import Pose, load_map
from beliefbot.robot import (ConnectionLost, GapRecord, LogHeader, LogWriter, ReconnectingRobot, ReconnectPolicy,
                             ReplayRobot, RobotError, StepRecord, open_robot, read_log)
from beliefbot.tools.cli import main

TUTORIAL = load_map("tutorial")
#: how long a test waits for a real process or thread at most; never a verdict on speed
PATIENCE_S = 240.0
FAST = dict(sip_period_s=0.05, sonar_period_s=0.01)


def emulator(host, **faults):
    """An emulator on TCP, served by a process of its own (tests/emulator_process.py), so that
    the run under test, its filter updates included, does not share this process with it."""
    from beliefbot.sim import SonarModel
    from beliefbot.sim.emulator import Faults
    return host.serve("tcp", seed=0, sonar=SonarModel.ideal(), start=Pose(1.0, 1.5, 0.3),
                      faults=Faults(**faults), **FAST)


def wait_for(predicate, what):
    deadline = time.monotonic() + PATIENCE_S
    while not predicate():
        assert time.monotonic() < deadline, f"waited {PATIENCE_S:g} s for {what}"
        time.sleep(0.05)


def log_steps(path: Path) -> int:
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines()[1:] if '"kind"' not in line)


# -- the policy --------------------------------------------------------------------------------

def test_the_default_schedule_is_a_few_attempts_over_about_half_a_minute():
    policy = ReconnectPolicy()
    waits = [policy.wait_before(k) for k in range(1, policy.attempts + 1)]
    assert waits == [1.0, 2.0, 4.0, 8.0, 10.0] and 20 <= sum(waits) <= 30
    with pytest.raises(RobotError, match="expected an integer >= 0 or None"):
        ReconnectPolicy(attempts=-1)


# -- the robot ---------------------------------------------------------------------------------

def test_a_lost_tcp_link_is_reopened_and_recorded_as_a_gap_with_the_robot_still(emulator_host):
    with emulator(emulator_host) as emu:
        url = f"{emu.url}?step_duration_s=0.1&robot=p3dx-front"
        with ReconnectingRobot(open_robot(url), lambda: open_robot(url), ReconnectPolicy(first_wait_s=0.05),
                               name=url) as robot:
            for _ in range(3):
                robot.step(0.3, 0.0)
            before, t_before = robot.odometry(), robot.time_s
            assert before.x > 0.005   # it moved: the frame after the gap is not this one
            emu.drop_connection()
            wait_for(lambda: emu.status().sessions_ended >= 1, "the emulator to end the session")
            robot.step(0.3, 0.2)
            status = emu.status()
            (gap,) = robot.gaps
            after_step = robot.odometry()
    assert gap.step == 3 and gap.odometry_before == before and gap.attempts == 1
    assert "cannot read from the robot" in gap.reason or "no SIP" in gap.reason
    # a new TCP session starts its odometry at (0, 0, 0); the settle step after it did not move
    assert math.hypot(gap.odometry_after.x, gap.odometry_after.y) < 1e-9
    assert math.hypot(after_step.x, after_step.y) < 0.01
    assert status.velocity == (0.0, 0.0) and status.target == (0.0, 0.0)   # left standing
    assert robot.time_s >= t_before + gap.duration_s - 1e-9 > t_before      # the run's clock goes on
    # the most it can have moved unseen: its command held for at most the step and the watchdog
    moving_s = min(gap.duration_s, 0.1 + ReconnectPolicy().watchdog_s)
    assert gap.max_motion == pytest.approx((0.3 * moving_s, 0.2 * moving_s))


def test_a_robot_that_never_comes_back_ends_with_the_original_error_after_the_attempts(caplog, emulator_host):
    emu = emulator(emulator_host).start()
    url = f"{emu.url}?step_duration_s=0.1&robot=p3dx-front"
    robot = ReconnectingRobot(open_robot(url), lambda: open_robot(url),
                              ReconnectPolicy(attempts=3, first_wait_s=0.01), name=url)
    with robot:
        robot.step(0.0, 0.0)
        emu.stop()   # the listener goes too: every attempt is refused
        with pytest.raises(ConnectionLost, match="cannot read from the robot.*gave up after 3 reconnection "
                                                 "attempts|no SIP.*gave up after 3"):
            robot.step(0.2, 0.0)
    assert caplog.text.count("reconnection attempt") >= 3 and robot.gaps == ()


# -- the brain over a gap -------------------------------------------------------------------

def test_the_brain_moves_the_belief_across_a_gap_without_the_frame_jump(tmp_path, rng):
    """A hand-made log with a gap whose odometry frame restarts: the brain's filter matches a
    filter driven by hand through the motions before, across and after the gap."""
    from beliefbot.maps import PIONEER_3DX
    path = tmp_path / "log.jsonl"
    header = LogHeader(robot="tcp://x", map_name=TUTORIAL.name, map_hash=TUTORIAL.content_hash,
                       geometry=PIONEER_3DX, step_duration_s=0.5, seed=0)
    odometry = [Pose(0, 0, 0), Pose(0.1, 0, 0.05), Pose(0.2, 0.01, 0.1),   # before the gap
                Pose(0.0, 0.0, 0.0), Pose(0.1, 0.0, -0.05)]                 # a fresh frame after it
    readings = [rng.uniform(0.3, 3.0, 8) for _ in odometry]
    gap = GapRecord(step=3, t=1.6, duration_s=4.0, reason="lost", odometry_before=odometry[2],
                    odometry_after=Pose(0, 0, 0), max_motion=(0.4, 0.3), attempts=1)
    with LogWriter(path, header) as w:
        for k, (odom, sonar) in enumerate(zip(odometry, readings)):
            if k == 3:
                w.write_gap(gap)
            w.write_step(StepRecord(t=0.5 * k, command=(0.2, 0.1), odometry=odom, sonar=sonar, stalled=False,
                                    true_pose=None))
    motion, sensor = MotionModel(), GaussianSensor(0.5)
    live = make_filter(TUTORIAL, (20, 20, 20), sensor, motion, PIONEER_3DX)
    brain = Brain(ReplayRobot(path, map=TUTORIAL), live, behavior=None, update_every=4)
    updates = brain.run(4)
    assert [u.step for u in updates] == [1, 5] and updates[1].gaps == (gap,) and brain.gaps == [gap]

    ref = make_filter(TUTORIAL, (20, 20, 20), sensor, motion, PIONEER_3DX)
    ref.correct(readings[0])
    ref.predict(odometry[2].relative_to(odometry[0]))
    ref.predict_gap((0.4, 0.3))
    ref.predict(odometry[4].relative_to(Pose(0, 0, 0)))
    ref.correct(readings[4])
    np.testing.assert_array_equal(live.belief, ref.belief)
    assert updates[1].delta == odometry[4]   # the motion since the gap's first pose, not the jump


# -- the command ----------------------------------------------------------------------------

def run_args(url, out, *extra):
    return ["run", "--robot", f"{url}?step_duration_s=0.1", "--world", "tutorial", "--steps", "60",
            "--update-every", "5", "--no-video", "--out", str(out), "--reconnect-wait", "0.05", *extra]


def replayed_records(log_path):
    """metrics.json's "updates" as a replay of the log computes them."""
    return [json.loads(json.dumps(update_record(u))) for u in replay(log_path).updates]


@pytest.mark.parametrize("kind", ["grid", "mcl"])
def test_a_run_over_tcp_survives_a_dropped_link_and_replays_to_its_live_estimates(tmp_path, capsys, kind, emulator_host):
    out = tmp_path / "run"
    with emulator(emulator_host) as emu:
        # one drop once the run has taken a few steps, whatever the machine's speed
        dropper = threading.Thread(target=lambda: (wait_for(lambda: log_steps(out / "log.jsonl") >= 8, "steps"),
                                                   emu.drop_connection()), daemon=True)
        dropper.start()
        assert main(run_args(emu.url, out, "--filter", kind)) == 0
        dropper.join(PATIENCE_S)
        status = emu.status()
    printed = capsys.readouterr().out
    log = read_log(out / "log.jsonl")
    # the settle step and the 60 asked for; the drop made one gap (a machine so loaded that the
    # driver heard no SIP for its timeout makes another, which the run survives the same way)
    assert len(log.steps) == 61 and len(log.gaps) >= 1
    assert describe_gaps(log.gaps) in printed
    metrics = json.loads((out / "metrics.json").read_text())
    summary = metrics["summary"]
    assert summary["completed"] and summary["steps"] == 61
    assert [g["step"] for g in summary["gaps"]] == [g.step for g in log.gaps]
    assert sum(u["gaps"] for u in metrics["updates"]) == len(log.gaps)
    assert not status.motors_enabled   # the run closed the robot it reopened
    assert replay(out / "log.jsonl").gaps == log.gaps
    # exactly: the replay takes the gap as the live run did
    assert replayed_records(out / "log.jsonl") == metrics["updates"]
    assert main(["replay", str(out / "log.jsonl")]) == 0
    assert describe_gaps(log.gaps) in capsys.readouterr().out


def test_reconnect_0_is_todays_behaviour_one_clear_error_and_whole_outputs(tmp_path, capsys, emulator_host):
    out = tmp_path / "run"
    # the fault as a user sets it: 3 s after OPEN, within the run's 60 steps of 0.1 s at least
    with emulator(emulator_host, drop_connection_after_s=3.0, drop_connection_count=1) as emu:
        assert main(run_args(emu.url, out, "--reconnect", "0")) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("beliefbot: error: ") and ("cannot read from the robot" in last or "no SIP" in last)
    assert "Traceback" not in err and "gave up after" not in err
    log = read_log(out / "log.jsonl")
    assert 1 <= len(log.steps) < 61 and log.gaps == []
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert not summary["completed"] and "ConnectionLost" in summary["stopped_by"]


def test_a_robot_that_never_comes_back_ends_after_the_attempts_with_every_output_written(tmp_path, capsys, emulator_host):
    import cv2
    out = tmp_path / "run"
    emu = emulator(emulator_host).start()
    # the emulator goes away for good once the run has taken a few steps
    stopper = threading.Thread(target=lambda: (wait_for(lambda: log_steps(out / "log.jsonl") >= 8, "steps"),
                                               emu.stop()), daemon=True)
    stopper.start()
    args = [a for a in run_args(emu.url, out, "--reconnect", "2") if a != "--no-video"]
    try:
        assert main(args) == 2
    finally:
        stopper.join(PATIENCE_S)
        emu.stop()
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("beliefbot: error: ") and "gave up after 2 reconnection attempts" in last
    assert "Traceback" not in err
    log = read_log(out / "log.jsonl")
    assert 8 <= len(log.steps) < 61 and not log.truncated
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert not summary["completed"] and "gave up after 2" in summary["stopped_by"]
    video = cv2.VideoCapture(str(out / "belief.mp4"))
    assert video.isOpened() and video.read()[0]   # the frames so far
    assert (out / "belief.png").exists()


def start_pty_emulator(link: Path, seed: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "beliefbot.tools.cli", "emulate", "--link", str(link),
                             "--seed", str(seed), "--robot-type", "p3dx-front"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()   # printed once the pty and its link are there
    assert f"serial://{link}" in line, line
    return proc


def test_a_run_over_a_pty_reconnects_to_an_emulator_killed_and_restarted_on_the_same_path(tmp_path):
    link, out = tmp_path / "robot", tmp_path / "run"
    first = start_pty_emulator(link, seed=1)
    second = None
    run = subprocess.Popen([sys.executable, "-m", "beliefbot.tools.cli", "run", "--robot",
                            f"serial://{link}?step_duration_s=0.1&robot=p3dx-front", "--world", "tutorial", "--steps", "40",
                            "--no-video", "--out", str(out), "--reconnect", "40", "--reconnect-wait", "0.2"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: log_steps(out / "log.jsonl") >= 5 or run.poll() is not None, "the run's first steps")
        first.send_signal(signal.SIGKILL)   # gone without a word: the pty's master closes
        first.wait(PATIENCE_S)
        second = start_pty_emulator(link, seed=2)
        stdout, stderr = run.communicate(timeout=PATIENCE_S)
    finally:
        for proc in (run, first, second):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert run.returncode == 0, stderr
    assert "reconnection attempt 1 of 40" in stderr and "reconnected after" in stderr
    log = read_log(out / "log.jsonl")
    assert len(log.steps) == 41 and len(log.gaps) >= 1 and describe_gaps(log.gaps) in stdout
    assert any(g.step >= 5 for g in log.gaps)   # the kill came after the fifth step
    assert replayed_records(out / "log.jsonl") == json.loads((out / "metrics.json").read_text())["updates"]


# -- the emulator's knobs these tests use --------------------------------------------------

def test_a_pty_link_path_follows_the_latest_emulator_and_goes_with_it(tmp_path):
    from beliefbot.sim.emulator import PtyLink
    path = tmp_path / "robot"
    first = PtyLink(path)
    assert path.resolve() == Path(first.path).resolve() and first.url == f"serial://{path}"
    second = PtyLink(path)   # a restarted emulator takes the path over
    assert path.resolve() == Path(second.path).resolve() != Path(first.path).resolve()
    first.close()
    assert path.resolve() == Path(second.path).resolve()   # the first leaves the second's link alone
    second.close()
    assert not path.is_symlink()


def test_drop_connection_count_is_checked():
    from beliefbot.sim.emulator import EmulatorError, Faults
    with pytest.raises(EmulatorError, match="drop_connection_count=-1: expected an integer >= 0"):
        Faults(drop_connection_count=-1)
