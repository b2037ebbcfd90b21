import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.sim import OdometryModel, SimError
from beliefbot.sim.odometry import Odometer


def drive(odo, distance=0.0, rotation=0.0, pieces=100):
    for _ in range(pieces):
        odo.integrate(distance / pieces, rotation / pieces)


def test_perfect_odometry_closes_a_square():
    odo = Odometer(OdometryModel.perfect(), np.random.default_rng(0))
    corners = []
    for _ in range(4):
        drive(odo, distance=1.0)
        corners.append((odo.x, odo.y))
        drive(odo, rotation=math.pi / 2)
    assert_allclose(corners, [(1, 0), (1, 1), (0, 1), (0, 0)], atol=1e-12)
    assert abs(odo.theta) < 1e-12


def test_heading_wraps_to_minus_pi_inclusive_pi_exclusive():
    odo = Odometer(OdometryModel.perfect(), np.random.default_rng(0))
    odo.integrate(0.0, math.pi)                 # half a turn lands on the boundary: -pi
    assert odo.theta == -math.pi
    odo.integrate(0.0, 1.5 * math.pi)           # -pi + 3 pi / 2 = pi / 2
    assert odo.theta == pytest.approx(math.pi / 2, abs=1e-12)
    odo.integrate(0.0, -math.pi)                # pi / 2 - pi = -pi / 2
    assert odo.theta == pytest.approx(-math.pi / 2, abs=1e-12)


def test_systematic_errors_by_hand():
    model = OdometryModel(1.05, 0.9, 0.0, 0.0, 0.0, 0.0, 0.0)
    odo = Odometer(model, np.random.default_rng(0))
    drive(odo, distance=1.0)
    assert odo.pose().to_list() == pytest.approx([1.05, 0.0, 0.0])
    drive(odo, rotation=math.pi / 2)
    assert odo.theta == pytest.approx(0.9 * math.pi / 2)
    # heading drift: a constant curvature of 0.01 rad per metre bends 2 m into an arc
    odo = Odometer(OdometryModel(1.0, 1.0, 0.01, 0.0, 0.0, 0.0, 0.0), np.random.default_rng(0))
    drive(odo, distance=2.0, pieces=1000)
    k = 0.01
    arc = [math.sin(2 * k) / k, (1 - math.cos(2 * k)) / k, 2 * k]
    assert_allclose(odo.pose().to_list(), arc, atol=1e-9)


@pytest.mark.parametrize("pieces", [5, 40])
def test_random_errors_grow_with_the_square_root_whatever_the_step(pieces):
    model = OdometryModel(1.0, 1.0, 0.0, sigma_distance_per_m=0.02, sigma_rotation_per_rad=0.05,
                          sigma_rotation_per_m=0.0, sigma_distance_per_rad=0.0)
    rng = np.random.default_rng(3)
    ends = []
    for _ in range(1500):
        odo = Odometer(model, rng)
        drive(odo, distance=4.0, pieces=pieces)  # 4 m: std 0.02 * 2 = 0.04 m
        x = odo.x
        drive(odo, rotation=1.0, pieces=pieces)  # 1 rad: std 0.05 rad
        ends.append((x, odo.theta))
    ends = np.array(ends)
    assert ends[:, 0].mean() == pytest.approx(4.0, abs=0.004)
    assert ends[:, 0].std() == pytest.approx(0.04, rel=0.07)
    assert ends[:, 1].std() == pytest.approx(0.05, rel=0.07)


def test_coupling_driving_turns_and_turning_drives():
    model = OdometryModel(1.0, 1.0, 0.0, 0.0, 0.0, sigma_rotation_per_m=0.03,
                          sigma_distance_per_rad=0.02)
    rng = np.random.default_rng(4)
    headings, shifts = [], []
    for _ in range(1500):
        odo = Odometer(model, rng)
        drive(odo, distance=1.0, pieces=20)
        headings.append(odo.theta)
        odo.reset()
        drive(odo, rotation=0.01, pieces=20)      # nearly no turn, so the shift is along x
        shifts.append(odo.x)
    assert np.std(headings) == pytest.approx(0.03, rel=0.07)
    assert np.std(shifts) == pytest.approx(0.02 * math.sqrt(0.01), rel=0.07)


def test_a_noiseless_model_draws_nothing():
    rng = np.random.default_rng(5)
    odo = Odometer(OdometryModel(1.02, 0.97, 0.01, 0.0, 0.0, 0.0, 0.0), rng)
    drive(odo, distance=1.0, rotation=1.0)
    assert rng.random() == np.random.default_rng(5).random()


@pytest.mark.parametrize("field, value, match", [
    ("sigma_distance_per_m", -0.01, "expected >= 0"),
    ("distance_scale", 0.0, "expected > 0"),
    ("heading_drift_per_m", float("nan"), "finite"),
])
def test_bad_knobs_are_named(field, value, match):
    with pytest.raises(SimError, match=f"OdometryModel.{field} = .*{match}"):
        OdometryModel(**{field: value})
