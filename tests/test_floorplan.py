import cv2
import numpy as np

from beliefbot.localization import PoseGrid
from beliefbot.maps import load_aria_map
from beliefbot.tools.floorplan import BUILDING_WALLS, building_map_path, main, write_building_map


def test_the_building_is_24_by_52_m_with_about_66000_walls_and_the_same_for_a_seed(tmp_path):
    a = write_building_map(tmp_path / "a.map")
    b = write_building_map(tmp_path / "b.map")
    assert a.read_bytes() == b.read_bytes()
    assert write_building_map(tmp_path / "c.map", seed=1).read_bytes() != a.read_bytes()
    world = load_aria_map(a)
    assert world.bounds == (0.0, 0.0, 24.0, 52.0)
    assert abs(len(world.walls) - BUILDING_WALLS) < 0.05 * BUILDING_WALLS
    lengths = np.hypot(world.walls[:, 2] - world.walls[:, 0], world.walls[:, 3] - world.walls[:, 1])
    # every wall cut into short pieces, as a scan converts them, the outer ones too: an ARIA
    # map's walls are the lines it draws, nothing added along its bounds
    assert np.all(lengths < 0.2)


def test_its_rooms_open_onto_one_connected_floor(tmp_path):
    world = load_aria_map(write_building_map(tmp_path / "small.map", width_m=12.0, height_m=20.0, walls=4000))
    free = PoseGrid(world, 120, 200, 1).free
    n, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
    sizes = np.bincount(labels[free])
    assert sizes.max() > 0.9 * free.sum()  # the robot can reach (almost) every free cell
    assert 0.4 < free.mean() < 0.9
    start = world.start
    assert free[int(start.x / 0.1), int(start.y / 0.1)]


def test_the_command_writes_a_map_and_refuses_a_tiny_floor(tmp_path, capsys):
    assert main([str(tmp_path / "f.map"), "--width", "10", "--height", "12", "--walls", "500"]) == 0
    assert load_aria_map(tmp_path / "f.map").bounds == (0.0, 0.0, 10.0, 12.0)
    assert main([str(tmp_path / "g.map"), "--width", "3"]) == 2
    assert "at least 8 m" in capsys.readouterr().err
    assert not (tmp_path / "g.map").exists()


def test_the_default_building_is_written_once_into_the_cache_and_read_from_there(tmp_path, monkeypatch):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path / "cache"))
    path = building_map_path()
    assert path.parent.parent == tmp_path / "cache" and path.name == "building.map"
    assert path.read_bytes() == write_building_map(tmp_path / "fresh.map").read_bytes()
    stamp = path.stat().st_mtime_ns
    assert building_map_path() == path and path.stat().st_mtime_ns == stamp  # not written again
    assert [p.name for p in path.parent.iterdir()] == ["building.map"]  # no partial file left
    assert load_aria_map(path).name == "building"
