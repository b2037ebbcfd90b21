"""Writing output files all or nothing: a temporary file beside the target, then a rename.

Every layer writes pictures, logs' companions and tables this way, so a crash never leaves
a half-written file under the final name.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

from .errors import BeliefbotError


class OutputError(BeliefbotError):
    """An output file that cannot be written where the user asked."""


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, flush it to disk, rename it over ``path``.

    The temporary name is unique, so two processes writing the same file (two experiment
    workers caching one table, say) each move a whole file into place.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise OutputError(f"{path}: folder {path.parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Encode ``image`` (H, W, 3) uint8 BGR as PNG and move it into place atomically."""
    ok, data = cv2.imencode(".png", np.asarray(image))
    if not ok:
        raise OutputError(f"{path}: could not encode the image as PNG")
    write_bytes_atomic(path, data.tobytes())
