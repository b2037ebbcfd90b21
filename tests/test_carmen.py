import gzip
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from beliefbot.maps import PIONEER_3DX, Pose, load_map, robot_type
from beliefbot.robot import read_log
from beliefbot.robot.carmen import interpolate_poses, read_carmen
from beliefbot.robot.errors import ForeignLogError
from beliefbot.robot.imports import LaserScan, check_ring_visible, pseudo_sonar
from beliefbot.tools.cli import main
from beliefbot.tools.cmd_import import import_carmen

INTEL = Path("/work/shared/data/carmen/intel-corrected.log.gz")
DEG = math.pi / 180
BEARINGS = (np.arange(180) - 90) * DEG          # FLASER's 180 beams, -90 to +89 degrees


def wall_ranges(distance_m: float, laser_x_m: float = 0.0) -> np.ndarray:
    """A laser at (laser_x, 0) facing +x before the wall x = distance: ranges (180,) [m], inf where
    a beam runs parallel to the wall or away from it."""
    gap = distance_m - laser_x_m
    with np.errstate(divide="ignore"):
        r = gap / np.cos(BEARINGS)
    return np.where(np.cos(BEARINGS) > 1e-9, r, np.inf)


def scan(ranges, laser_x_m: float = 0.0) -> LaserScan:
    return LaserScan(bearings=BEARINGS, ranges=np.asarray(ranges, dtype=float), resolution_rad=DEG,
                     robot_from_laser=Pose(laser_x_m, 0.0, 0.0))


# -- pseudo-sonars ---------------------------------------------------------------------------

def test_axis_reading_is_measured_from_the_sonar_mounting():
    # sonar 4 of the front ring: at (0.166, -0.027) m, heading -10 deg. Its axis meets the wall
    # x = 2 m at (2 - 0.166) / cos(10 deg) = 1.8623 m. The laser beam whose 1-degree wedge holds
    # that point is the -10 deg one, its return at (2, -0.35265); its distance along the axis is
    # 1.834 cos 10 + 0.32565 sin 10 = 1.8627 m (by hand)
    reading = pseudo_sonar(scan(wall_ranges(2.0)), PIONEER_3DX)
    assert reading[4] == pytest.approx(1.8627, abs=2e-4)
    # every front sonar reads where its axis meets the wall, to within the laser's sampling:
    # the return is off the axis by at most half its wedge (r x 1 deg / 2), which at incidence
    # angle a moves the reading by at most that times tan(a)
    mounts = PIONEER_3DX.sonar_array()
    facing = np.cos(mounts[:, 2]) > 0.5
    incidence = np.abs(mounts[facing, 2])
    exact = (2.0 - mounts[facing, 0]) / np.cos(incidence)
    bound = exact * DEG / 2 * np.tan(incidence) + 1e-6
    assert (np.abs(reading[facing] - exact) <= bound).all()
    assert np.abs(reading[facing] - exact).max() > 1e-3      # the bound is not idle at 50 deg
    # the side sonars (+-90 deg) run parallel to the wall: no return, max range
    np.testing.assert_array_equal(reading[[0, 7]], [5.0, 5.0])


def test_a_laser_ahead_of_the_centre_gives_the_same_readings():
    # the same wall seen by a laser mounted 0.1 m ahead: readings are still distances from each
    # sonar's mounting to the wall, within the sampling bound; the laser's own ranges are not
    ahead = pseudo_sonar(scan(wall_ranges(2.0, laser_x_m=0.1), laser_x_m=0.1), PIONEER_3DX)
    mounts = PIONEER_3DX.sonar_array()[1:7]
    exact = (2.0 - mounts[:, 0]) / np.cos(mounts[:, 2])
    bound = exact * DEG / 2 * np.tan(np.abs(mounts[:, 2])) + 1e-6
    assert (np.abs(ahead[1:7] - exact) <= bound).all()
    assert ahead[3] == pytest.approx((2.0 - 0.166) / math.cos(10 * DEG), abs=3e-3)   # not 1.9 - 0.166


