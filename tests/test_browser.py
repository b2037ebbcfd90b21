"""The browser fixture itself: it drives a real Chromium and catches what a page gets wrong."""

import cv2
import numpy as np


def test_page_loads_a_file_from_disk_with_its_image(page, page_errors, tmp_path):
    # a 24x16 image drawn here, so the width the browser reports is known independently
    cv2.imwrite(str(tmp_path / "dot.png"), np.full((16, 24, 3), 200, np.uint8))
    (tmp_path / "index.html").write_text('<!doctype html><title>t</title><img id="i" src="dot.png">')
    page.goto((tmp_path / "index.html").as_uri())
    page.wait_for_function("document.getElementById('i').complete")
    assert page.evaluate("document.getElementById('i').naturalWidth") == 24
    assert page_errors == []


def test_page_errors_collects_console_errors_exceptions_and_missing_files(page, page_errors, tmp_path):
    (tmp_path / "index.html").write_text(
        '<!doctype html><title>t</title><img src="missing.png">'
        '<script>console.error("boom"); throw new Error("bang")</script>')
    page.goto((tmp_path / "index.html").as_uri())
    page.wait_for_function("document.readyState === 'complete'")
    text = "\n".join(page_errors)
    assert "boom" in text
    assert "bang" in text
    assert "missing.png" in text
