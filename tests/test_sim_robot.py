import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from raycast_reference import cast

from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry
from beliefbot.robot import NotSupported, RobotURLError, open_robot
from beliefbot.sim import DriveModel, OdometryModel, PioneerSim, SimError, SimRobot, SonarModel
from beliefbot.sim.robot import DEFAULT_STEP_S, open_sim_url, valid_params
from test_sim_pioneer import connected_clients

HALL = Map(name="hall", bounds=(0.0, 0.0, 12.0, 12.0), start=Pose(6.0, 6.0, 0.0))


def arc(forward, rotate, duration):
    """The motion of constant (forward, rotate) for ``duration``, in the robot's own frame."""
    theta = rotate * duration
    if abs(rotate) < 1e-12:
        return Pose(forward * duration, 0.0, 0.0)
    r = forward / rotate
    return Pose(r * math.sin(theta), r * (1 - math.cos(theta)), theta)


@pytest.mark.parametrize("forward, rotate", [
    (0.3, 0.0), (-0.2, 0.0), (0.0, 1.0), (0.0, -math.pi), (0.3, 0.6), (0.5, -1.5), (0.1, 2.0),
])
def test_a_step_moves_the_true_pose_by_the_command(forward, rotate):
    with SimRobot(HALL, sonar=SonarModel.ideal()) as robot:
        before = robot.true_pose()
        robot.step(forward, rotate)
        moved = robot.true_pose().relative_to(before)
    want = arc(forward, rotate, DEFAULT_STEP_S)
    length = abs(forward) * DEFAULT_STEP_S
    assert math.hypot(moved.x - want.x, moved.y - want.y) <= 0.02 * length + 1e-9
    assert abs(moved.theta - want.theta) <= 0.02 * abs(want.theta) + 1e-9


def test_a_step_drives_stops_then_waits_for_a_fresh_ring():
    drive = DriveModel(accel_mps2=1.0)
    with SimRobot(HALL, drive=drive, step_duration_s=0.4) as robot:
        robot.step(0.3, 0.0)
        # 0.4 s of driving, 0.3 s of ramping down, 8 sonars x 40 ms
        assert robot.time_s == pytest.approx(0.4 + 0.3 + 8 * 0.04, abs=drive.physics_dt_s)
        assert robot.sim.velocity() == (0.0, 0.0) and not robot.sim.moving


def test_readings_after_a_step_are_the_resting_pose_s():
    world = Map(name="box", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(1.0, 1.0, 0.3))
    with SimRobot(world, sonar=SonarModel.ideal(), odometry=OdometryModel.perfect()) as robot:
        robot.step(0.3, 0.5)
        pose = robot.true_pose()
        fresh = robot.sim.fire_sonars()
        assert_allclose(robot.sonar(), fresh)
        robot.sonar()[:] = 0.0                   # a copy: the robot's own readings stay put
        assert_allclose(robot.sonar(), fresh)
        moved = pose.relative_to(Pose(1.0, 1.0, 0.3))
        assert_allclose(robot.odometry().to_array(), moved.to_array(), atol=1e-9)


def test_driving_into_a_wall_stalls_the_step():
    world = Map(name="box", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(3.5, 1.5, 0.0))
    with SimRobot(world) as robot:
        assert not robot.stalled
        robot.step(0.0, 1.0)
        assert not robot.stalled
        robot.step(0.0, -1.0)
        robot.step(0.3, 0.0)
        robot.step(0.3, 0.0)
        assert robot.stalled
        assert robot.true_pose().x < 4.0 - PIONEER_3DX.radius + 0.003
        robot.step(-0.3, 0.0)                    # backing off is free again
        assert not robot.stalled


def test_kidnap_and_true_pose_through_the_robot_interface():
    with open_robot("sim:tutorial?seed=2") as robot:
        robot.step(0.3, 0.0)
        odometry = robot.odometry()
        robot.kidnap(Pose(4.0, 4.0, 1.0))
        assert robot.true_pose() == Pose(4.0, 4.0, 1.0) and robot.odometry() == odometry
        with pytest.raises(SimError, match="kidnap pose"):
            robot.kidnap(Pose(0.5, 4.5, 0.0))     # inside the tutorial's corner box


