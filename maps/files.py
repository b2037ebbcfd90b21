"""Writing output files all or nothing: a temporary file beside the target, then a rename.

Every layer writes pictures, logs' companions and tables this way, so a crash never leaves
a half-written file under the final name.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

import cv2
import numpy as np

from .errors import BeliefbotError


class OutputError(BeliefbotError):
    """An output file that cannot be written where the user asked."""


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, flush it to disk, rename it over ``path``.

    The temporary name is unique, so two processes writing the same file (two experiment
    workers caching one table, say) each move a whole file into place. The file gets the
    permissions a plain ``open(path, "w")`` would give it: an existing file's mode, else 0666
    less the umask (not mkstemp's 0600).
    """
    with AtomicFile(path) as f:
        f.write(data)


class AtomicFile:
    """A file written piece by piece beside ``path`` and renamed over it, whole, on ``commit``.

    ``with AtomicFile(path) as f: f.write(...)`` commits when the block ends normally and
    discards the temporary file when it raises. Permissions as ``write_bytes_atomic``'s.
    Errors are OutputError naming the path.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise OutputError(f"{self.path}: folder {self.path.parent} does not exist")
        fd, self._tmp = _create_beside(self.path)
        self._file = os.fdopen(fd, "wb")

    def write(self, data) -> None:
        try:
            self._file.write(data)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.path}: cannot write ({exc.strerror})") from None

    def commit(self) -> None:
        """Flush to disk and move the file into place."""
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.path)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.path}: cannot write ({exc.strerror})") from None

    def discard(self) -> None:
        """Drop the temporary file (nothing is moved into place); safe to call more than once."""
        if not self._file.closed:
            self._file.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()


def _create_beside(path: Path) -> tuple[int, Path]:
    """A new, uniquely named file beside ``path``, open for writing: (descriptor, its path)."""
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.part"
        try:
            # O_EXCL: never another writer's file; 0o666: the kernel applies the umask itself,
            # without the process-wide os.umask() dance that races with other threads
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
        if mode is not None:
            try:
                os.fchmod(fd, mode)
            except OSError:
                os.close(fd)
                tmp.unlink(missing_ok=True)
                raise
        return fd, tmp
    raise OutputError(f"{path}: cannot write (no free temporary name beside it)")


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Encode ``image`` (H, W, 3) uint8 BGR as PNG and move it into place atomically."""
    ok, data = cv2.imencode(".png", np.asarray(image))
    if not ok:
        raise OutputError(f"{path}: could not encode the image as PNG")
    write_bytes_atomic(path, data.tobytes())
