import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from beliefbot.maps import Pose, wrap_angle, wrap_angles

finite = st.floats(-50, 50, allow_nan=False)
angles = st.floats(-20, 20, allow_nan=False)


def test_wrap_angle_range_and_edges():
    assert wrap_angle(math.pi) == -math.pi  # [-pi, pi): +pi maps to -pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert -math.pi <= wrap_angle(-1e-17) < math.pi
    assert_allclose(wrap_angles(np.array([math.pi, 2 * math.pi, -3 * math.pi / 2])), [-math.pi, 0.0, math.pi / 2],
                    atol=1e-12)


def test_pose_wraps_theta_on_construction():
    assert Pose(1, 2, 2 * math.pi + 0.5).theta == pytest.approx(0.5)


def test_composition_by_hand():
    # robot at (1, 2) facing north; a sensor 0.5 m ahead and 0.1 m to the left, facing right
    world_from_robot = Pose(1.0, 2.0, math.pi / 2)
    robot_from_sensor = Pose(0.5, 0.1, -math.pi / 2)
    world_from_sensor = world_from_robot @ robot_from_sensor
    assert_allclose(world_from_sensor.to_array(), [1.0 - 0.1, 2.0 + 0.5, 0.0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(finite, finite, angles, finite, finite, angles)
def test_inverse_and_relative_to(x, y, t, u, v, s):
    a, b = Pose(x, y, t), Pose(u, v, s)
    ident = a.inverse() @ a
    assert_allclose([ident.x, ident.y], [0, 0], atol=1e-9)
    assert abs(wrap_angle(ident.theta)) < 1e-9
    back = a @ b.relative_to(a)
    assert_allclose([back.x, back.y], [b.x, b.y], atol=1e-8)
    assert abs(wrap_angle(back.theta - b.theta)) < 1e-9


def test_odometry_delta_is_in_the_robot_frame():
    # facing north, moving 1 m north and turning left 90 degrees is 1 m "forward"
    old, new = Pose(3, 3, math.pi / 2), Pose(3, 4, math.pi)
    delta = new.relative_to(old)
    assert_allclose(delta.to_array(), [1.0, 0.0, math.pi / 2], atol=1e-12)


def test_transform_points_and_unpacking():
    p = Pose(1, 0, math.pi / 2)
    assert_allclose(p.transform_points(np.array([[1.0, 0.0], [0.0, 1.0]])), [[1, 1], [0, 0]], atol=1e-12)
    x, y, th = p
    assert (x, y) == (1.0, 0.0) and th == pytest.approx(math.pi / 2)
    assert p.angle_to(Pose(0, 0, -math.pi)) == pytest.approx(math.pi / 2)


def test_compose_poses_is_pose_composition_for_every_pair(rng):
    from beliefbot.maps import compose_poses

    a = np.c_[rng.uniform(-5, 5, (4, 2)), rng.uniform(-4, 4, 4)]
    b = np.c_[rng.uniform(-1, 1, (3, 2)), rng.uniform(-4, 4, 3)]
    out = compose_poses(a, b)
    assert out.shape == (4, 3, 3)
    for i in range(4):
        for k in range(3):
            assert_allclose(out[i, k], (Pose(*a[i]) @ Pose(*b[k])).to_array(), atol=1e-12)