def run_commands(url):
    out = []
    with open_robot(url) as robot:
        for k in range(25):
            robot.step(0.3, 0.0) if k % 4 else robot.step(0.0, 1.2)
            out.append(np.r_[robot.sonar(), robot.odometry().to_array(),
                             robot.true_pose().to_array(), robot.time_s, robot.stalled])
    return np.array(out)


def test_same_seed_same_commands_same_readings_bit_for_bit():
    url = "sim:tutorial?seed=3&surface=smooth&sonar_specular_rad=0.7&sonar_dropout=0.05&sonar_crosstalk=0.1"
    first, again = run_commands(url), run_commands(url)
    assert np.array_equal(first, again)
    assert not np.array_equal(first[:, :8], run_commands(url.replace("seed=3", "seed=4"))[:, :8])


def test_url_parameters_reach_the_models():
    with open_robot("sim:shannon?seed=9&step_duration_s=0.3&sonar_sigma_m=0.05"
                    "&sonar_specular_rad=none"
                    "&odometry_distance_scale=1.1&drive_accel_mps2=2&start=1.0,0.75,1.5") as robot:
        assert isinstance(robot, SimRobot) and robot.seed == 9 and robot.map.name == "shannon"
        assert robot.step_duration_s == 0.3 and robot.sim.sonar_model.sigma_m == 0.05
        assert robot.sim.sonar_model.specular_rad is None
        assert robot.sim.odometry_model.distance_scale == 1.1 and robot.sim.drive.accel_mps2 == 2.0
        assert robot.true_pose() == Pose(1.0, 0.75, 1.5)


def test_noise_off_and_keywords(tmp_path):
    world = tmp_path / "room.toml"
    world.write_text('name = "room"\nsize = [3.0, 2.0]\nstart = [1.0, 1.0, 0.0]\n')
    perfect = OdometryModel.perfect()
    with open_robot(f"sim:{world}?sonar=gentle&noise=off", sonar_rays=3, odometry=perfect) as robot:
        assert robot.map.name == "room"
        assert robot.sim.sonar_model == SonarModel(rays=3, sigma_m=0.0)
        # noiseless: the east wall 2 m ahead, less the front sonars' mounting, along 10 degrees
        # (the cone's 3 rays are 7.5 degrees apart, so the nearest is 2.5 degrees off the axis)
        assert robot.sonar()[3] == pytest.approx((3.0 - 1.0 - 0.166) / math.cos(math.radians(2.5)))
    with open_sim_url("sim:empty", rng=np.random.default_rng(1)) as robot:
        assert robot.seed is None


def test_presets_by_name_with_knobs_on_top():
    def model(url, **kwargs):
        with open_robot(url, **kwargs) as robot:
            return robot.sim.sonar_model
    assert model("sim:tutorial") == SonarModel.realistic() == model("sim:tutorial?sonar=realistic")
    assert model("sim:tutorial?sonar=gentle") == SonarModel() == SonarModel.gentle()
    assert model("sim:tutorial?sonar=ideal") == SonarModel.ideal()
    assert model("sim:tutorial", sonar="ideal") == SonarModel.ideal()
    assert model("sim:tutorial?sonar=gentle&sonar_sigma_m=0.07") == SonarModel(sigma_m=0.07)
    assert model("sim:tutorial?sonar=ideal&sonar_rays=3") == SonarModel(rays=3, sigma_m=0.0)
    # noise=off keeps the physics and drops only the random part
    quiet = model("sim:tutorial?noise=off&sonar_crosstalk=0.5")
    assert quiet == replace(SonarModel.realistic(), sigma_m=0.0, dropout=0.0, crosstalk=0.5)
    assert model("sim:tutorial?noise=off") == replace(SonarModel.realistic(), sigma_m=0.0, dropout=0.0)
    assert quiet.specular and quiet.rays == SonarModel.realistic().rays


def test_the_surface_key_sets_what_the_walls_are_made_of(tmp_path):
    with open_robot("sim:tutorial?surface=smooth") as robot:
        assert set(robot.map.wall_surfaces) == {"smooth"}
    with open_robot("sim:tutorial") as robot:
        assert set(robot.map.wall_surfaces) == {"diffuse"}