def test_cone_reads_the_nearest_return_within_it():
    # a 30-degree cone around -10 deg holds the wall's nearest point to the sonar, (2, -0.027):
    # the nearest return is the -1 deg beam's, (2, -0.0349), at hypot(1.834, 0.0079) = 1.83402 m
    reading = pseudo_sonar(scan(wall_ranges(2.0)), PIONEER_3DX, beam_width_rad=30 * DEG)
    assert reading[4] == pytest.approx(1.83402, abs=1e-4)
    # a narrow cone (2 deg) reads close to the axis value again
    narrow = pseudo_sonar(scan(wall_ranges(2.0)), PIONEER_3DX, beam_width_rad=2 * DEG)
    assert narrow[4] == pytest.approx(1.8623, abs=3e-3)


def test_a_cone_never_reads_farther_than_its_axis(rng):
    # the return on the axis lies in any cone around it, and its distance exceeds its distance
    # along the axis only by the second order of its offset (under 0.1 mm here)
    for _ in range(20):
        ranges = rng.uniform(0.3, 6.0, size=180)
        ranges[rng.random(180) < 0.1] = np.inf
        axis = pseudo_sonar(scan(ranges), PIONEER_3DX)
        cone = pseudo_sonar(scan(ranges), PIONEER_3DX, beam_width_rad=30 * DEG)
        assert (cone <= axis + 1e-4).all()
        assert (cone < axis - 0.05).any()


def test_readings_are_clipped_to_the_ring_range():
    none = pseudo_sonar(scan(np.full(180, np.inf)), PIONEER_3DX)
    np.testing.assert_array_equal(none, np.full(8, PIONEER_3DX.max_range))
    far = pseudo_sonar(scan(wall_ranges(9.0)), PIONEER_3DX)
    assert (far[1:7] == PIONEER_3DX.max_range).all()
    close = pseudo_sonar(scan(wall_ranges(0.2)), PIONEER_3DX)
    assert close[3] == PIONEER_3DX.min_range and close[4] == PIONEER_3DX.min_range   # 0.034 m ahead


def test_a_ring_the_laser_cannot_see_is_refused():
    check_ring_visible(scan(np.ones(180)), PIONEER_3DX, "p3dx-front")   # the front ring: seen
    with pytest.raises(ForeignLogError, match=r"ring 'p3dx': sonar 8 \(heading -90 deg\) is seen from the laser at "
                                              r"-123.6 deg at 0.1 m, outside .* \(-90.5 to 89.5 deg\)"):
        check_ring_visible(scan(np.ones(180)), robot_type("p3dx").geometry, "p3dx")


# -- the reader ------------------------------------------------------------------------------

def flaser(ranges, pose, t: float) -> str:
    x, y, th = pose
    return (f"FLASER 180 {' '.join(f'{r:.4f}' for r in ranges)} {x} {y} {th} {x} {y} {th} "
            f"{t} testhost {t}")


def odom(x, y, th, t) -> str:
    return f"ODOM {x} {y} {th} 0 0 0 {t} testhost {t}"


def write_log(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(["# a hand-written CARMEN log", "PARAM robot_frontlaser_offset 0.0 nohost 0",
                               *lines]) + "\n")
    return path


