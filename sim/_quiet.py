"""Import pybullet with file descriptor 1 pointed at /dev/null.

Its C extension prints a "pybullet build time" banner to stdout on import, which would end
up in every command's output and in any pipe reading it. sim/__init__ imports this first.
"""

import os
import sys


def import_pybullet_quietly() -> None:
    if "pybullet" in sys.modules:
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


import_pybullet_quietly()
