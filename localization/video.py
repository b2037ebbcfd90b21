"""Writing BGR frames to an mp4 that any player opens, all or nothing."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .errors import LocalizationError


class VideoError(LocalizationError):
    """A video that cannot be written: codec unavailable, frames of changing size, bad path."""


class VideoWriter:
    """An MPEG-4 (mp4v) video, written to a temporary file and moved into place on close.

    Frames are ndarray (H, W, 3) uint8 BGR, all the same size; odd sizes are padded by a pixel
    to even ones, which the codec needs. Leaving a ``with`` block by an exception discards the
    partial file, so a half-written video is never passed off as a whole one.
    """

    def __init__(self, path: str | Path, fps: float = 5.0, fourcc: str = "mp4v"):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise VideoError(f"{self.path}: expected a .mp4 file name")
        if not self.path.parent.exists():
            raise VideoError(f"{self.path}: folder {self.path.parent} does not exist")
        if not fps > 0:
            raise VideoError(f"{self.path}: fps {fps!r} must be positive")
        self.fps = float(fps)
        self._fourcc = cv2.VideoWriter_fourcc(*fourcc)
        self._tmp = self.path.with_name(f".{self.path.stem}.part.mp4")
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self.frames_written = 0

    def write(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise VideoError(f"{self.path}: frame of shape {frame.shape} {frame.dtype}; expected (H, W, 3) uint8")
        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        size = (frame.shape[1], frame.shape[0])
        if self._writer is None:
            self._writer = cv2.VideoWriter(str(self._tmp), self._fourcc, self.fps, size)
            if not self._writer.isOpened():
                self._writer = None
                raise VideoError(f"{self.path}: OpenCV cannot open an mp4v video writer")
            self._size = size
        elif size != self._size:
            raise VideoError(f"{self.path}: frame {self.frames_written} is {size[0]}x{size[1]}, "
                             f"the video is {self._size[0]}x{self._size[1]}")
        self._writer.write(np.ascontiguousarray(frame))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file and move it into place (a video with no frames is not written)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            try:
                os.replace(self._tmp, self.path)
            except OSError as exc:
                self._tmp.unlink(missing_ok=True)
                raise VideoError(f"{self.path}: cannot write the video ({exc.strerror})") from None

    def abort(self) -> None:
        """Drop the partial file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
