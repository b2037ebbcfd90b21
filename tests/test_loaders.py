import math
import os
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.maps import MapError, builtin_worlds, load_aria_map, load_map, load_map_server
from beliefbot.maps import loaders

DATA = Path(__file__).parent / "data"


def test_builtin_worlds_have_the_lab_coordinates():
    assert builtin_worlds() == ["empty", "office", "shannon", "tutorial"]
    t = load_map("tutorial")
    assert t.bounds == (0.0, 0.0, 5.0, 5.0)
    assert_allclose(t.boxes, [[0, 4, 1, 5], [2.5, 0, 2.6, 2.5], [2.5, 2.5, 3.9, 2.6]])
    assert t.start.to_list() == [0.5, 2.5, 0.0]
    s = load_map("shannon")
    assert s.bounds == (0.0, 0.0, 2.03, 3.05)  # 80 x 120 inches
    assert_allclose(s.boxes, [[0.51, 1.88, 1.12, 2.24]])
    e = load_map("empty")
    assert e.bounds == s.bounds and len(e.boxes) == 0
    o = load_map("office")  # a building floor: at least 15 x 25 m
    assert o.width >= 15 and o.height >= 25


def write(tmp_path, text, name="w.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = 'name = "w"\nsize = [3.0, 2.0]\nstart = [1.0, 1.0, 0.0]\nboxes = [[2.0, 0.0, 3.0, 1.0]]\n'


def test_toml_world_loads(tmp_path):
    m = load_map(write(tmp_path, GOOD))
    assert m.name == "w" and m.bounds == (0, 0, 3, 2) and len(m.walls) == 8


@pytest.mark.parametrize("text, match", [
    ('size = [3.0, 2.0]\n', "missing field 'start'"),
    ('start = [1, 1, 0]\n', "missing field 'size'"),
    ('size = [3.0, "two"]\nstart = [1, 1, 0]\n', r"field 'size'.*2 numbers"),
    ('size = [3.0, -2.0]\nstart = [1, 1, 0]\n', "positive"),
    ('size = [3, 2]\nstart = [1, 1, 0]\nboxes = [[2, 0, 4, 1]]\n', r"boxes\[0\].*outside"),
    ('size = [3, 2]\nstart = [1, 1, 0]\nboxes = [[2, 1, 1, 0]]\n', r"boxes\[0\].*x0 < x1"),
    ('size = [3, 2]\nstart = [1, 1, 0]\nsegments = [[1, 1, 1]]\n', r"segments\[0\].*4 numbers"),
    ('size = [3, 2]\nstart = [2.5, 0.5, 0]\nboxes = [[2, 0, 3, 1]]\n', "inside a box"),
    ('size = [3, 2]\nstart = [0.1, 1.0, 0]\n', r"0\.100 m from a wall"),
    ('size = [3, 2]\nstart = [1, 1, 0]\nbox = []\n', "unknown field 'box'"),
    ('size = [3, 2\n', "not valid TOML"),
])
def test_bad_toml_worlds_name_file_and_field(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(MapError, match=match) as info:
        load_map(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_unknown_world_and_format(tmp_path):
    with pytest.raises(MapError, match="not a built-in world"):
        load_map("nowhere")
    with pytest.raises(MapError, match="unknown map format"):
        load_map(write(tmp_path, "x", "w.txt"))


def write_map_server(tmp_path, yaml_text, image=None):
    if image is not None:
        cv2.imwrite(str(tmp_path / "room.pgm"), image)
    path = tmp_path / "room.yaml"
    path.write_text(yaml_text)
    return path


def room_image():
    # 40 x 30 px at 0.1 m: a 4 x 3 m room. 254 free, 0 occupied, 205 unknown (ROS conventions)
    img = np.full((30, 40), 254, np.uint8)
    img[0, :] = img[-1, :] = 0
    img[:, 0] = img[:, -1] = 0
    img[10:20, 25:27] = 0      # a pillar: rows 10-19 from the top are y = 1.0 .. 2.0 m
    img[25:29, 2:6] = 205      # an unknown patch near the bottom left
    return img


def test_map_server_loader_on_a_pgm(tmp_path):
    path = write_map_server(tmp_path, "image: room.pgm\nresolution: 0.1\norigin: [-1.0, -0.5, 0.0]\n"
                            "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n", room_image())
    m = load_map_server(path)
    assert_allclose(m.bounds, (-1.0, -0.5, 3.0, 2.5))
    occ = m.occupancy(0.1).occupied
    assert occ.shape == (40, 30)
    # pillar: image columns 25-26, rows 10-19 -> ix 25-26, iy = 29 - row -> 10..19
    assert occ[25:27, 10:20].all() and not occ[24, 15] and not occ[27, 15]
    # the unknown patch is solid too: rows 25-28 -> iy 1..4, columns 2-5
    assert occ[2:6, 1:5].all()
    assert not occ[10, 15]
    # the start is the roomiest free cell, and free
    assert m.clearance(np.array([[m.start.x, m.start.y]]))[0] > 0.5
    # the merged boxes cover exactly the occupied cells
    cells = np.zeros_like(occ)
    for x0, y0, x1, y1 in m.boxes:
        i0, j0, i1, j1 = np.round((np.array([x0, y0, x1, y1]) - [-1, -0.5, -1, -0.5]) / 0.1).astype(int)
        assert not cells[i0:i1, j0:j1].any()
        cells[i0:i1, j0:j1] = True
    np.testing.assert_array_equal(cells, occ)
    assert len(m.boxes) < 12


def test_map_server_negate_and_start(tmp_path):
    img = 255 - room_image()
    path = write_map_server(tmp_path, "image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 1\n"
                            "start: [1.0, 1.5, 1.57]\n", img)
    m = load_map_server(path)
    assert m.start.to_list() == pytest.approx([1.0, 1.5, 1.57])
    assert m.occupancy(0.1).occupied[25, 15]


@pytest.mark.parametrize("yaml_text, match", [
    ("image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", r"field 'image': no such file"),
    ("image: room.pgm\nresolution: -0.1\norigin: [0, 0, 0]\n", r"field 'resolution'"),
    ("image: room.pgm\norigin: [0, 0, 0]\n", "missing field 'resolution'"),
    ("image: room.pgm\nresolution: 0.1\norigin: [0, 0]\n", r"field 'origin'"),
    ("image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0.5]\n", "yaw"),
    ("image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: raw\n", "mode"),
    ("image: [room.pgm\n", "not valid YAML"),
])
def test_bad_map_server_files(tmp_path, yaml_text, match):
    path = write_map_server(tmp_path, yaml_text, room_image())
    with pytest.raises(MapError, match=match) as info:
        load_map(path)
    assert str(path) in str(info.value)


def test_aria_map_from_the_reference():
    m = load_aria_map(DATA / "triangle.map")
    assert len(m.segments) == 9
    assert_allclose(m.bounds, (0.0, 0.0, 10.26, 10.08))
    assert m.start.x == pytest.approx(5.09) and m.start.y == pytest.approx(3.58)
    assert m.start.theta == pytest.approx(math.radians(54))
    assert_allclose(m.segments[0], [4.97, 5.66, 5.22, 5.66])


def test_aria_map_with_data_points(tmp_path):
    text = ("2D-Map\nMinPos: -1000 -1000\nMaxPos: 3000 2000\nResolution: 100\n"
            "Cairn: RobotHome 0 0 90 \"\" ICON \"Home\"\nLINES\n-1000 -1000 3000 -1000\nDATA\n"
            "2050 550\n2050 650\n2150 550\n-950 1950\n")
    path = write(tmp_path, text, "pts.map")
    m = load_aria_map(path)
    assert m.start.theta == pytest.approx(math.pi / 2)
    # each point occupies the 0.1 m cell holding it; (2.05, 0.55) is in a box, (1.5, 0.5) is not
    inside = m.inside_boxes(np.array([[2.05, 0.55], [2.15, 0.65], [2.05, 0.65], [1.5, 0.5]]))
    assert inside.tolist() == [True, False, True, False]
    assert m.clearance(np.array([[0.0, 0.0]]))[0] > 0.5


@pytest.mark.parametrize("text, match", [
    ("not a map\n", "2D-Map"),
    ("2D-Map\nLINES\n1 2 3\n", "line 3"),
    ("2D-Map\nLINES\n0 0 1000 0\nDATA\n1 2 3\n", "odd number"),
    ("2D-Map\n", "neither LINES nor DATA"),
])
def test_bad_aria_maps(tmp_path, text, match):
    with pytest.raises(MapError, match=match):
        load_aria_map(write(tmp_path, text, "bad.map"))


def test_map_server_thresholds_must_be_numbers(tmp_path):
    path = write_map_server(tmp_path, "image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
                            "occupied_thresh: abc\n", room_image())
    with pytest.raises(MapError, match=r"field 'occupied_thresh': expected a number, got 'abc'"):
        load_map(path)


def test_an_aria_map_without_area_names_the_file(tmp_path):
    path = write(tmp_path, "2D-Map\nLINES\n0 0 1000 0\n", "flat.map")
    with pytest.raises(MapError, match=r"flat.map: its lines and points span 1 x 0 m"):
        load_map(path)


def test_moving_the_start_keeps_the_content_hash(tmp_path):
    a = load_map(write(tmp_path, GOOD, "a.toml"))
    b = load_map(write(tmp_path, GOOD.replace("start = [1.0, 1.0, 0.0]", "start = [1.2, 1.0, 1.0]"), "b.toml"))
    assert a.content_hash == b.content_hash and a.start != b.start


SURFACED = '''name = "w"
size = [4.0, 3.0]
start = [0.5, 0.5, 0.0]
surface = "diffuse"
boxes = [
  [2.0, 0.0, 3.0, 1.0],
  { at = [3.2, 2.0, 3.8, 2.5], surface = "smooth" },
  { at = [1.0, 2.0, 1.5, 2.5] },
]
segments = [{ at = [0.5, 1.5, 1.5, 1.5], surface = "smooth" }, [2.0, 2.0, 2.0, 2.8]]
'''


def surfaces_of(world):
    """A world's surfaces as written: (default, per box, per segment)."""
    return world.surface, world.box_surfaces, world.segment_surfaces


def test_surfaces_round_trip_through_the_toml_loader(tmp_path):
    m = load_map(write(tmp_path, SURFACED))
    assert surfaces_of(m) == ("diffuse", ("diffuse", "smooth", "diffuse"), ("smooth", "diffuse"))
    assert_allclose(m.boxes[1], [3.2, 2.0, 3.8, 2.5])
    assert_allclose(m.segments, [[0.5, 1.5, 1.5, 1.5], [2.0, 2.0, 2.0, 2.8]])
    # written back out in the schema and loaded again: the same walls and surfaces
    def item(rect, surface):
        return f'{{ at = [{", ".join(map(repr, rect.tolist()))}], surface = "{surface}" }}'
    again = write(tmp_path, "\n".join([
        'name = "w"', "size = [4.0, 3.0]", "start = [0.5, 0.5, 0.0]", f'surface = "{m.surface}"',
        "boxes = [" + ", ".join(item(b, s) for b, s in zip(m.boxes, m.box_surfaces)) + "]",
        "segments = [" + ", ".join(item(g, s) for g, s in zip(m.segments, m.segment_surfaces)) + "]",
    ]) + "\n", "again.toml")
    back = load_map(again)
    assert surfaces_of(back) == surfaces_of(m) and back.content_hash == m.content_hash
    # a world without a surface is smooth all over; the loader option replaces the default only
    assert set(load_map(write(tmp_path, GOOD)).wall_surfaces) == {"smooth"}
    painted = load_map(write(tmp_path, SURFACED), surface="smooth")
    assert surfaces_of(painted) == ("smooth", ("smooth", "smooth", "smooth"), ("smooth", "smooth"))
    assert load_map("tutorial").surface == "diffuse"
    assert set(load_map("tutorial", surface="smooth").wall_surfaces) == {"smooth"}


@pytest.mark.parametrize("text, match", [
    ('surface = "glass"\n', r"field 'surface': unknown surface 'glass'; expected one of smooth, diffuse"),
    ('boxes = [[2, 0, 3, 1], { at = [0, 0, 0.2, 0.2], surface = "bubbles" }]\n',
     r"field 'boxes\[1\]': unknown surface 'bubbles'; expected one of smooth, diffuse"),
    ('segments = [{ at = [0, 1.5, 1, 1.5], surface = 3 }]\n', r"field 'segments\[0\]': unknown surface 3"),
    ('segments = [{ at = [0, 1.5, 1, 1.5], colour = "red" }]\n', r"segments\[0\]'?: expected \{ at ="),
    ('boxes = [{ surface = "smooth" }]\n', r"boxes\[0\]'?: expected \{ at ="),
])
def test_bad_surfaces_are_one_line_errors_naming_the_box(tmp_path, text, match):
    path = write(tmp_path, 'size = [3, 2]\nstart = [1, 1, 0]\n' + text)
    with pytest.raises(MapError, match=match) as info:
        load_map(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_raster_and_aria_maps_take_a_default_surface(tmp_path):
    path = write_map_server(tmp_path, "image: room.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n", room_image())
    assert set(load_map(path).wall_surfaces) == {"smooth"}
    diffuse = load_map(path, surface="diffuse")
    assert set(diffuse.wall_surfaces) == {"diffuse"} and len(diffuse.wall_surfaces) == len(diffuse.walls)
    assert diffuse.content_hash != load_map(path).content_hash
    aria = load_aria_map(DATA / "triangle.map", surface="diffuse")
    assert set(aria.wall_surfaces) == {"diffuse"} and load_aria_map(DATA / "triangle.map").surface == "smooth"
    with pytest.raises(MapError, match=r"surface 'wax'; expected one of smooth, diffuse"):
        load_map(DATA / "triangle.map", surface="wax")


def test_every_room_of_the_office_is_reachable_through_its_door():
    from beliefbot.localization import PoseGrid

    office = load_map("office")
    free = PoseGrid(office, 160, 260, 1).free  # 10 cm cells where the Pioneer's centre may be
    reached = np.zeros_like(free)
    reached[80, 20] = True  # the corridor
    assert free[80, 20]
    while True:  # flood fill through free cells, 4-connected
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown &= free
        if (grown == reached).all():
            break
        reached = grown
    # nothing bigger than the robot's own footprint (pi 0.25^2 m^2, 20 cells) is sealed off
    assert free.sum() - reached.sum() < math.pi * 0.25 ** 2 / 0.01
    # one point in each of the nine offices is reached
    for x, y in [(3, 3), (3, 8), (3, 13), (1.5, 19.5), (3, 24), (12, 4), (12, 10), (13.5, 16), (12, 21)]:
        assert reached[int(x * 10), int(y * 10)], (x, y)


def test_load_map_reads_the_file_on_every_call(tmp_path):
    # no map is kept between calls: a caller that needs the map again passes along the Map it has
    path = tmp_path / "room.map"
    path.write_text("2D-Map\nMinPos: 0 0\nMaxPos: 2000 2000\nLINES\n0 0 1000 0\n1000 0 1000 1000\nDATA\n")
    first = load_map(path)
    assert not first.walls.flags.writeable  # immutable, so safe to pass along
    again = load_map(str(path))
    assert again is not first and again.content_hash == first.content_hash
    assert load_map(path, surface="diffuse").content_hash != first.content_hash
    # a file rewritten with the same size and modification time is still read afresh
    stat = path.stat()
    path.write_text("2D-Map\nMinPos: 0 0\nMaxPos: 2000 2000\nLINES\n0 0 1000 0\n1000 0 1000 1001\nDATA\n")
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert path.stat().st_size == stat.st_size
    assert np.isclose(load_map(path).walls[:, [1, 3]], 1.001).any()


@pytest.mark.parametrize("world, parser", [("room.map", "load_aria_map"), ("room.toml", "load_toml_world")])
def test_a_run_reads_its_map_once(tmp_path, monkeypatch, world, parser):
    """A run (its plan, the simulator it opens, the recording) parses its map file once."""
    from beliefbot.behaviors.runs import RunConfig, run
    path = tmp_path / world
    if world.endswith(".map"):
        path.write_text("2D-Map\nMinPos: 0 0\nMaxPos: 3000 2000\nLINES\n0 0 3000 0\n3000 0 3000 2000\n"
                        "3000 2000 0 2000\n0 2000 0 0\nDATA\n")
    else:
        path.write_text('name = "room"\nsize = [3.0, 2.0]\nstart = [1.0, 1.0, 0.0]\n')
    calls = []
    real = getattr(loaders, parser)

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(loaders, parser, counted)
    # the robot's world alone, and the same file named again by --world
    for config in (RunConfig(robot=f"sim:{path}"), RunConfig(robot=f"sim:{path}", world=str(path))):
        calls.clear()
        out = tmp_path / f"run-{len(list(tmp_path.iterdir()))}"
        result = run(replace(config, grid=(6, 4, 8), steps=3, update_every=1, start="map", video=False,
                             progress=False), out)
        assert result.updates and (out / "log.jsonl").exists()
        assert [Path(c) for c in calls] == [path]


def test_a_sweep_s_run_reads_its_map_once(tmp_path, monkeypatch):
    """A sweep's job (its settings, the run, the timing of its filter afterwards) parses its map once."""
    from beliefbot.behaviors.sweep import Job, execute
    (tmp_path / "room.map").write_text("2D-Map\nMinPos: 0 0\nMaxPos: 3000 2000\nLINES\n0 0 3000 0\n3000 0 3000 2000\n"
                                       "3000 2000 0 2000\n0 2000 0 0\nDATA\n")
    calls, real = [], loaders.load_aria_map
    monkeypatch.setattr(loaders, "load_aria_map",
                        lambda *args, **kwargs: calls.append(args[0]) or real(*args, **kwargs))
    fields = {"world": "room.map", "grid": [6, 4, 8], "steps": 6, "update_every": 2, "start": "map"}
    attempt = execute(Job("c000-s0000", "room", 0, 0, fields, str(tmp_path)))
    assert attempt.timing["status"] == "ok" and attempt.timing["filter_update_s"] > 0
    assert calls == [tmp_path / "room.map"]