def test_odometry_is_sorted_and_interpolated_at_each_scan(tmp_path):
    wall = np.minimum(wall_ranges(2.0), 50.0)
    path = write_log(tmp_path / "hand.log", [
        odom(0, 0, 0, 0.0),
        odom(1.0, 0, 0, 2.0),              # out of time order: written before t = 1
        odom(0.5, 0, 0, 1.0),
        flaser(wall, (0.1, 0.2, 0.3), 1.5),
        odom(1.0, 1.0, 3.0, 3.0),
        odom(1.0, 1.2, -3.0, 4.0),         # the heading crosses +-pi
        flaser(wall, (0.4, 0.5, 0.6), 3.5),
    ])
    carmen = read_carmen(path)
    assert [s.t for s in carmen.scans] == [1.5, 3.5]
    np.testing.assert_array_equal(carmen.odometry_t, [0.0, 1.0, 2.0, 3.0, 4.0])
    steps = list(carmen.steps())
    # t 1.5: half way between (0.5, 0, 0) at 1 s and (1, 0, 0) at 2 s
    assert steps[0].odometry.to_list() == pytest.approx([0.75, 0.0, 0.0])
    # t 3.5: half way from (1, 1, 3.0) to (1, 1.2, -3.0), turning the short way through pi
    assert steps[1].odometry.x == pytest.approx(1.0) and steps[1].odometry.y == pytest.approx(1.1)
    assert abs(math.remainder(steps[1].odometry.theta - math.pi, 2 * math.pi)) < 1e-9
    assert steps[1].true_pose.to_list() == pytest.approx([0.4, 0.5, 0.6])
    # command: the odometry's mean velocity over the 2 s between the scans
    moved = steps[1].odometry.relative_to(steps[0].odometry)
    assert steps[1].command == pytest.approx((moved.x / 2.0, moved.theta / 2.0))
    assert steps[0].command == (0.0, 0.0)


def test_reanchoring_after_a_scan_is_undone(tmp_path):
    # the corrector restarts ODOM from the corrected pose (1.2, 0.1, 0.1) after the scan at t 1,
    # in a line with a non-time timestamp; the robot then drives 1 m straight on. Raw odometry
    # went (0,0,0) -> (1,0,0) -> 1 m further on heading 0: (2, 0, 0) at t 2
    wall = np.minimum(wall_ranges(2.0), 50.0)
    c, s = math.cos(0.1), math.sin(0.1)
    path = write_log(tmp_path / "anchored.log", [
        odom(0, 0, 0, 0.0),
        odom(1.0, 0, 0, 1.0),
        flaser(wall, (1.2, 0.1, 0.1), 1.0),
        odom(1.2, 0.1, 0.1, 1.08499e-42),
        "NEFF 15",
        odom(1.2 + c, 0.1 + s, 0.1, 2.0),
        flaser(wall, (2.3, 0.2, 0.1), 2.0),
    ])
    carmen = read_carmen(path)
    assert carmen.n_odom_lines == 4 and carmen.n_reanchors == 1
    steps = list(carmen.steps())
    assert steps[0].odometry.to_list() == pytest.approx([1.0, 0.0, 0.0])
    assert steps[1].odometry.to_list() == pytest.approx([2.0, 0.0, 0.0])


def test_robotlaser1_lines_give_both_poses(tmp_path):
    # 5 beams from -0.2 rad, 0.1 apart, max range 8 m (a reading of 8 is no return), no
    # remissions; the laser sits 0.2 m ahead of the robot at (1, 2, pi/2)
    line = ("ROBOTLASER1 0 -0.2 0.4 0.1 8.0 0.01 0 5 1.0 2.0 3.0 8.0 2.5 0 "
            "1.0 2.2 1.5707963 1.0 2.0 1.5707963 0.3 0.1 0.5 0.2 0.1 7.5 h 7.5")
    path = write_log(tmp_path / "robotlaser.log", [odom(0, 0, 0, 7.0), line, odom(0.1, 0, 0, 8.0)])
    (only,) = read_carmen(path).scans
    assert only.t == 7.5
    assert only.robot_pose.to_list() == pytest.approx([1.0, 2.0, math.pi / 2])
    assert only.scan.robot_from_laser.to_list() == pytest.approx([0.2, 0.0, 0.0], abs=1e-6)
    np.testing.assert_allclose(only.scan.bearings, [-0.2, -0.1, 0.0, 0.1, 0.2])
    np.testing.assert_array_equal(only.scan.ranges, [1.0, 2.0, 3.0, np.inf, 2.5])


