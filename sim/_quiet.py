"""Import pybullet with file descriptor 2 pointed at /dev/null.

Its C extension prints a "pybullet build time" banner to stderr on import, which would end
up in every command's output, among its real messages. sim/__init__ imports this first.
"""

import os
import sys


def import_pybullet_quietly() -> None:
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


import_pybullet_quietly()
