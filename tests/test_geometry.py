import math

import pytest

from beliefbot.maps import PIONEER_3DX, MapError, RobotGeometry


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