@pytest.mark.parametrize("line, message", [
    ("ODOM 1 2 3", r"bad\.log:4: 4 fields; expected ODOM x y theta"),
    ("ODOM 1 2 x 0 0 0 5.0 h 5.0", r"bad\.log:4: field 'theta' is 'x'; expected a number"),
    ("FLASER 180 1 2 3", r"bad\.log:4: 5 fields; expected FLASER n=180 r1"),
    ("FLASER many 1 2", r"bad\.log:4: beam count 'many'; expected an integer"),
])
def test_malformed_lines_name_file_line_and_form(tmp_path, line, message):
    path = write_log(tmp_path / "bad.log", [odom(0, 0, 0, 0.0), line])
    with pytest.raises(ForeignLogError, match=message):
        read_carmen(path)


def test_interpolation_matches_a_hand_computed_turn():
    t = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, math.radians(170)], [1.0, 0.0, math.radians(-170)]])
    at = interpolate_poses(t, poses, np.array([0.25, 2.0]))
    assert math.degrees(at[0, 2]) == pytest.approx(175.0)      # 170 + 20/4, the short way
    assert at[1].tolist() == pytest.approx([1.0, 0.0, math.radians(-170)])   # clamped at the end


# -- the real Intel log ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def intel(tmp_path_factory):
    if not INTEL.is_file():
        pytest.skip(f"{INTEL} is not here")
    out = tmp_path_factory.mktemp("intel") / "imported"
    done = import_carmen(INTEL, out)
    return done, read_carmen(INTEL)


def test_intel_line_counts_match_its_readme(intel):
    done, carmen = intel
    assert done.n_steps == len(carmen.scans) == 910
    assert carmen.n_odom_lines == 14541
    with gzip.open(INTEL, "rt") as f:
        assert sum(1 for line in f if line.startswith("FLASER ")) == 910


def test_intel_log_times_and_odometry(intel):
    done, carmen = intel
    log = read_log(done.log_path)
    assert len(log.steps) == 910 and log.header.geometry.same_as(PIONEER_3DX)
    assert "sensor_model" not in log.header.extra and "grid" not in log.header.extra
    t = np.array([s.t for s in log.steps])
    assert (np.diff(t) >= 0).all() and (np.diff(carmen.odometry_t) >= 0).all()
    # raw odometry travels about the corrected path's length, but drifts from it
    odo = np.array([s.odometry.to_list() for s in log.steps])
    true = np.array([s.true_pose.to_list() for s in log.steps])
    odo_path = np.hypot(*np.diff(odo[:, :2], axis=0).T).sum()
    true_path = np.hypot(*np.diff(true[:, :2], axis=0).T).sum()
    assert odo_path == pytest.approx(true_path, rel=0.05)
    assert np.hypot(*(odo[-1, :2] - true[-1, :2])) > 1.0
    sonar = np.array([s.sonar for s in log.steps])
    assert sonar.shape == (910, 8) and sonar.min() >= 0.1 and sonar.max() <= 5.0


def test_intel_corrected_poses_lie_on_free_cells_of_the_built_map(intel):
    done, _ = intel
    world = load_map(done.map_path)
    log = read_log(done.log_path)
    assert log.header.map_hash == world.content_hash and log.header.map_name == done.map_path.name
    xy = np.array([[s.true_pose.x, s.true_pose.y] for s in log.steps])
    assert not world.inside_boxes(xy).any()


def test_the_intel_readings_choose_the_default_s_start_without_our_simulator_s_biases(intel):
    # the default weighs the calibrated mixture (biases from our simulator) against the same
    # without biases; a laser measures ranges without them, and its readings say so
    from beliefbot.behaviors.runs import default_sensor
    from beliefbot.localization.mcl import MclConfig, ParticleFilter
    done, _ = intel
    log = read_log(done.log_path)
    geometry = log.header.geometry
    pf = ParticleFilter(load_map(done.map_path), geometry, rng=np.random.default_rng(0),
                        sensor=default_sensor(geometry), config=MclConfig())
    rng = np.random.default_rng(1)
    first = log.steps[0].true_pose
    n = pf.n
    pf.set_particles(first.x + rng.normal(0, 0.05, n), first.y + rng.normal(0, 0.05, n),
                     first.theta + rng.normal(0, 0.03, n), np.ones(n))
    odom = None
    for step in log.steps[:40]:
        if odom is not None:
            pf.predict(step.odometry.relative_to(odom))
        pf.correct(step.sonar)
        odom = step.odometry
    assert pf.learner.learnt >= 20 and pf.learner.chosen == 1
    assert pf.learner.log_evidence[0] < -10  # the biased start: odds below 1 in 20,000


