import os
import stat
import threading

import cv2
import numpy as np
import pytest

from beliefbot.maps.files import OutputError, write_bytes_atomic, write_png, write_text_atomic


def test_writes_whole_files_and_leaves_no_temporaries(tmp_path):
    target = tmp_path / "a.txt"
    write_text_atomic(target, "first")
    write_text_atomic(target, "second")
    assert target.read_text() == "second"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_concurrent_writers_each_move_a_whole_file(tmp_path):
    target = tmp_path / "table.bin"
    payloads = [bytes([k]) * 2_000_000 for k in range(6)]
    threads = [threading.Thread(target=write_bytes_atomic, args=(target, p)) for p in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert target.read_bytes() in payloads  # one writer's whole file, never a mix
    assert [p.name for p in tmp_path.iterdir()] == ["table.bin"]


def test_png_round_trip_and_errors(tmp_path):
    img = np.zeros((10, 20, 3), np.uint8)
    img[:, :5] = (0, 0, 255)
    write_png(tmp_path / "x.png", img)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "x.png")), img)
    with pytest.raises(OutputError, match="does not exist"):
        write_png(tmp_path / "missing" / "x.png", img)


@pytest.fixture
def umask():
    """os.umask, with the caller's umask restored after the test."""
    previous = os.umask(0o022)
    yield os.umask
    os.umask(previous)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077, 0o002])
def test_new_files_get_the_permissions_a_plain_write_would(tmp_path, umask, mask):
    umask(mask)
    plain = tmp_path / "plain.txt"
    plain.write_text("x")  # what open(path, "w") gives under this umask
    write_text_atomic(tmp_path / "atomic.txt", "x")
    write_png(tmp_path / "atomic.png", np.zeros((2, 2, 3), np.uint8))
    expected = 0o666 & ~mask
    assert stat.S_IMODE(plain.stat().st_mode) == expected
    for name in ("atomic.txt", "atomic.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == expected, name


def test_rewriting_keeps_an_existing_files_mode(tmp_path, umask):
    umask(0o022)
    target = tmp_path / "metrics.json"
    target.write_text("{}")
    target.chmod(0o640)
    write_text_atomic(target, "{}\n")
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert target.read_text() == "{}\n"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
