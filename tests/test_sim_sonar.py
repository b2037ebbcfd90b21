"""One sonar firing against hand geometry: small worlds, a probe robot, noiseless models."""

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from raycast_reference import cast

from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry, load_map
from beliefbot.sim import OdometryModel, PioneerSim, SimError, SonarModel
from beliefbot.sim.sonar import PRESETS, bessel_j1, piston_lobe

MAX = 5.0


def probe(*headings_deg, copies=1):
    """A robot whose sonars all sit at its centre, aimed at ``headings_deg``, each ``copies`` times."""
    return RobotGeometry(name="probe", radius=0.1, min_range=0.1, max_range=MAX,
                         sonars=tuple(Pose(0.0, 0.0, math.radians(h)) for h in headings_deg
                                      for _ in range(copies)))


def hall(segments=(), surfaces=None, surface="smooth"):
    """A 40 x 40 m hall, the probe at its centre: its outer walls are far beyond any echo."""
    return Map(name="hall", bounds=(0.0, 0.0, 40.0, 40.0), start=Pose(20.0, 20.0, 0.0),
               segments=list(segments), segment_surfaces=surfaces, surface=surface)


def fire(world, heading_deg, model, geometry=None, seed=0, at=(20.0, 20.0)):
    geometry = geometry or probe(0.0)
    with PioneerSim(world, geometry=geometry, start=Pose(*at, math.radians(heading_deg)),
                    sonar=model, rng=np.random.default_rng(seed)) as sim:
        return sim.fire_sonars()


REAL = SonarModel.realistic().noiseless()
CENTRE = SonarModel(rays=1, sigma_m=0.0, specular=True)   # one ray, specular physics
WALL_EAST = [21.0 + 1.0, 10.0, 22.0, 30.0]                 # 2 m east of the probe


def test_the_lobe_is_a_polaroid_piston():
    # Bessel's J1 at published values (Abramowitz & Stegun table 9.1) and its first zero
    assert_allclose(bessel_j1(np.array([1.0, 2.0, 5.0])), [0.4400505857, 0.5767248078, -0.3275791376],
                    atol=1e-10)
    assert abs(bessel_j1(np.array(3.8317059702))) < 1e-9
    half = math.radians(15.0)
    assert piston_lobe(np.array(0.0), half) == 1.0
    assert piston_lobe(np.array([half, 0.3, -0.3]), half).tolist() == [0.0, 0.0, 0.0]
    # the half-power point of a piston: 2 J1(x)/x = 1/sqrt(2) at x = 1.6163
    angle = math.asin(1.6163 / 3.8317059702 * math.sin(half))
    assert piston_lobe(np.array([angle, -angle]), half) == pytest.approx(2 ** -0.5, abs=2e-4)


def test_facing_a_smooth_wall_near_its_normal_reads_the_true_distance():
    world = hall([WALL_EAST])
    # the centre ray 3 degrees off the normal: inside the critical angle, its own distance
    assert fire(world, 3.0, CENTRE)[0] == pytest.approx(2.0 / math.cos(math.radians(3.0)), abs=1e-9)
    # the cone has a ray along the normal (rays every 3 degrees): the perpendicular distance
    assert fire(world, 3.0, REAL)[0] == pytest.approx(2.0, abs=1e-9)
    # plus noise: 8 sonars at once, 250 firings
    noisy = SonarModel.realistic()
    with PioneerSim(world, geometry=probe(3.0, copies=8), sonar=noisy,
                    rng=np.random.default_rng(5)) as sim:
        readings = np.concatenate([sim.fire_sonars() for _ in range(250)])
    heard = readings[readings < MAX]
    assert 1 - len(heard) / len(readings) == pytest.approx(noisy.dropout, abs=0.01)
    assert heard.mean() == pytest.approx(2.0, abs=0.004)
    assert heard.std() == pytest.approx(noisy.sigma_m, rel=0.1)


def test_past_the_critical_angle_a_smooth_wall_is_silent_and_a_diffuse_one_is_not():
    smooth, diffuse = hall([WALL_EAST]), hall([WALL_EAST], surfaces=("diffuse",))
    # 40 degrees from the normal: the sound goes on mirror-wise and nothing sends it back
    assert fire(smooth, 40.0, CENTRE)[0] == MAX
    assert fire(smooth, 40.0, REAL)[0] == MAX          # every ray of the cone is 25..55 degrees off
    assert fire(diffuse, 40.0, CENTRE)[0] == pytest.approx(2.0 / math.cos(math.radians(40.0)), abs=1e-9)
    # the cone's ray nearest the normal that is still heard: 12 degrees off the axis (the one
    # at 15 degrees sits on the lobe's null), so 28 degrees from the wall's normal
    assert fire(diffuse, 40.0, REAL)[0] == pytest.approx(2.0 / math.cos(math.radians(28.0)), abs=1e-9)
    # the critical angle is the surface's, or the model's when it names one
    assert fire(smooth, 12.0, CENTRE)[0] < MAX
    assert fire(smooth, 12.0, replace(CENTRE, specular_rad=math.radians(10.0)))[0] == MAX
    # without specular physics every wall echoes at any angle (the gentle ring)
    assert fire(smooth, 40.0, SonarModel.ideal())[0] == pytest.approx(2.0 / math.cos(math.radians(40.0)))


