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
