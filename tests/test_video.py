import cv2
import numpy as np
import pytest

from beliefbot.localization.video import VideoError, VideoWriter


def frames(n, h=121, w=161):
    for k in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        img[:, : 10 * (k + 1)] = (0, 0, 255)  # a red bar growing frame by frame
        yield img


def test_an_mp4_that_opencv_reads_back(tmp_path):
    path = tmp_path / "belief.mp4"
    with VideoWriter(path, fps=4) as video:
        for f in frames(6):
            video.write(f)
    assert video.frames_written == 6 and path.exists()
    assert path.read_bytes()[4:8] == b"ftyp"  # an ISO base media (MP4) file
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (162, 122)
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f)
    assert len(got) == 6
    red = got[3][60, :, 2] > 128
    assert 35 <= red.sum() <= 45  # the bar is 40 px wide in frame 3


def test_an_exception_leaves_no_partial_video(tmp_path):
    path = tmp_path / "belief.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(path) as video:
            video.write(next(frames(1)))
            raise RuntimeError("run died")
    assert list(tmp_path.iterdir()) == []


def test_bad_frames_and_paths(tmp_path):
    video = VideoWriter(tmp_path / "v.mp4")
    video.write(next(frames(1)))
    with pytest.raises(VideoError, match="frame 1 is 82x62, the video is 162x122"):
        video.write(np.zeros((62, 82, 3), np.uint8))
    with pytest.raises(VideoError, match=r"expected \(H, W, 3\) uint8"):
        video.write(np.zeros((62, 82), np.uint8))
    video.abort()
    with pytest.raises(VideoError, match="expected a .mp4"):
        VideoWriter(tmp_path / "v.avi")
    with pytest.raises(VideoError, match="does not exist"):
        VideoWriter(tmp_path / "no" / "v.mp4")