def test_two_parallel_walls_give_the_longer_multipath_reading():
    # a smooth wall 1 m east, a diffuse one 0.5 m west; the probe aims 45 degrees at the smooth
    # one: it meets it after sqrt(2) m, reflects, and crosses 1.5 m of x to the diffuse wall
    a, b = [21.0, 10.0, 21.0, 30.0], [19.5, 10.0, 19.5, 30.0]
    world = hall([a, b], surfaces=("smooth", "diffuse"))
    got = fire(world, 45.0, CENTRE)[0]
    assert got == pytest.approx(2.5 * math.sqrt(2.0), abs=1e-6)
    assert got > math.sqrt(2.0) + 2.0                   # far longer than the wall it faces
    # the cone: its ray nearest the normal that is heard, 33 degrees, takes the shortest path
    assert fire(world, 45.0, REAL)[0] == pytest.approx(2.5 / math.cos(math.radians(33.0)), abs=1e-6)
    # no reflection followed, or both walls mirrors (the sound zig-zags away): max range
    assert fire(world, 45.0, replace(CENTRE, max_bounces=0))[0] == MAX
    assert fire(hall([a, b]), 45.0, CENTRE)[0] == MAX
    assert fire(hall([a, b]), 45.0, REAL)[0] == MAX


def test_a_smooth_corner_seen_along_its_bisector_echoes_at_the_corner():
    # two smooth walls meeting at (22, 22), a right angle open towards the probe at (20, 20)
    corner = [[22.0, 16.0, 22.0, 22.0], [16.0, 22.0, 22.0, 22.0]]
    distance = 2.0 * math.sqrt(2.0)
    # aimed 1.3 degrees off the bisector (no ray meets the corner point itself); every ray
    # meets both walls 30..60 degrees from their normals, past the critical angle
    got = fire(hall(corner), 45.0 + 1.3, REAL)[0]
    assert got == pytest.approx(distance, abs=0.01)
    # either way round, and with the ray between two of the cone's
    assert fire(hall(corner), 45.0 - 2.2, REAL)[0] == pytest.approx(distance, abs=0.01)
    # one of the two walls alone sends nothing back
    assert fire(hall(corner[:1]), 45.0 + 1.3, REAL)[0] == MAX
    assert fire(hall(corner[1:]), 45.0 + 1.3, REAL)[0] == MAX


def test_the_cone_reads_a_doorway_s_edge_and_weak_off_axis_echoes_go_unheard():
    # a diffuse wall 2 m east with a 0.8 m doorway straight ahead, a diffuse wall 4 m east behind it
    door = [[22.0, 10.0, 22.0, 19.6], [22.0, 20.4, 22.0, 30.0], [24.0, 10.0, 24.0, 30.0]]
    world = hall(door, surface="diffuse")
    assert fire(world, 0.0, SonarModel.ideal())[0] == pytest.approx(4.0)   # the centre ray: through
    # the cone's rays 12 degrees off the axis pass 2 tan(12 deg) = 0.425 m aside: on the wall
    assert fire(world, 0.0, REAL)[0] == pytest.approx(2.0 / math.cos(math.radians(12.0)), abs=1e-9)
    # that echo is weak (two-way amplitude piston_lobe(12 deg)^2, just above the threshold):
    # a threshold above it hears only the rays through the door
    weak = piston_lobe(np.array(math.radians(12.0)), math.radians(15.0)) ** 2
    assert REAL.detection_threshold < weak < 0.05
    deaf = replace(REAL, detection_threshold=0.05)
    assert fire(world, 0.0, deaf)[0] == pytest.approx(4.0, abs=1e-9)


def test_a_reading_is_never_shorter_than_the_nearest_wall_of_the_beam(rng):
    world = load_map("tutorial", surface="smooth")
    model = REAL
    offsets = model.ray_offsets()
    longer = 0
    with PioneerSim(world, sonar=model, rng=rng) as sim:
        for _ in range(40):
            pose = world.random_free_pose(rng, PIONEER_3DX.radius + 0.05)
            sim.kidnap(pose)
            got = sim.fire_sonars()
            mounts = [pose @ m for m in PIONEER_3DX.sonars]
            origins = np.repeat([[m.x, m.y] for m in mounts], len(offsets), axis=0)
            headings = (np.array([m.theta for m in mounts])[:, None] + offsets).ravel()
            nearest = cast(world.walls, origins, headings, MAX).reshape(8, -1).min(axis=1)
            nearest = np.clip(nearest, PIONEER_3DX.min_range, MAX)
            assert np.all(got >= nearest - 1e-9)
            longer += int(np.sum(got > nearest + 0.1))
    assert longer > 0            # and specular rooms do read long: multipath and lost echoes


