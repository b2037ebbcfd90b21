"""pybullet, imported without its banner: ``from beliefbot.sim.bullet import p``.

pybullet's C extension prints a "pybullet build time" line to stderr when first imported,
which would land in every command's output among its real messages. This module imports it
once with file descriptor 2 pointed at /dev/null.
"""

import os
import sys


def _import_quietly():
    if "pybullet" not in sys.modules:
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
    return sys.modules["pybullet"]


p = _import_quietly()
