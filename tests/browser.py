"""A real Chromium for tests, driven by Playwright.

Playwright's own browser download is not reachable from every machine this suite runs on, so
the browser is the system's Chromium (Debian's ``chromium`` package, which ``make test``
installs when it is missing) at ``CHROMIUM`` or ``$BELIEFBOT_CHROMIUM``. A missing browser is
a test failure naming the binary, not a skip: a skipped browser test would pass silently on a
machine that cannot check what it claims.

Fixtures (imported by conftest.py, so every test file can ask for them):

- ``browser``: one headless Chromium for the whole session.
- ``page``: a fresh page (its own context: no shared cache or storage between tests) whose
  console errors, uncaught exceptions and failed requests are collected in ``page_errors``.
- ``page_errors``: that list of one-line strings; a test asserts it is empty.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path(os.environ.get("BELIEFBOT_CHROMIUM", "/usr/bin/chromium"))

#: headless, no sandbox (tests run as root in CI), and nothing that reaches the network by
#: itself (updates, sync, QUIC probes), so a page's traffic is only what the page asks for.
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]

#: milliseconds Playwright waits for a page action before failing it; generous, because the
#: machine running the suite may be busy, and a wait ends as soon as its condition holds.
TIMEOUT_MS = 60_000


@pytest.fixture(scope="session")
def browser():
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM}: no Chromium here; `make test` installs Debian's chromium "
                    f"(or set BELIEFBOT_CHROMIUM to a Chromium binary)", pytrace=False)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                      headless=True, timeout=TIMEOUT_MS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def page_errors() -> list[str]:
    return []


@pytest.fixture
def page(browser, page_errors):
    context = browser.new_context()
    context.set_default_timeout(TIMEOUT_MS)
    tab = context.new_page()
    tab.on("console", lambda msg: page_errors.append(f"console {msg.type}: {msg.text}")
           if msg.type == "error" else None)
    tab.on("pageerror", lambda exc: page_errors.append(f"uncaught: {exc}"))
    tab.on("requestfailed", lambda req: page_errors.append(
        f"request failed: {req.url} ({req.failure})"))
    try:
        yield tab
    finally:
        context.close()