def test_intel_prefix_replays_with_no_other_option(intel, tmp_path, capsys):
    done, _ = intel
    # the first 12 steps beside the map: replay finds the map by the header's name
    lines = done.log_path.read_text().splitlines()[:13]
    (tmp_path / "log.jsonl").write_text("\n".join(lines) + "\n")
    for suffix in (".yaml", ".pgm"):
        shutil.copy(done.map_path.with_suffix(suffix), tmp_path)
    assert main(["replay", str(tmp_path / "log.jsonl"), "--grid", "24x24x8", "--sensor-model", "beam"]) == 0
    out = capsys.readouterr().out
    assert out.count("update ") == 12 and "12 updates" in out


# -- the command line ------------------------------------------------------------------------

def cli_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("beliefbot: error: ")
    return err


def test_cli_imports_a_hand_written_log(tmp_path, capsys):
    wall = np.minimum(wall_ranges(2.0), 50.0)
    # five scans of a wall 2 m ahead: a cell is free (p < 0.196) once four beams crossed it
    lines = [odom(0.1 * k, 0, 0, 2.0 * k) for k in range(5)]
    lines += [flaser(wall, (0, 0, 0), 2.0 * k + 1) for k in range(5)]
    source = write_log(tmp_path / "tiny.log", lines)
    out = tmp_path / "out"
    assert main(["import", "carmen", str(source), "--out", str(out), "--beam-width", "30"]) == 0
    assert "imported 5 scans" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["log.jsonl", "tiny.pgm", "tiny.yaml"]
    header = json.loads((out / "log.jsonl").read_text().splitlines()[0])
    assert header["map"]["name"] == "tiny.yaml" and header["import"]["beam_width_deg"] == 30.0
    log = read_log(out / "log.jsonl")
    assert log.steps[0].sonar[4] == pytest.approx(1.83402, abs=1e-4)    # the cone's nearest return
    assert log.steps[1].odometry.x == pytest.approx(0.15)      # t 3: half way from 0.1 to 0.2
    assert log.steps[1].true_pose == Pose(0, 0, 0)
    assert not load_map(out / "tiny.yaml").inside_boxes(np.array([[0.5, 0.0], [1.5, 0.3]])).any()


def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, capsys):
    wall = np.minimum(wall_ranges(2.0), 50.0)
    good = write_log(tmp_path / "good.log", [odom(0, 0, 0, 0.0), flaser(wall, (0, 0, 0), 1.0)])
    out = tmp_path / "out"
    assert "no such CARMEN log" in cli_error(capsys, ["import", "carmen", str(tmp_path / "nope.log"),
                                                      "--out", str(out)])
    bad = write_log(tmp_path / "bad.log", [odom(0, 0, 0, 0.0), "FLASER 180 1 2"])
    assert "bad.log:4:" in cli_error(capsys, ["import", "carmen", str(bad), "--out", str(out)])
    empty = write_log(tmp_path / "empty.log", [])
    assert "no FLASER or ROBOTLASER1 lines" in cli_error(capsys, ["import", "carmen", str(empty), "--out", str(out)])
    assert "unknown robot type 'p9zz'" in cli_error(capsys, ["import", "carmen", str(good), "--out", str(out),
                                                             "--ring", "p9zz"])
    assert "sonar 8" in cli_error(capsys, ["import", "carmen", str(good), "--out", str(out), "--ring", "p3dx"])
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert "not an empty folder" in cli_error(capsys, ["import", "carmen", str(good), "--out", str(out)])
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]
    with pytest.raises(SystemExit) as exit_:
        main(["import", "carmen", str(good), "--out", str(out), "--beam-width", "-3"])
    assert exit_.value.code == 2 and "expected a cone width" in capsys.readouterr().err
