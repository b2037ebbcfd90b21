"""The report page of a run and a replay: its files, its links, its escaping, and in a real browser."""

import json
import shutil
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import av
import cv2
import numpy as np
import pytest

from beliefbot.behaviors.report import write_sweep_index
from beliefbot.tools.cli import main

FIGURES = ("error", "paths", "evidence", "sonar")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "r"
    assert main(["run", "--steps", "24", "--update-every", "3", "--seed", "2", "--kidnap-at", "12",
                 "--out", str(out)]) == 0
    return out


class Links(HTMLParser):
    """Every <img src>, <video src> and <a href> of a page, and its text."""

    def __init__(self):
        super().__init__()
        self.images, self.videos, self.anchors, self.text = [], [], [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        {"img": self.images, "video": self.videos, "a": self.anchors}.get(tag, []).append(
            a.get("src") or a.get("href"))

    def handle_data(self, data):
        self.text.append(data)


def links(page: Path) -> Links:
    parser = Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser


def probe(path: Path):
    """(codec, pixel format, width, height, frames decoded) of a video, read back by FFmpeg."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        n = sum(1 for _ in container.decode(stream))
        ctx = stream.codec_context
        return ctx.name, ctx.pix_fmt, ctx.width, ctx.height, n


def test_the_run_video_is_h264_yuv420p_with_a_frame_per_update(short_run):
    updates = json.loads((short_run / "metrics.json").read_text())["updates"]
    assert len(updates) == 1 + 24 // 3  # the first update at step 1, then every third step
    codec, pix_fmt, w, h, n = probe(short_run / "belief.mp4")
    assert (codec, pix_fmt) == ("h264", "yuv420p")
    assert w % 2 == 0 and h % 2 == 0
    assert n == len(updates)
    # the frames are the renderer's: the last one is belief.png, up to the codec's loss
    png = cv2.imread(str(short_run / "belief.png"))
    with av.open(str(short_run / "belief.mp4")) as container:
        last = [f.to_ndarray(format="bgr24") for f in container.decode(video=0)][-1]
    assert last.shape[:2] == (h, w) and png.shape[0] <= h and png.shape[1] <= w
    assert np.abs(last[:png.shape[0], :png.shape[1]].astype(int) - png).mean() < 6


def test_the_report_links_its_video_and_every_figure_which_exist(short_run):
    page = short_run / "report.html"
    found = links(page)
    assert found.videos == ["belief.mp4"]
    assert sorted(found.images) == sorted(f"report-{k}.png" for k in FIGURES)
    for src in found.images + found.videos + [a for a in found.anchors if a]:
        assert "/" not in src and (short_run / unquote(src)).is_file(), src  # relative, beside the page
    for k in FIGURES:
        image = cv2.imread(str(short_run / f"report-{k}.png"))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 300
    text = " ".join(found.text)
    summary = json.loads((short_run / "metrics.json").read_text())["summary"]
    assert f"kidnapped before update {summary['kidnap_update']}" in text  # the summary line
    for setting in ("sim:tutorial", "a ring of 8 sonars", "20 x 20 x 20", "range_beam", "every 3 steps"):
        assert setting in text


def test_a_report_page_plays_in_chromium(short_run, page, page_errors):
    page.goto((short_run / "report.html").as_uri())
    page.wait_for_function("document.querySelector('video').readyState >= 2")
    assert page.evaluate("document.querySelector('video').duration") > 0
    assert page.evaluate("document.querySelector('video').error") is None
    page.wait_for_function("[...document.images].every(i => i.complete)")
    widths = page.evaluate("[...document.images].map(i => i.naturalWidth)")
    assert len(widths) == len(FIGURES) and all(w > 0 for w in widths)
    assert page_errors == []


def test_a_replay_in_webm_gives_vp9_and_its_own_page(short_run, tmp_path, capsys):
    video = tmp_path / "again"
    assert main(["replay", str(short_run / "log.jsonl"), "--grid", "10", "--video", str(video),
                 "--video-format", "webm"]) == 0
    assert f"wrote {tmp_path / 'again.webm'}, {tmp_path / 'again.html'}" in capsys.readouterr().out
    codec, pix_fmt, w, h, n = probe(tmp_path / "again.webm")
    assert (codec, pix_fmt) == ("vp9", "yuv420p") and n == 1 + 24 // 3
    found = links(tmp_path / "again.html")
    assert found.videos == ["again.webm"]
    assert sorted(found.images) == sorted(f"again-{k}.png" for k in FIGURES)
    assert "10 x 10 x 10" in " ".join(found.text)  # the replay's grid, not the log's
    assert all((tmp_path / src).is_file() for src in found.images)


def test_a_run_in_webm(tmp_path):
    out = tmp_path / "w"
    assert main(["run", "--steps", "4", "--update-every", "2", "--no-kidnap", "--video-format", "webm",
                 "--out", str(out)]) == 0
    assert not (out / "belief.mp4").exists()
    assert probe(out / "belief.webm")[:2] == ("vp9", "yuv420p")
    assert links(out / "report.html").videos == ["belief.webm"]


def test_report_writes_an_old_runs_page_again_linking_its_mp4v_video(short_run, tmp_path, capsys):
    old = tmp_path / "old"
    old.mkdir()
    for name in ("log.jsonl", "metrics.json"):
        shutil.copy(short_run / name, old / name)
    # an old run's video: OpenCV's MPEG-4 Part 2, which browsers do not decode
    writer = cv2.VideoWriter(str(old / "belief.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 5, (64, 48))
    for _ in range(3):
        writer.write(np.zeros((48, 64, 3), np.uint8))
    writer.release()
    assert main(["report", str(old)]) == 0
    assert f"wrote {old / 'report.html'}" in capsys.readouterr().out
    found = links(old / "report.html")
    assert found.videos == ["belief.mp4"]
    assert "browsers do not play" in " ".join(found.text)
    assert all((old / src).is_file() for src in found.images) and len(found.images) == len(FIGURES)


def test_report_escapes_what_the_log_says(short_run, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    lines = (short_run / "log.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header["robot"] = 'sim:tutorial?<script>alert("x")</script>'
    (run / "log.jsonl").write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    metrics = json.loads((short_run / "metrics.json").read_text())
    metrics["summary"]["world"] = "<b>tutorial</b>"
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert main(["report", str(run)]) == 0
    html = (run / "report.html").read_text()
    assert "<script>" not in html and "<b>" not in html
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;" in html and "&lt;b&gt;tutorial&lt;/b&gt;" in html


def test_report_on_a_folder_without_a_log_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "metrics.json").write_text("{}")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no log.jsonl" in err and str(tmp_path) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]  # nothing written


def test_report_on_bad_metrics_is_a_one_line_error(short_run, tmp_path, capsys):
    shutil.copy(short_run / "log.jsonl", tmp_path / "log.jsonl")
    (tmp_path / "metrics.json").write_text('{"updates": 3}')
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "metrics.json" in err and "'updates'" in err
    assert not (tmp_path / "report.html").exists()


def test_sweep_index_links_the_runs_reports_and_figures(tmp_path):
    (tmp_path / "plots").mkdir()
    cv2.imwrite(str(tmp_path / "plots" / "error.png"), np.zeros((10, 10, 3), np.uint8))
    for run in ("c000-s0000", "c001-s0000"):
        (tmp_path / "logs" / run).mkdir(parents=True)
        (tmp_path / "logs" / run / "report.html").write_text("<!doctype html>")
    (tmp_path / "logs" / "c002-s0000").mkdir()  # a run whose report was not written is not linked
    page = write_sweep_index(tmp_path, "Sweep <s>", "", [{"condition": "a<b", "runs": 2}],
                             lambda k, v: str(v), [tmp_path / "plots" / "error.png"])
    found = links(page)
    assert found.images == ["plots/error.png"]
    assert found.anchors == ["logs/c000-s0000/report.html", "logs/c001-s0000/report.html"]
    assert "Sweep &lt;s&gt;" in page.read_text() and "a&lt;b" in page.read_text()


def test_a_run_that_stops_early_still_gets_its_report(tmp_path, monkeypatch):
    from beliefbot.behaviors.runs import RunConfig, run
    from beliefbot.behaviors.wander import AvoidAndWander

    calls = []
    original = AvoidAndWander.command

    def breaks_down(self, ranges, stalled):
        calls.append(1)
        if len(calls) == 6:
            raise RuntimeError("wheel fell off")
        return original(self, ranges, stalled)

    monkeypatch.setattr(AvoidAndWander, "command", breaks_down)
    with pytest.raises(RuntimeError, match="wheel fell off"):
        run(RunConfig(steps=20, update_every=2, progress=False, kidnap_at=None), tmp_path / "r")
    found = links(tmp_path / "r" / "report.html")
    assert found.videos == ["belief.mp4"] and len(found.images) == len(FIGURES)
    assert "stopped early (RuntimeError: wheel fell off)" in " ".join(found.text)
