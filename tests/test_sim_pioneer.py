import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from raycast_reference import cast

from beliefbot.maps import PIONEER_3DX, Map, Pose
from beliefbot.sim import DriveModel, OdometryModel, PioneerSim, SimError, SonarModel
from beliefbot.sim import pioneer as sim_pioneer
from beliefbot.sim.bullet import p

# A 5 x 3 m room with a thin wall, so that no two headings see the same ranges.
ROOM = Map(name="room", bounds=(0.0, 0.0, 5.0, 3.0), start=Pose(1.5, 1.0, 0.0),
           segments=[[3.5, 2.0, 3.5, 3.0]])
COS10 = math.cos(math.radians(10.0))


def make(start=None, sonar=None, odometry=None, seed=0, world=ROOM, **kw):
    """A PioneerSim in ``world``, with ideal sonars and perfect odometry unless told otherwise."""
    return PioneerSim(world, start=start, sonar=sonar or SonarModel.ideal(),
                      odometry=odometry or OdometryModel.perfect(),
                      rng=np.random.default_rng(seed), **kw)


def reference_ranges(world, pose):
    """Centre-ray ranges by the brute-force caster, clipped as a sonar reads them."""
    mounts = [pose @ m for m in PIONEER_3DX.sonars]
    origins = np.array([[m.x, m.y] for m in mounts])
    got = cast(world.walls, origins, np.array([m.theta for m in mounts]), PIONEER_3DX.max_range)
    return np.clip(np.where(np.isfinite(got), got, PIONEER_3DX.max_range), PIONEER_3DX.min_range,
                   PIONEER_3DX.max_range)


def test_facing_a_wall_the_front_sonars_read_its_distance_within_the_noise():
    sigma = 0.02
    with make(start=Pose(2.0, 1.5, 0.0), sonar=SonarModel(rays=1, sigma_m=sigma)) as sim:
        # front sonars 3 and 4 sit at x = 0.166 m, aimed 10 degrees off the axis
        hand = (5.0 - 2.0 - 0.166) / COS10
        readings = np.array([sim.fire_sonars()[[3, 4]] for _ in range(400)])
    assert np.all(np.abs(readings - hand) < 5 * sigma)
    assert abs(readings.mean() - hand) < 0.005
    assert readings.std() == pytest.approx(sigma, rel=0.15)


def test_the_cone_returns_its_nearest_ray():
    with make(start=Pose(2.0, 1.5, 0.0), sonar=SonarModel(beam_width_rad=math.radians(15), rays=5,
                                                          sigma_m=0.0)) as sim:
        # sonar 3 (10 deg) has a ray at 10 - 7.5 = 2.5 deg off the wall's normal
        hand = (5.0 - 2.0 - 0.166) / math.cos(math.radians(2.5))
        assert sim.fire_sonar(3) == pytest.approx(hand, abs=1e-9)


def test_driving_at_a_wall_readings_shrink_by_the_distance_moved_then_it_stalls():
    with make(start=Pose(3.5, 1.0, 0.0)) as sim:
        sim.set_velocity(0.3, 0.0)
        xs, fronts, stalls = [], [], []
        for _ in range(60):                     # 6 s at 0.3 m/s: 1.8 m, past the wall 1.25 m away
            sim.advance(0.1)
            xs.append(sim.true_pose().x)
            fronts.append(sim.fire_sonars()[[3, 4]])
            stalls.append(sim.stalled)
        xs, fronts = np.array(xs), np.array(fronts)
        pose = sim.true_pose()
    free = xs < 5.0 - PIONEER_3DX.radius - 0.1  # well before contact
    moved = xs[free] - xs[free][0]
    for k in (0, 1):
        assert_allclose(fronts[free, k] * COS10, fronts[free][0, k] * COS10 - moved, atol=1e-9)
    # it stops at the wall with its radius, not a millimetre further, and says so
    assert 5.0 - PIONEER_3DX.radius - 0.003 < pose.x < 5.0 - PIONEER_3DX.radius + 0.003
    assert pose.y == pytest.approx(1.0, abs=1e-4) and pose.theta == pytest.approx(0.0, abs=1e-12)
    assert not any(stalls[:5]) and all(stalls[-10:])
    assert_allclose(fronts[-1], PIONEER_3DX.min_range)  # 8 cm from the wall: below the minimum


