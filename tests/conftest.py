import os

import numpy as np
import pytest

from beliefbot.tools.cli import set_up_process


# the test process sets itself up as the beliefbot command does (passive OpenMP waits)
set_up_process()


@pytest.fixture(autouse=True, scope="session")
def _private_table_cache(tmp_path_factory):
    """Expected-range tables go to a cache of this test session's own, not ~/.cache/beliefbot."""
    saved = os.environ.get("BELIEFBOT_CACHE")
    os.environ["BELIEFBOT_CACHE"] = str(tmp_path_factory.mktemp("beliefbot-cache"))
    yield
    if saved is None:
        os.environ.pop("BELIEFBOT_CACHE", None)
    else:
        os.environ["BELIEFBOT_CACHE"] = saved


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# a real Chromium for the pages' tests (tests/browser.py)
from browser import browser, page, page_errors  # noqa: E402,F401


@pytest.fixture(scope="session")
def emulator_host():
    """Emulators served by a process of their own (tests/emulator_process.py), for the tests
    that drive one end to end; spawned once per session."""
    from emulator_process import EmulatorHost

    host = EmulatorHost()
    yield host
    host.close()


def pytest_configure(config):
    """Under pytest-xdist (-n), the controller compiles numba's kernels before the workers
    start, so that they load them from the cache rather than each compile them
    (tests/numba_warmup.py); a warm cache makes this a few seconds."""
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput"):
        from numba_warmup import compile_in_two_processes

        compile_in_two_processes()
