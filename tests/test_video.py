import struct

import av
import numpy as np
import pytest

from beliefbot.localization.video import VideoError, VideoWriter


def frames(n, h=121, w=161):
    for k in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        img[:, : 10 * (k + 1)] = (0, 0, 255)  # a red bar growing frame by frame
        yield img


def decoded(path):
    """(codec name, pixel format, width, height, average rate, every frame as BGR) read back by FFmpeg."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        ctx = stream.codec_context
        got = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
        return ctx.name, ctx.pix_fmt, ctx.width, ctx.height, stream.average_rate, got


def top_level_boxes(data: bytes) -> list[str]:
    """The ISO base media file's top-level box types in file order (ISO/IEC 14496-12, 4.2)."""
    boxes, at = [], 0
    while at + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[at:at + 8])
        if size == 1:
            size = struct.unpack(">Q", data[at + 8:at + 16])[0]
        boxes.append(kind.decode("latin-1"))
        at += size if size else len(data)
    return boxes


def test_an_h264_mp4_that_streams_with_every_frame(tmp_path):
    path = tmp_path / "belief.mp4"
    with VideoWriter(path, fps=4) as video:
        for f in frames(6):
            video.write(f)
    assert video.frames_written == 6 and path.exists()
    codec, pix_fmt, w, h, rate, got = decoded(path)
    assert (codec, pix_fmt) == ("h264", "yuv420p")
    assert (w, h) == (162, 122)  # 161 x 121 padded to even sizes
    assert rate == 4
    assert len(got) == 6
    red = got[3][60, :, 2] > 128
    assert 35 <= red.sum() <= 45  # the bar is 40 px wide in frame 3
    # the colours come back: the frame as drawn, up to the codec's loss (BT.709 both ways)
    assert np.abs(got[3][:121, :161].astype(int) - list(frames(4))[3]).mean() < 3
    boxes = top_level_boxes(path.read_bytes())
    assert boxes[0] == "ftyp" and boxes.index("moov") < boxes.index("mdat")  # faststart


def test_a_vp9_webm_by_its_suffix(tmp_path):
    path = tmp_path / "belief.webm"
    with VideoWriter(path, fps=2.5) as video:
        for f in frames(5):
            video.write(f)
    codec, pix_fmt, w, h, rate, got = decoded(path)
    assert (codec, pix_fmt, w, h) == ("vp9", "yuv420p", 162, 122)
    assert path.read_bytes()[:4] == b"\x1a\x45\xdf\xa3"  # an EBML (Matroska/WebM) header
    assert len(got) == 5
    red = got[1][60, :, 2] > 128
    assert 15 <= red.sum() <= 25  # 20 px in frame 1


def test_an_exception_leaves_no_partial_video(tmp_path):
    path = tmp_path / "belief.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(path) as video:
            video.write(next(frames(1)))
            raise RuntimeError("run died")
    assert list(tmp_path.iterdir()) == []


def test_no_frames_no_file(tmp_path):
    with VideoWriter(tmp_path / "v.webm"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_bad_frames_and_paths(tmp_path):
    video = VideoWriter(tmp_path / "v.mp4")
    video.write(next(frames(1)))
    with pytest.raises(VideoError, match="frame 1 is 82x62, the video is 162x122"):
        video.write(np.zeros((62, 82, 3), np.uint8))
    with pytest.raises(VideoError, match=r"expected \(H, W, 3\) uint8"):
        video.write(np.zeros((62, 82), np.uint8))
    video.abort()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(VideoError, match=r"expected a \.mp4 or \.webm"):
        VideoWriter(tmp_path / "v.avi")
    with pytest.raises(VideoError, match="does not exist"):
        VideoWriter(tmp_path / "no" / "v.mp4")