def test_each_reading_of_a_moving_ring_is_from_the_pose_at_its_own_firing():
    room = Map(name="room", bounds=(0.0, 0.0, 4.0, 4.0), start=Pose(1.0, 2.0, 0.0), surface="diffuse")
    model = SonarModel.ideal()
    with PioneerSim(room, sonar=model, odometry=OdometryModel.perfect(),
                    rng=np.random.default_rng(0)) as sim:
        sim.set_velocity(0.5, 0.0)
        sim.advance(1.0)                                # up to speed: 0.5 m/s straight east
        start, t0 = sim.true_pose(), sim.time_s
        got = sim.fire_ring()
        assert sim.time_s == pytest.approx(t0 + 8 * model.fire_interval_s)
        at_once = sim.fire_sonars()
    k = np.arange(1, 9)
    poses = [Pose(start.x + 0.5 * model.fire_interval_s * i, start.y, start.theta) for i in k]
    mounts = [poses[i] @ PIONEER_3DX.sonars[i] for i in range(8)]
    want = cast(room.walls, np.array([[m.x, m.y] for m in mounts]), np.array([m.theta for m in mounts]), MAX)
    assert_allclose(got, np.minimum(want, MAX), atol=1e-6)
    # the front sonars read 2 cm less each firing: not the ring of one instant
    assert not np.allclose(got, at_once, atol=1e-3)


def test_cross_talk_hears_a_neighbour_s_echo():
    # sonar 0 faces a diffuse wall 1 m east; sonar 1 faces the empty hall to the west
    world = hall([[21.0, 10.0, 21.0, 30.0]], surface="diffuse")
    quiet = SonarModel(rays=1, sigma_m=0.0)
    assert fire(world, 0.0, quiet, geometry=probe(0.0, 180.0)).tolist() == [1.0, MAX]
    loud = replace(quiet, crosstalk=1.0)
    assert fire(world, 0.0, loud, geometry=probe(0.0, 180.0)).tolist() == [1.0, 1.0]
    # sometimes: about as often as the knob says
    with PioneerSim(world, geometry=probe(0.0, 180.0), sonar=replace(quiet, crosstalk=0.3),
                    rng=np.random.default_rng(2)) as sim:
        west = np.array([sim.fire_sonar(1) for _ in range(2000)])
    assert np.mean(west == 1.0) == pytest.approx(0.3, abs=0.03)


def test_dropouts_and_noise_by_the_numbers():
    world = hall([WALL_EAST], surface="diffuse")
    geometry = probe(0.0, copies=8)
    assert np.all(fire(world, 0.0, SonarModel(rays=1, sigma_m=0.0, dropout=1.0), geometry) == MAX)
    with PioneerSim(world, geometry=geometry, sonar=SonarModel(rays=1, sigma_m=0.1, dropout=0.25),
                    rng=np.random.default_rng(1)) as sim:
        got = np.concatenate([sim.fire_sonars() for _ in range(2500)])
    dropped = got == MAX
    assert dropped.mean() == pytest.approx(0.25, abs=0.015)
    assert got[~dropped].mean() == pytest.approx(2.0, abs=0.005)
    assert got[~dropped].std() == pytest.approx(0.1, rel=0.03)
    # noise never takes a reading past the sonar's limits
    near = hall([[20.2, 10.0, 20.2, 30.0]], surface="diffuse")
    with PioneerSim(near, geometry=geometry, sonar=SonarModel(rays=1, sigma_m=0.5),
                    rng=np.random.default_rng(3)) as sim:
        close = np.concatenate([sim.fire_sonars() for _ in range(125)])
    assert close.min() == 0.1 and close.max() < MAX


def test_presets():
    assert set(PRESETS) == {"realistic", "gentle", "ideal"}
    assert SonarModel.ideal().ray_offsets().tolist() == [0.0]
    assert SonarModel.ideal().sigma_m == 0.0 and not SonarModel.ideal().specular
    # the gentle ring is the earlier simulator's: 15 degrees, 5 rays heard alike, 2 cm
    gentle = SonarModel.gentle()
    assert (gentle.beam_width_rad, gentle.rays, gentle.sigma_m, gentle.specular, gentle.dropout,
            gentle.detection_threshold) == (math.radians(15.0), 5, 0.02, False, 0.0, 0.0)
    real = SonarModel.realistic()
    assert real.specular and real.dropout > 0 and real.rays > gentle.rays
    assert real.noiseless() == replace(real, sigma_m=0.0, dropout=0.0, crosstalk=0.0)
    offsets = SonarModel(beam_width_rad=0.2, rays=5).ray_offsets()
    assert_allclose(offsets, [-0.1, -0.05, 0.0, 0.05, 0.1])


