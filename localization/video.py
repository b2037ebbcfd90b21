"""Writing BGR frames to a video a browser plays, all or nothing.

Two formats, chosen by the file's suffix, both encoded by FFmpeg through PyAV:

- ``.mp4``: H.264 (libx264, preset veryfast, CRF 23), yuv420p, with the index at the front of
  the file (``movflags=faststart``) so a browser starts playing before it has the whole file;
- ``.webm``: VP9 (libvpx-vp9, constant quality, CRF 32, realtime speed), yuv420p.

Both are what Chromium, Firefox and Safari decode in a ``<video>`` element; OpenCV's ``mp4v``
(MPEG-4 Part 2), written here before, is not.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from .errors import LocalizationError

#: video formats by file suffix: (container, encoder, encoder options)
FORMATS = {
    "mp4": ("mp4", "libx264", {"preset": "veryfast", "crf": "23"}),
    "webm": ("webm", "libvpx-vp9", {"crf": "32", "b": "0", "deadline": "realtime", "cpu-used": "8",
                                   "row-mt": "1"}),
}
#: what each format's file holds, as ffprobe names the codec
CODEC_NAMES = {"mp4": "h264", "webm": "vp9"}
#: FFmpeg's codes: AVColorSpace 6 is SMPTE 170M (BT.601's matrix); AVColorPrimaries and
#: AVColorTransferCharacteristic 1 are BT.709's (sRGB's primaries); AVColorRange 1 is TV, 16-235
_BT601_MATRIX, _BT709, _TV_RANGE = 6, 1, 1
#: container options: the mp4's index (moov) before its frames
_CONTAINER_OPTIONS = {"mp4": {"movflags": "+faststart"}, "webm": {}}


class VideoError(LocalizationError):
    """A video that cannot be written: codec unavailable, frames of changing size, bad path."""


def video_format(path: str | Path) -> str:
    """The format a video file name asks for ("mp4" or "webm"), from its suffix."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FORMATS:
        raise VideoError(f"{path}: expected a .mp4 or .webm file name")
    return suffix


def video_codec(path: str | Path) -> str | None:
    """The codec of a video file's first video stream as FFmpeg names it ("h264", "vp9",
    "mpeg4" for OpenCV's mp4v...); None if FFmpeg cannot read one."""
    import av

    try:
        with av.open(str(path)) as container:
            return container.streams.video[0].codec_context.name
    except (av.FFmpegError, IndexError, OSError):
        return None


class VideoWriter:
    """An H.264 .mp4 or a VP9 .webm (by the path's suffix), written to a temporary file and moved
    into place on close.

    Frames are ndarray (H, W, 3) uint8 BGR, all the same size; odd sizes are padded by a pixel
    to even ones, which yuv420p needs (its colour planes are half the size each way). ``fps``
    is frames per second of playback. Leaving a ``with`` block by an exception discards the
    partial file, so a half-written video is never passed off as a whole one.
    """

    def __init__(self, path: str | Path, fps: float = 5.0):
        self.path = Path(path)
        self.format = video_format(self.path)
        if not self.path.parent.exists():
            raise VideoError(f"{self.path}: folder {self.path.parent} does not exist")
        if not fps > 0:
            raise VideoError(f"{self.path}: fps {fps!r} must be positive")
        self.fps = float(fps)
        self._tmp = self.path.with_name(f".{self.path.stem}.part{self.path.suffix}")
        self._container = None
        self._stream = None
        self._size: tuple[int, int] | None = None
        self.frames_written = 0

    def _open(self, width: int, height: int) -> None:
        import av  # FFmpeg is loaded only by a process that writes a video

        container_format, encoder, options = FORMATS[self.format]
        try:
            self._container = av.open(str(self._tmp), "w", format=container_format,
                                      options=_CONTAINER_OPTIONS[self.format])
            # frames are numbered 0, 1, 2...: a time base of 1/fps makes frame k play at k / fps
            rate = Fraction(self.fps).limit_denominator(1001)
            self._stream = self._container.add_stream(encoder, rate=rate, options=dict(options))
            self._stream.width, self._stream.height = width, height
            self._stream.pix_fmt = "yuv420p"
            # the matrix and range the frames are converted with, said in the stream, so that a
            # player converts back with the same ones
            ctx = self._stream.codec_context
            ctx.colorspace, ctx.color_range = _BT601_MATRIX, _TV_RANGE
            ctx.color_primaries = ctx.color_trc = _BT709
        except (av.FFmpegError, ValueError) as exc:
            self.abort()
            raise VideoError(f"{self.path}: FFmpeg cannot open a {encoder} {container_format} writer ({exc})") from None

    def write(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame of shape {frame.shape} {frame.dtype}; expected (H, W, 3) uint8")
        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        size = (frame.shape[1], frame.shape[0])
        if self._container is None:
            self._open(*size)
            self._size = size
        elif size != self._size:
            raise VideoError(f"{self.path}: frame {self.frames_written} is {size[0]}x{size[1]}, "
                             f"the video is {self._size[0]}x{self._size[1]}")
        import av

        # OpenCV's BGR to I420 (BT.601 matrix, TV range 16-235, chroma averaged over 2x2) is
        # several times faster than swscale's, whose unscaled BT.601 path also tints white to
        # (250, 253, 251); the I420 planes are yuv420p's layout, so PyAV takes them as they are
        planes = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_BGR2YUV_I420)
        picture = av.VideoFrame.from_ndarray(planes, format="yuv420p")
        picture.pts = self.frames_written
        self._container.mux(self._stream.encode(picture))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file and move it into place (a video with no frames is not written)."""
        if self._container is None:
            return
        try:
            self._container.mux(self._stream.encode(None))  # the frames the encoder still holds
            self._container.close()
        except Exception as exc:  # FFmpeg's own errors, or the disk's (full, removed)
            self.abort()
            raise VideoError(f"{self.path}: cannot finish the video ({exc})") from None
        self._container = self._stream = None
        try:
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self._tmp.unlink(missing_ok=True)
            raise VideoError(f"{self.path}: cannot write the video ({exc.strerror})") from None

    def abort(self) -> None:
        """Drop the partial file."""
        if self._container is not None:
            try:
                self._container.close()
            except Exception:  # the file is being thrown away; its trailer does not matter
                pass
            self._container = self._stream = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