def test_at_speed_it_stops_at_a_zero_thickness_wall():
    world = Map(name="fence", bounds=(0.0, 0.0, 6.0, 3.0), start=Pose(1.0, 1.5, 0.0),
                segments=[[3.0, 0.5, 3.0, 2.5]])
    with make(world=world, start=Pose(1.0, 1.5, 0.0)) as sim:
        sim.set_velocity(1.5, 0.0)
        sim.advance(3.0)
        assert sim.stalled and sim.stalled_wheels == (True, True)
        assert sim.true_pose().x == pytest.approx(3.0 - PIONEER_3DX.radius, abs=0.005)


def test_at_a_glancing_angle_it_scrapes_along_the_wall():
    # 60 degrees off the wall's normal: the wall takes the normal part of the motion only
    with make(start=Pose(4.5, 1.0, math.radians(60.0))) as sim:
        sim.set_velocity(0.3, 0.0)
        sim.advance(2.0)                          # it reaches the wall after 0.25 / 0.15 = 1.7 s
        y_at_wall = sim.true_pose().y
        sim.advance(2.0)
        pose = sim.true_pose()
    assert pose.x == pytest.approx(5.0 - PIONEER_3DX.radius, abs=0.003)
    assert pose.y - y_at_wall > 0.1 and pose.theta == pytest.approx(math.radians(60.0))


def test_rotating_by_a_quarter_turn_turns_the_readings():
    start = Pose(1.5, 1.0, 0.0)
    with make(start=start) as sim:
        assert_allclose(sim.fire_sonars(), reference_ranges(ROOM, start), atol=1e-9)
        sim.set_velocity(0.0, math.pi / 4)
        sim.advance(2.0)
        sim.set_velocity(0.0, 0.0)
        sim.advance(1.0)
        pose = sim.true_pose()
        readings = sim.fire_sonars()
    # 2 s at pi/4 rad/s; the ramp loses at the start what it gains at the stop
    assert pose.theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert (pose.x, pose.y) == pytest.approx((1.5, 1.0), abs=1e-12)
    assert_allclose(readings, reference_ranges(ROOM, Pose(1.5, 1.0, math.pi / 2)), atol=1e-9)


def test_the_heading_the_sim_keeps_wraps_to_minus_pi_at_half_a_turn():
    # one 0.5 s physics step at 2 rad/s, reached in that step: exactly 1 rad, from pi - 1 to
    # exactly pi, which [-pi, pi) writes as -pi. The sim's own heading (what its rays and its
    # next step start from) must say so, not only the Pose it hands out.
    drive = DriveModel(rot_accel_radps2=100.0, physics_dt_s=0.5)
    with make(start=Pose(1.5, 1.0, math.pi - 1.0), drive=drive) as sim:
        sim.set_velocity(0.0, 2.0)
        sim.advance(0.5)
        assert sim._theta == -math.pi and sim.true_pose().theta == -math.pi


def test_the_ramp_and_measured_velocities_by_hand():
    drive = DriveModel(accel_mps2=1.0, physics_dt_s=0.01)
    with make(start=Pose(0.5, 1.5, 0.0), drive=drive) as sim:
        sim.set_velocity(0.3, 0.0)
        for dt in [0.01, 0.04, 0.025, 0.025] * 10:  # 1 s in the emulator's uneven increments
            sim.advance(dt)
        # 100 physics steps; speed k * 0.01 m/s in step k until step 30, then 0.3 m/s
        hand = 0.01 * (sum(k * 0.01 for k in range(1, 31)) + 70 * 0.3)
        assert sim.true_pose().x - 0.5 == pytest.approx(hand, abs=1e-9)
        assert sim.time_s == pytest.approx(1.0) and sim.velocity() == pytest.approx((0.3, 0.0))
        assert sim.wheel_velocities() == pytest.approx((0.3, 0.3))
        sim.set_velocity(0.0, 1.0)
        sim.advance(0.5)
        track = sim.drive.track_width_m
        assert sim.velocity() == pytest.approx((0.0, 1.0), abs=1e-12)
        assert sim.wheel_velocities() == pytest.approx((-track / 2, track / 2))
        assert not sim.stalled


def test_commands_are_clipped_to_the_drive_limits():
    drive = DriveModel()
    hall = Map(name="hall", bounds=(0, 0, 20, 3), start=Pose(0.5, 1.5, 0))
    with make(world=hall) as sim:
        sim.set_velocity(5.0, 0.0)
        sim.advance(3.0)
        assert sim.velocity()[0] == pytest.approx(drive.max_forward_mps)
        sim.set_velocity(0.0, -50.0)
        sim.advance(2.0)
        assert sim.velocity()[1] == pytest.approx(-drive.max_rotate_radps)
    with pytest.raises(SimError, match="finite"):
        make().set_velocity(float("nan"), 0.0)


