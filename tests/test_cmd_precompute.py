import argparse
import re

import numpy as np
import pytest

from beliefbot.localization import PoseGrid
from beliefbot.localization.range_cache import bins_cache_path
from beliefbot.localization.ranges import build_expected_ranges, expected_ranges_reference
from beliefbot.localization.sensor import quantize_ranges
from beliefbot.maps import PIONEER_3DX, load_map
from beliefbot.tools.args import parse_grid
from beliefbot.tools.cli import main


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BELIEFBOT_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.mark.parametrize("text, sizes", [("20", (20, 20, 20)), ("100x100x72", (100, 100, 72)),
                                         ("4X5x6", (4, 5, 6)), (" 7 x 8 x 9 ", (7, 8, 9))])
def test_parse_grid(text, sizes):
    assert parse_grid(text) == sizes


@pytest.mark.parametrize("text", ["", "0", "10x10", "3x4x0", "-5", "axbxc", "2.5", "1x2x3x4", "1x"])
def test_parse_grid_refuses_bad_specs(text):
    message = f"grid '{text}': expected K (a K x K x K grid) or NXxNYxNT"
    with pytest.raises(argparse.ArgumentTypeError, match=re.escape(message)):
        parse_grid(text)


def test_precompute_writes_the_table_then_finds_it(cache, capsys):
    assert main(["precompute", "--world", "tutorial", "--grid", "6x5x4"]) == 0
    out = capsys.readouterr().out
    world = load_map("tutorial")
    grid = PoseGrid(world, 6, 5, 4)
    path = bins_cache_path(world, grid)
    assert "tutorial 6x5x4: 960 rays" in out and str(path) in out
    # the table's bins, heading-major; the reference's within one bin (float32 rounding at an edge)
    bins = np.load(path)
    np.testing.assert_array_equal(bins, quantize_ranges(build_expected_ranges(world, grid), PIONEER_3DX.max_range).transpose(2, 0, 1, 3))
    reference = quantize_ranges(expected_ranges_reference(world, grid), PIONEER_3DX.max_range).transpose(2, 0, 1, 3)
    assert np.abs(bins.astype(int) - reference).max() <= 1
    assert main(["precompute", "--world", "tutorial", "--grid", "6x5x4"]) == 0
    assert capsys.readouterr().out == f"tutorial 6x5x4: already cached in {path}\n"


def test_precompute_a_map_file(cache, capsys):
    from pathlib import Path

    triangle = Path(__file__).parent / "data" / "triangle.map"
    assert main(["precompute", "--world", str(triangle), "--grid", "3"]) == 0
    assert "triangle 3x3x3: 216 rays" in capsys.readouterr().out


def test_precompute_bad_grid_is_a_one_line_usage_error(cache, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["precompute", "--world", "tutorial", "--grid", "10x10"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --grid: grid '10x10': expected K" in err
    assert not cache.exists()


def test_precompute_unknown_world_and_unwritable_cache(tmp_path, monkeypatch, capsys):
    assert main(["precompute", "--world", "nowhere", "--grid", "3"]) == 2
    assert capsys.readouterr().err.startswith("beliefbot: error: unknown world 'nowhere'")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("BELIEFBOT_CACHE", str(blocker))
    assert main(["precompute", "--world", "tutorial", "--grid", "3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("beliefbot: error: cannot write the cache") and err.count("\n") == 1