def test_noise_off_is_deterministic_across_seeds_but_keeps_the_physics():
    quiet = "sim:tutorial?noise=off&surface=smooth&start=1.2,1.0,0.6&seed="
    first, other = run_commands(quiet + "1"), run_commands(quiet + "2")
    assert np.array_equal(first[:, :8], other[:, :8])
    # the same room with every wall echoing at any angle reads otherwise somewhere
    assert not np.array_equal(first[:, :8], run_commands(quiet.replace("surface=smooth", "surface=diffuse")
                                                         + "1")[:, :8])


def test_a_map_passed_along_is_the_robot_s_and_no_file_is_read(monkeypatch):
    from beliefbot.maps import load_map, loaders
    room = load_map("shannon", surface="smooth")
    read, real = [], loaders.load_toml_world
    monkeypatch.setattr(loaders, "load_toml_world",
                        lambda *args, **kwargs: read.append(args) or real(*args, **kwargs))
    with open_robot("sim:shannon?seed=2&surface=smooth", map=room) as robot:
        assert robot.map is room and read == []
    with open_robot("sim:shannon?seed=2") as robot:
        assert len(read) == 1 and robot.map is not room  # without one, the URL's world is read


@pytest.mark.parametrize("url, kwargs, match", [
    ("sim:tutorial?sonar_sigma=0.1", {},
     r"unknown parameter 'sonar_sigma'; valid: seed, .*sonar_sigma_m"),
    ("sim:tutorial?seed=x", {}, r"parameter seed='x': expected an integer"),
    ("sim:tutorial?sonar_sigma_m=abc", {}, r"sonar_sigma_m='abc': expected a number"),
    ("sim:tutorial?sonar_sigma_m=inf", {}, r"expected a finite number"),
    ("sim:tutorial?gui=maybe", {}, r"gui='maybe': expected 1/0"),
    ("sim:tutorial?noise=loud", {}, r"noise='loud': expected on or off"),
    ("sim:tutorial?sonar=loud", {}, r"sonar='loud': expected one of realistic, gentle, ideal"),
    ("sim:tutorial", {"sonar": "loud"}, r"sonar 'loud': expected one of realistic, gentle, ideal"),
    ("sim:tutorial?surface=wax", {}, r"surface='wax': expected one of smooth, diffuse"),
    ("sim:tutorial?sonar=gentle&sonar_specular_rad=0.5", {},
     r"SonarModel.specular_rad = 0.5: expected None while specular is off"),
    ("sim:tutorial?start=1,2", {}, r"start='1,2': expected x,y,theta"),
    ("sim:tutorial?start=1,a,2", {}, r"start='1,a,2': expected x,y,theta: three finite numbers"),
    ("sim:tutorial", {"start": (1, 2)}, r"expected x,y,theta"),
    ("sim:tutorial?sonar_specular_rad=wide", {}, r"sonar_specular_rad='wide': expected a number"),
    ("sim:tutorial?sonar_rays=0", {}, r"SonarModel.rays = 0: expected an integer >= 1"),
    ("sim:tutorial?seed=1", {"seed": 2},
     r"'seed' given both in the URL \(1\) and as a keyword \(2\)"),
    ("sim:tutorial", {"colour": "red"}, r"unknown keyword 'colour'; valid: seed"),
    ("sim:?seed=1", {}, r"names no world"),
    ("sim:tutorial", {"map": "tutorial"}, r"map='tutorial': expected a Map"),
])
def test_bad_urls_say_what_is_valid(url, kwargs, match):
    with pytest.raises(RobotURLError, match=match):
        open_robot(url, **kwargs)


# Every knob the docstrings of open_sim_url, SonarModel, OdometryModel and DriveModel
# document, written out by hand, each with a value other than its default.
DOCUMENTED_KNOBS = {
    "sonar": {"beam_width_rad": 0.3, "rays": 3, "sigma_m": 0.01, "specular": True,
              "specular_rad": 0.6, "max_bounces": 5, "detection_threshold": 0.2,
              "aperture_m": 0.01, "crosstalk": 0.1, "dropout": 0.1, "fire_interval_s": 0.05,
              "height_m": 0.2},
    "odometry": {"distance_scale": 1.02, "rotation_scale": 0.97, "heading_drift_per_m": 0.001,
                 "sigma_distance_per_m": 0.02, "sigma_rotation_per_rad": 0.03,
                 "sigma_rotation_per_m": 0.004, "sigma_distance_per_rad": 0.006},
    "drive": {"accel_mps2": 2.0, "rot_accel_radps2": 5.0, "max_forward_mps": 1.0,
              "max_rotate_radps": 3.0, "track_width_m": 0.3, "mass_kg": 10.0,
              "wall_friction": 0.5, "physics_dt_s": 0.005},
}


