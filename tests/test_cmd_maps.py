import cv2
import numpy as np

from beliefbot.tools.cli import main


def test_maps_list(capsys):
    assert main(["maps", "list"]) == 0
    out = capsys.readouterr().out
    assert "tutorial: 5 x 5 m, 3 boxes" in out and "shannon" in out and "empty" in out


def test_maps_show_writes_a_png_with_walls_grown_obstacles_and_start(tmp_path, capsys):
    png = tmp_path / "tutorial.png"
    assert main(["maps", "show", "tutorial", "--png", str(png), "--width", "520"]) == 0
    img = cv2.imread(str(png))
    assert img.shape == (520, 520, 3)
    # 500 px for 5 m plus 10 px margins: world (x, y) -> column 10 + 100 x, row 10 + 100 (5 - y)
    def px(x, y):
        return img[int(round(10 + 100 * (5 - y))), int(round(10 + 100 * x))]
    assert (px(0.5, 4.5) < 60).all()                      # inside the corner box: wall color
    assert (px(2.55, 1.0) < 60).all()                     # the thin wall
    np.testing.assert_array_equal(px(2.8, 1.0), [200, 200, 200])  # within the radius: shaded
    np.testing.assert_array_equal(px(1.5, 1.0), [255, 255, 255])  # open floor
    b, g, r = px(0.5 + 0.25, 2.5 + 0.0).astype(int)        # the start circle's east rim: orange
    assert r > 200 and 100 < g < 180 and b < 60


def test_bad_map_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("size = [1, 1]\n")
    assert main(["maps", "show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing field 'start'" in err and str(bad) in err
    assert main(["maps", "show", "atlantis"]) == 2


def test_png_into_a_missing_folder_is_a_clear_error(tmp_path, capsys):
    assert main(["maps", "show", "empty", "--png", str(tmp_path / "no" / "x.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_maps_show_counts_walls_by_surface(tmp_path, capsys):
    world = tmp_path / "mixed.toml"
    world.write_text('name = "mixed"\nsize = [4.0, 3.0]\nstart = [1.0, 1.0, 0.0]\nsurface = "smooth"\n'
                     'boxes = [{ at = [2.0, 2.0, 3.0, 2.5], surface = "diffuse" }]\n'
                     'segments = [[0.5, 2.0, 1.5, 2.0]]\n')
    assert main(["maps", "show", str(world)]) == 0
    # by hand: 4 outer walls + 1 segment smooth, the box's 4 edges diffuse
    assert "9 walls of diffuse (4 walls), smooth (5 walls)" in capsys.readouterr().out