def test_kidnap_moves_the_robot_and_not_its_odometry():
    with make(odometry=OdometryModel()) as sim:
        sim.set_velocity(0.3, 0.2)
        sim.advance(1.5)
        sim.set_velocity(0.0, 0.0)
        sim.advance(1.0)
        odometry = sim.odometry()
        target = Pose(4.0, 0.6, 2.0)
        sim.kidnap(target)
        assert sim.true_pose() == target and sim.odometry() == odometry
        assert_allclose(sim.fire_sonars(), reference_ranges(ROOM, target), atol=1e-9)
        sim.advance(1.0)                          # standing still afterwards changes nothing
        assert sim.true_pose() == target and sim.odometry() == odometry


@pytest.mark.parametrize("pose, match", [
    (Pose(0.1, 1.0, 0.0), "0.100 m from a wall"),
    (Pose(9.0, 1.0, 0.0), "inside an obstacle or outside the map"),
    (Pose(3.45, 2.5, 0.0), "0.050 m from a wall"),
])
def test_kidnap_into_a_wall_is_refused(pose, match):
    with make() as sim, pytest.raises(SimError, match=match):
        sim.kidnap(pose)
    with pytest.raises(SimError, match=f"start .*{match}"):
        make(start=pose)


def test_odometry_follows_the_wheels_and_resets():
    with make(start=Pose(1.0, 1.0, math.pi / 2)) as sim:
        sim.set_velocity(0.2, 0.0)
        sim.advance(2.0)
        sim.set_velocity(0.0, 0.0)
        sim.advance(1.0)
        truth = sim.true_pose()
        # perfect odometry: the true motion, in the frame the robot started in
        moved = truth.relative_to(Pose(1.0, 1.0, math.pi / 2))
        assert_allclose(sim.odometry().to_array(), moved.to_array(), atol=1e-9)
        sim.reset_odometry()
        assert sim.odometry() == Pose(0.0, 0.0, 0.0)
        sim.set_velocity(0.0, 1.0)
        sim.advance(1.0)
        sim.set_velocity(0.0, 0.0)
        sim.advance(1.0)
        assert sim.odometry().theta == pytest.approx(1.0, abs=1e-9)


def test_same_seed_same_run_in_one_process():
    def run(sim):
        out = []
        for k in range(30):
            sim.set_velocity(0.3 if k % 3 else 0.0, 0.8 if k % 5 == 0 else -0.1)
            sim.advance(0.2)
            out.append(np.r_[sim.fire_sonars(), sim.odometry().to_array(),
                             sim.true_pose().to_array()])
        return np.array(out)

    noisy = {"sonar": SonarModel.realistic(), "odometry": OdometryModel()}
    a, b, c = make(seed=7, **noisy), make(seed=7, **noisy), make(seed=8, **noisy)
    try:
        ra, rb, rc = run(a), run(b), run(c)
    finally:
        for sim in (a, b, c):
            sim.close()
    assert np.array_equal(ra, rb)
    assert not np.array_equal(ra, rc)


def test_bad_arguments():
    with make() as sim:
        with pytest.raises(SimError, match="no sonar 8"):
            sim.fire_sonar(8)
        with pytest.raises(SimError, match="duration >= 0"):
            sim.advance(-0.1)
    with pytest.raises(SimError, match=r"numpy\.random\.Generator"):
        PioneerSim(ROOM, rng=3)
    sim.close()                                   # twice is fine
    assert sim.closed
    with pytest.raises(SimError, match="closed"):
        sim.advance(0.1)
    with pytest.raises(SimError, match="closed"):
        sim.fire_sonars()


def connected_clients() -> int:
    """PyBullet physics clients connected in this process (ids 0 to 1023, pybullet's maximum)."""
    return sum(p.getConnectionInfo(physicsClientId=i)["isConnected"] for i in range(1024))


def test_a_failed_construction_leaves_no_physics_client(monkeypatch):
    before = connected_clients()
    boxed = Map(name="boxed", bounds=(0.0, 0.0, 5.0, 3.0), start=Pose(1.0, 1.0, 0.0),
                boxes=[[2.0, 1.0, 3.0, 2.0]])
    with pytest.raises(SimError, match="inside an obstacle"):
        make(start=Pose(2.5, 1.5, 0.0), world=boxed)
    assert connected_clients() == before

    def interrupted(map, client, **kwargs):      # Ctrl-C while the scene is being built
        sim_pioneer_build(map, client, **kwargs)
        raise KeyboardInterrupt

    sim_pioneer_build = sim_pioneer.build_world
    monkeypatch.setattr(sim_pioneer, "build_world", interrupted)
    with pytest.raises(KeyboardInterrupt):
        make()
    assert connected_clients() == before
