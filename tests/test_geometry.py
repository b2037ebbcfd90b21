import math

import pytest

from beliefbot.maps import LAB_TYPE, PIONEER_3DX, MapError, Pose, RobotGeometry, robot_type, robot_types


def test_pioneer_table_matches_the_aria_p3dx_params():
    # reference/pioneer.md, ARIA params/p3dx.p SonarUnit rows, in mm and degrees
    expected = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10),
                (166, -27, -10), (148, -78, -30), (114, -119, -50), (69, -136, -90)]
    assert PIONEER_3DX.n_sonars == 8
    for mount, (x, y, h) in zip(PIONEER_3DX.sonars, expected):
        assert mount.x == pytest.approx(x / 1000)
        assert mount.y == pytest.approx(y / 1000)
        assert mount.theta == pytest.approx(math.radians(h))
    assert PIONEER_3DX.radius == 0.25
    assert PIONEER_3DX.max_range == 5.0


def test_round_trip_and_hash():
    again = RobotGeometry.from_dict(PIONEER_3DX.to_dict())
    assert again.same_as(PIONEER_3DX)
    assert again.content_hash() == PIONEER_3DX.content_hash()
    moved = RobotGeometry.from_dict({**PIONEER_3DX.to_dict(), "radius": 0.3})
    assert not moved.same_as(PIONEER_3DX)
    assert moved.content_hash() != PIONEER_3DX.content_hash()


def test_bad_geometry_names_what_is_missing():
    with pytest.raises(MapError, match="radius"):
        RobotGeometry.from_dict({"name": "x", "sonars": []})


# --- robot types: ARIA's parameter files -------------------------------------------------------

# reference/robots.md, written out by hand: (radius mm, DistConvFactor, VelConvFactor,
# RangeConvFactor, DiffConvFactor, sonars, a few SonarUnit rows (index, x, y, heading))
ROBOTS_MD = {
    "p3dx": (250, 0.485, 1.0, 1.0, 0.0056, 16, [(0, 69, 136, 90), (8, -157, -136, -90),
                                                (11, -255, -27, -170), (15, -157, 136, 90)]),
    "p3at": (500, 0.465, 1.0, 1.0, 0.0034, 16, [(2, 227, 79, 30), (9, -189, -119, -130),
                                                (12, -241, 27, 170)]),
    "p2dx": (250, 0.84, 1.0, 0.268, 0.0056, 16, [(3, 166, 27, 10), (13, -237, 78, 150)]),
    "amigo": (180, 0.5083, 0.6154, 1.0, 0.011, 8, [(1, 125, 75, 41), (6, -140, -58, -145),
                                                   (7, -140, 58, 145)]),
}


def test_the_built_in_types_are_robots_md():
    assert set(ROBOTS_MD) | {"p3dx-front"} == set(robot_types())
    for name, (radius, dist, vel, rng, diff, n, rows) in ROBOTS_MD.items():
        kind = robot_type(name)
        assert (kind.robot_class, kind.subclass, kind.name) == ("Pioneer", name, name)
        assert kind.geometry.radius == pytest.approx(radius / 1000)
        assert (kind.dist_conv_mm, kind.vel_conv, kind.range_conv_mm, kind.diff_conv) == \
            (dist, vel, rng, diff)
        assert kind.angle_conv_rad == pytest.approx(2 * math.pi / 4096, rel=1e-3)
        assert kind.n_sonars == n and kind.geometry.max_range == 5.0
        for i, x, y, h in rows:
            mount = kind.geometry.sonars[i]
            assert (mount.x, mount.y, mount.theta) == pytest.approx((x / 1000, y / 1000,
                                                                     math.radians(h)))
    # robots.md: the track width ARIA assumes, 2 / DiffConvFactor mm: 357 mm for a p3dx
    assert robot_type("p3dx").track_width_m == pytest.approx(0.357, abs=0.0005)


