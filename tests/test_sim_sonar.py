import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.maps import PIONEER_3DX, Pose
from beliefbot.sim import SimError, SonarModel
from beliefbot.sim.sonar import SonarRing


def hit(distance, normal=(-1.0, 0.0)):
    """A rayTestBatch result for a ray of max_range length meeting something at ``distance``."""
    if distance is None:
        return (-1, -1, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return (0, -1, distance / PIONEER_3DX.max_range, (0.0, 0.0, 0.0), (*normal, 0.0))


def east(n):
    return np.tile([[1.0, 0.0]], (n, 1))


@pytest.mark.parametrize("pose", [Pose(1.0, 2.0, 0.7), Pose(-0.5, 3.0, 3.1), Pose(2.0, 0.5, -3.0)])
def test_rays_start_at_the_mountings_and_fan_across_the_beam(pose):
    model = SonarModel(beam_width_rad=math.radians(20), rays=3)
    ring = SonarRing(PIONEER_3DX, model)
    start, end, direction = ring.rays(pose.x, pose.y, pose.theta, np.array([1, 6]))
    start, end = np.array(start), np.array(end)
    mounts = [pose @ PIONEER_3DX.sonars[i] for i in (1, 6)]
    assert_allclose(start[:, :2], [[m.x, m.y] for m in mounts for _ in range(3)], atol=1e-12)
    assert_allclose(start[:, 2], model.height_m)
    headings = [m.theta + math.radians(d) for m in mounts for d in (-10, 0, 10)]
    assert_allclose(direction, np.c_[np.cos(headings), np.sin(headings)], atol=1e-12)
    assert_allclose(np.linalg.norm(end[:, :2] - start[:, :2], axis=1), PIONEER_3DX.max_range)


def test_the_nearest_echo_in_the_cone_wins_and_silence_reads_max_range():
    ring = SonarRing(PIONEER_3DX, SonarModel(rays=3, sigma_m=0.0))
    hits = [hit(2.0), hit(1.5), hit(None),      # sonar A: nearest ray 1.5 m
            hit(None), hit(None), hit(None),    # sonar B: nothing
            hit(0.03), hit(3.0), hit(4.0)]      # sonar C: closer than the minimum range
    got = ring.readings(hits, east(9), np.random.default_rng(0))
    assert_allclose(got, [1.5, PIONEER_3DX.max_range, PIONEER_3DX.min_range])


def test_specular_rays_have_no_echo():
    model = SonarModel(rays=2, sigma_m=0.0, specular_rad=math.radians(40))
    ring = SonarRing(PIONEER_3DX, model)
    steep = (-math.cos(math.radians(50)), math.sin(math.radians(50)))    # 50 deg from the normal
    gentle = (-math.cos(math.radians(30)), -math.sin(math.radians(30)))  # 30 deg
    hits = [hit(1.0, steep), hit(2.0, gentle), hit(1.0, steep), hit(1.2, steep)]
    got = ring.readings(hits, east(4), np.random.default_rng(0))
    assert_allclose(got, [2.0, PIONEER_3DX.max_range])


def test_dropouts_and_noise_by_the_numbers():
    ring = SonarRing(PIONEER_3DX, SonarModel(rays=1, sigma_m=0.0, dropout=1.0))
    got = ring.readings([hit(1.0)] * 8, east(8), np.random.default_rng(0))
    assert_allclose(got, PIONEER_3DX.max_range)
    rng = np.random.default_rng(1)
    ring = SonarRing(PIONEER_3DX, SonarModel(rays=1, sigma_m=0.1, dropout=0.25))
    got = ring.readings([hit(2.0)] * 20000, east(20000), rng)
    dropped = got == PIONEER_3DX.max_range
    assert dropped.mean() == pytest.approx(0.25, abs=0.015)
    assert got[~dropped].mean() == pytest.approx(2.0, abs=0.005)
    assert got[~dropped].std() == pytest.approx(0.1, rel=0.03)
    # noise never takes a reading past the sonar's limits
    wide = SonarRing(PIONEER_3DX, SonarModel(rays=1, sigma_m=0.5))
    near = wide.readings([hit(0.2)] * 1000, east(1000), rng)
    assert near.min() == PIONEER_3DX.min_range and near.max() < PIONEER_3DX.max_range


def test_presets():
    assert SonarModel.ideal().ray_offsets().tolist() == [0.0]
    assert SonarModel.ideal().sigma_m == 0.0 and SonarModel.ideal().dropout == 0.0
    real = SonarModel.realistic()
    assert real.specular_rad is not None and real.dropout > 0 and real.rays > SonarModel().rays
    offsets = SonarModel(beam_width_rad=0.2, rays=5).ray_offsets()
    assert_allclose(offsets, [-0.1, -0.05, 0.0, 0.05, 0.1])


@pytest.mark.parametrize("field, value, match", [
    ("rays", 0, "rays = 0: expected an integer >= 1"),
    ("rays", 2.5, "rays = 2.5"),
    ("sigma_m", -0.1, "sigma_m = -0.1: expected >= 0"),
    ("dropout", 1.5, "dropout = 1.5"),
    ("specular_rad", 2.0, r"specular_rad = 2.0: expected in \(0, pi/2\] or None"),
    ("beam_width_rad", 4.0, "beam_width_rad"),
])
def test_bad_knobs_are_named(field, value, match):
    with pytest.raises(SimError, match=match):
        SonarModel(**{field: value})
