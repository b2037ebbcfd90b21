"""A run on a Pioneer: the type its SYNC2 names, the brain built before the robot is opened,
and a replay's grid chosen as a run's. Over a real pty and TCP against the emulator."""

import json
import logging

import pytest

from beliefbot.maps import robot_type
from beliefbot.robot import read_log
from beliefbot.sim import SonarModel
from beliefbot.sim.emulator import PtyLink, TcpLink, serve
from beliefbot.tools.cli import main


def emulated(link, robot="p3dx"):
    from beliefbot.maps import Pose, load_map

    return serve(load_map("tutorial"), link=link, seed=0, sonar=SonarModel.ideal(), start=Pose(1.0, 1.5, 0.3),
                 robot=robot, sip_period_s=0.05, sonar_period_s=0.01)


@pytest.mark.parametrize("make_link", [PtyLink, lambda: TcpLink("127.0.0.1", 0)], ids=["pty", "tcp"])
def test_a_pioneer_run_without_a_type_hears_the_ring_its_sync2_names(make_link, tmp_path, capsys):
    with emulated(make_link()) as emulator:
        out = tmp_path / "run"
        assert main(["run", "--robot", f"{emulator.url}?step_duration_s=0.2", "--world", "tutorial",
                     "--steps", "4", "--update-every", "2", "--no-video", "--out", str(out)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "robot type p3dx (named by the robot's SYNC2: " in first and "the filter hears 16 sonars" in first
    log = read_log(out / "log.jsonl")
    assert log.header.geometry.same_as(robot_type("p3dx").geometry)
    assert all(len(step.sonar) == 16 for step in log.steps)


def test_a_type_given_is_what_the_filter_hears_and_the_first_line_says_so(tmp_path, capsys):
    with emulated(PtyLink(), robot="p3dx") as emulator:
        out = tmp_path / "run"
        assert main(["run", "--robot", f"{emulator.url}?step_duration_s=0.2", "--robot-type", "p3dx-front",
                     "--world", "tutorial", "--steps", "2", "--update-every", "2", "--no-video",
                     "--out", str(out)]) == 0
    assert "robot type p3dx-front (--robot-type): the filter hears 8 sonars" in capsys.readouterr().out
    assert all(len(step.sonar) == 8 for step in read_log(out / "log.jsonl").steps)


def test_a_simulated_run_keeps_the_labs_front_ring(tmp_path, capsys):
    assert main(["run", "--steps", "2", "--update-every", "2", "--grid", "8", "--no-video",
                 "--out", str(tmp_path / "sim")]) == 0
    assert "robot type p3dx-front (the lab's default): the filter hears 8 sonars" in capsys.readouterr().out


def test_the_robot_is_opened_only_once_the_filter_is_built(tmp_path, monkeypatch):
    """The order of two real events: the table built (a spy around the real builder) and the
    emulator's OPEN (its own log line); and at the table's building the robot was not open."""
    import beliefbot.localization.filter as filter_module
    from beliefbot.behaviors.runs import RunConfig, run

    events: list[str] = []
    seen: list = []

    class Opened(logging.Handler):
        def emit(self, record):
            if record.getMessage() == "emulator: opened":
                events.append("robot opened")

    build = filter_module.expected_range_bins

    def spy(*args, **kwargs):
        seen.append(emulator.status())
        table = build(*args, **kwargs)
        events.append("table built")
        return table

    handler = Opened()
    emulator_log = logging.getLogger("beliefbot.sim.emulator")
    emulator_log.addHandler(handler)
    old_level = emulator_log.level
    emulator_log.setLevel(logging.INFO)
    monkeypatch.setattr(filter_module, "expected_range_bins", spy)
    try:
        with emulated(PtyLink()) as emulator:
            run(RunConfig(robot=f"{emulator.url}?step_duration_s=0.2", world="tutorial", steps=2, update_every=2,
                          video=False, progress=False, grid=(10, 10, 8)), tmp_path)
    finally:
        emulator_log.removeHandler(handler)
        emulator_log.setLevel(old_level)
    assert events == ["table built", "robot opened"]
    status, = seen
    assert status.state != "open" and not status.motors_enabled and status.sips_sent == 0


def test_a_replay_of_a_log_without_a_grid_picks_the_grid_a_run_would(tmp_path, capsys):
    """A header that names no grid, on a map larger than the lab's rooms: the replay's grid is
    the run's (cells of about 10 cm), and its first line says the grid and the memory."""
    from beliefbot.behaviors.runs import plan, plan_replay, RunConfig
    from beliefbot.localization.grid import default_shape
    from beliefbot.maps import load_map

    world_file = tmp_path / "hall.toml"
    world_file.write_text('size = [9.0, 7.0]\nstart = [1.0, 1.0, 0.0]\nboxes = [[4.0, 2.0, 5.0, 5.0]]\n')
    out = tmp_path / "run"
    assert main(["run", "--robot", f"sim:{world_file}", "--steps", "2", "--update-every", "2", "--grid", "9x7x8",
                 "--no-video", "--out", str(out)]) == 0
    lines = (out / "log.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    del header["grid"]
    (out / "log.jsonl").write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    world = load_map(world_file)
    want = plan(RunConfig(robot=f"sim:{world_file}")).config.grid
    assert want == default_shape(world) == (90, 70, 72)      # 10 cm, 5 degrees: not the lab's 20
    assert plan_replay(out / "log.jsonl").settings.grid == want
    capsys.readouterr()
    assert main(["replay", str(out / "log.jsonl")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("hall: grid 90x70x72 (0.5 M cells of 10.0 x 10.0 cm, 5.0 deg), filter memory ")
    assert "MB, the replay about " in first and first.endswith("MB, 8 sonars")