@pytest.mark.parametrize("field, value, match", [
    ("rays", 0, "rays = 0: expected an integer >= 1"),
    ("rays", 2.5, "rays = 2.5"),
    ("sigma_m", -0.1, "sigma_m = -0.1: expected >= 0"),
    ("dropout", 1.5, "dropout = 1.5"),
    ("specular_rad", 2.0, r"specular_rad = 2.0: expected in \(0, pi/2\] or None"),
    ("beam_width_rad", 4.0, "beam_width_rad"),
    ("max_bounces", -1, "max_bounces = -1: expected an integer >= 0"),
    ("detection_threshold", 1.5, r"detection_threshold = 1.5: expected in \[0, 1\]"),
    ("crosstalk", -0.5, r"crosstalk = -0.5"),
    ("aperture_m", -0.01, r"aperture_m = -0.01: expected >= 0"),
])
def test_bad_knobs_are_named(field, value, match):
    with pytest.raises(SimError, match=match):
        SonarModel(**{"specular": True, field: value})


def test_the_numpy_and_bullet_tracers_agree(rng, monkeypatch):
    from beliefbot.sim import sonar as sim_sonar
    world = load_map("tutorial", surface="smooth")
    poses = [world.random_free_pose(rng, PIONEER_3DX.radius + 0.05) for _ in range(30)]

    def ring(limit):
        monkeypatch.setattr(sim_sonar, "NUMPY_MAX_WALLS", limit)
        with PioneerSim(world, sonar=REAL, rng=np.random.default_rng(0)) as sim:
            assert sim._ring._numpy == (limit > 0)
            out = []
            for pose in poses:
                sim.kidnap(pose)
                out.append(sim.fire_sonars())
            return np.array(out)
    by_numpy, by_bullet = ring(1000), ring(0)
    assert_allclose(by_numpy, by_bullet, atol=1e-9)
    assert np.sum(by_numpy < MAX) > 100


# -- the gentle ring is the earlier simulator's --------------------------------------------------

def earlier_simulator_runs():
    """Runs recorded with the simulator before sonar=gentle existed (tests/data/earlier-simulator.json)."""
    import json
    from pathlib import Path
    return json.loads((Path(__file__).parent / "data" / "earlier-simulator.json").read_text())["runs"]


def drive_gentle(run):
    """The run's commands on this simulator with sonar=gentle: (sonar (steps, n), true poses (steps, 3))."""
    from beliefbot.sim.robot import open_sim_url
    with open_sim_url(run["url"] + "&sonar=gentle") as robot:
        sonar, poses = [robot.sonar()], [robot.true_pose().to_list()]
        for forward, rotate in run["commands"]:
            robot.step(forward, rotate)
            sonar.append(robot.sonar())
            poses.append(robot.true_pose().to_list())
    return np.array(sonar), np.array(poses)


@pytest.mark.parametrize("run", earlier_simulator_runs(), ids=lambda run: run["url"])
def test_the_gentle_ring_traced_by_bullet_reads_the_earlier_simulators_ranges_bit_for_bit(run, monkeypatch):
    # the earlier simulator traced every ray with Bullet's rayTestBatch; so does this one with no numpy tracing
    from beliefbot.sim import sonar as sim_sonar
    monkeypatch.setattr(sim_sonar, "NUMPY_MAX_WALLS", 0)
    sonar, poses = drive_gentle(run)
    np.testing.assert_array_equal(sonar, [s["sonar"] for s in run["steps"]])
    np.testing.assert_array_equal(poses, [s["true_pose"] for s in run["steps"]])
    assert np.sum(sonar < MAX) > 100


def test_the_gentle_ring_traced_in_numpy_reads_the_earlier_ranges_but_where_bullet_was_off():
    # traced exactly in 2D (a small map's default), a reading differs from the earlier one only
    # where Bullet's ray test missed the exact distance (shannon's step 19, sonar 7: Bullet's ray
    # stops 0.16 mm short of the wall, the numpy tracer and tests/raycast_reference.py agree)
    diffs = []
    for run in earlier_simulator_runs():
        sonar, poses = drive_gentle(run)
        np.testing.assert_array_equal(poses, [s["true_pose"] for s in run["steps"]])
        diffs.append(np.abs(sonar - [s["sonar"] for s in run["steps"]]).ravel())
    diffs = np.concatenate(diffs)
    assert np.mean(diffs <= 1e-12) >= 0.99 and diffs.max() < 1e-3