def test_the_documented_knobs_are_the_parameters_and_reach_their_models():
    knobs = {f"{model}_{name}": value for model, fields in DOCUMENTED_KNOBS.items()
             for name, value in fields.items()}
    assert sorted(valid_params()) == sorted(["seed", "step_duration_s", "start", "gui", "noise",
                                             "sonar", "surface", *knobs])
    query = "&".join(f"{name}={value}" for name, value in knobs.items())
    with open_robot(f"sim:tutorial?sonar=gentle&{query}") as robot:
        models = {"sonar": robot.sim.sonar_model, "odometry": robot.sim.odometry_model,
                  "drive": robot.sim.drive}
        for model, fields in DOCUMENTED_KNOBS.items():
            assert {name: getattr(models[model], name) for name in fields} == fields


def test_bad_constructor_arguments():
    with pytest.raises(SimError, match="rng or a seed, not both"):
        SimRobot(HALL, rng=np.random.default_rng(0), seed=1)
    with pytest.raises(SimError, match="step_duration_s = 0"):
        SimRobot(HALL, step_duration_s=0)
    with pytest.raises(SimError, match="seed = -1: expected an integer >= 0"):
        SimRobot(HALL, seed=-1)
    with SimRobot(HALL) as robot:
        assert robot.seed == 0


def test_a_failure_after_the_sim_starts_closes_it(monkeypatch):
    def broken(self):
        raise SimError("the ring is broken")

    before = connected_clients()
    monkeypatch.setattr(PioneerSim, "fire_sonars", broken)
    with pytest.raises(SimError, match="the ring is broken"):
        SimRobot(HALL)
    assert connected_clients() == before


def test_close_is_idempotent_and_stops():
    robot = SimRobot(HALL)
    with robot:
        robot.step(0.3, 0.0)
    assert robot.sim.closed
    robot.close()
    with pytest.raises(NotSupported):
        super(SimRobot, robot).true_pose()       # the base class's answer, for contrast


def test_a_step_shorter_than_the_ramp_falls_short_as_the_triangle_says():
    with SimRobot(HALL, drive=DriveModel(accel_mps2=1.0)) as robot:
        robot.step(1.0, 0.0)                      # 0.5 s up to 0.5 m/s, 0.5 s back down
        assert robot.true_pose().x - 6.0 == pytest.approx(0.5 * 1.0 * 0.5, abs=1e-9)


def test_a_ring_of_any_size_fires_in_turn_and_reads_its_walls():
    # sixteen sonars: the front ring of eight and the same turned round (a p3dx's rear ring)
    rear = tuple(Pose(-m.x, -m.y, m.theta + math.pi) for m in PIONEER_3DX.sonars)
    ring16 = RobotGeometry(name="ring16", sonars=PIONEER_3DX.sonars + rear, radius=PIONEER_3DX.radius,
                           min_range=PIONEER_3DX.min_range, max_range=PIONEER_3DX.max_range)
    world = Map(name="box", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(1.5, 1.2, 0.4), surface="diffuse")
    with SimRobot(world, geometry=ring16, sonar=SonarModel.ideal(), step_duration_s=0.3) as robot:
        before = robot.time_s
        robot.step(0.0, 0.0)
        assert robot.time_s - before == pytest.approx(0.3 + 16 * SonarModel().fire_interval_s)
        pose = robot.true_pose()
        got = robot.sonar()
    mounts = [pose @ m for m in ring16.sonars]
    want = cast(world.walls, np.array([[m.x, m.y] for m in mounts]), np.array([m.theta for m in mounts]),
                ring16.max_range)
    assert got.shape == (16,)
    assert_allclose(got, np.minimum(want, ring16.max_range), atol=1e-9)