def test_the_labs_robot_is_the_p3dx_front_ring_and_the_default_geometry():
    p3dx, lab = robot_type("p3dx"), robot_type(LAB_TYPE)
    assert lab.geometry is PIONEER_3DX and lab.subclass == "p3dx"
    assert RobotGeometry("front", p3dx.geometry.sonars[:8], 0.25, 0.1, 5.0).same_as(PIONEER_3DX)
    assert (lab.dist_conv_mm, lab.diff_conv) == (p3dx.dist_conv_mm, p3dx.diff_conv)
    # the rear ring mirrors the front one front to back: sonar 8 + i is 7 - i seen in a mirror
    # across the robot's y axis (same y and sideways component, opposite forward component)
    for i in range(8):
        front, rear = p3dx.geometry.sonars[7 - i], p3dx.geometry.sonars[8 + i]
        assert rear.y == front.y and rear.x < 0 < front.x
        assert (math.cos(rear.theta), math.sin(rear.theta)) == \
            pytest.approx((-math.cos(front.theta), math.sin(front.theta)), abs=1e-9)


PARAMS = """\
;SectionFile for P3AT-SH
[General settings]
Class Pioneer       ; general type of robot
Subclass\tp3at-sh
RobotRadius 500.00000 ; radius in mm
AngleConvFactor 0.00153
DistConvFactor 0.46500
VelConvFactor 1.00000
RangeConvFactor 1.00000
DiffConvFactor 0.00340
SwitchToBaudRate 38400
[Sonar]
SonarNum 3
SonarUnit 0 147 136 90   0 1 ; extra numbers of newer ARIA files are skipped
SonarUnit 1 193 119 50
SonarUnit 2 -144 136 90
"""


def test_any_aria_parameter_file_loads(tmp_path):
    path = tmp_path / "p3at-sh.p"
    path.write_text(PARAMS)
    kind = robot_type(path)
    assert (kind.name, kind.robot_class, kind.subclass, kind.n_sonars) == ("p3at-sh", "Pioneer",
                                                                          "p3at-sh", 3)
    assert kind.geometry.sonars[2] == Pose(-0.144, 0.136, math.pi / 2)
    assert kind.geometry.radius == 0.5 and kind.diff_conv == 0.0034
    assert kind.max_velocity_mps == 2.2          # no MaxVelocity line: ARIA's p3dx value
    assert robot_type(str(path)) == kind


@pytest.mark.parametrize("change, message", [
    (("SonarUnit 1 193 119 50", "SonarUnit 1 193 fifty"),
     r"p3at-sh\.p: line 15: 'SonarUnit 1 193 fifty': expected SonarUnit INDEX X_MM Y_MM HEADING_DEG"),
    (("SonarUnit 1 193 119 50", "SonarUnit 0 193 119 50"), r"line 15: SonarUnit 0 given twice"),
    (("SonarUnit 2 -144 136 90\n", ""), r"line 13: SonarNum 3, but the file has 2 SonarUnit lines"),
    (("DiffConvFactor 0.00340\n", ""), r"p3at-sh\.p: no DiffConvFactor line"),
    (("RobotRadius 500.00000", "RobotRadius -5"), r"line 5: RobotRadius -5: expected a positive"),
    (("DistConvFactor 0.46500", "DistConvFactor x"), r"line 7: DistConvFactor 'x': expected a number"),
])
def test_a_broken_parameter_file_is_a_one_line_error_naming_the_line(tmp_path, change, message):
    path = tmp_path / "p3at-sh.p"
    path.write_text(PARAMS.replace(*change))
    with pytest.raises(MapError, match=message) as info:
        robot_type(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_an_unknown_robot_type_lists_the_known_ones():
    with pytest.raises(MapError, match=r"unknown robot type 'p4'; expected one of amigo, p2dx, "
                                       r"p3at, p3dx, p3dx-front or an ARIA \.p parameter file"):
        robot_type("p4")
