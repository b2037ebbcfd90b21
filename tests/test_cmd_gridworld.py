import av
import cv2
import numpy as np
import pytest

from beliefbot.tools.cli import main


def test_moves_print_the_belief_after_each_half(capsys):
    assert main(["gridworld", "w51pp", "--moves", "east east", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("w51pp: 5x1, green at (2, 0), robot at (0, 0); perfect sensor, perfect motion.\n")
    assert "y=0 | white white green white white" in out
    assert "east: the robot is now at (1, 0); belief after the move:" in out
    assert "y=0 | 0.000 0.250 0.000 0.250 0.500" in out
    assert "it sees green; belief after the observation:" in out
    assert out.rstrip().endswith("after 2 moves the robot is at (2, 0); the most likely square is (2, 0) (1.000)")


def test_quiet_prints_only_the_last_line(capsys):
    assert main(["gridworld", "w51ns", "--moves", "east", "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].startswith("after 1 move the robot is at (1, 0)")


def test_png_and_video(tmp_path, capsys):
    png, mp4 = tmp_path / "last.png", tmp_path / "run.mp4"
    assert main(["gridworld", "w201pp", "--moves", "east east east", "--seed", "2", "--quiet",
                 "--png", str(png), "--video", str(mp4), "--cell", "32"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {mp4} (7 frames)" in out and f"wrote {png}" in out
    img = cv2.imread(str(png))
    assert img.shape == (20 + 32, 20 * 32, 3)
    with av.open(str(mp4)) as container:
        assert container.streams.video[0].codec_context.name == "h264"
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]
    assert len(frames) == 7  # the start, then two frames a move
    assert frames[-1].shape == (52, 640, 3)
    # the last frame is the final belief's picture, up to the codec's loss (sharp cell edges and
    # text cost H.264 a few levels on average), and closer to it than the start's frame is
    loss = [np.abs(f.astype(int) - img).mean() for f in frames]
    assert loss[-1] < 8 and loss[-1] < loss[0]


def test_a_webm_video(tmp_path, capsys):
    webm = tmp_path / "run.webm"
    assert main(["gridworld", "w51pp", "--moves", "east", "--quiet", "--video", str(webm), "--cell", "32"]) == 0
    with av.open(str(webm)) as container:
        assert container.streams.video[0].codec_context.name == "vp9"
        assert sum(1 for _ in container.decode(video=0)) == 3


def test_same_seed_same_output(capsys):
    args = ["gridworld", "w51na", "--moves", "east east west stay east", "--seed", "9"]
    main(args)
    first = capsys.readouterr().out
    main(args)
    assert capsys.readouterr().out == first


@pytest.mark.parametrize("args, message", [
    (["w99"], "beliefbot: error: unknown world 'w99'; expected one of: w51pp, w201pp, w51ns, w51na"),
    (["w51pp", "--moves", "east up"], "beliefbot: error: unknown move 'up'"),
    (["w51pp", "--video", "run.avi"], "beliefbot: error: run.avi: expected a .mp4 or .webm file name"),
])
def test_mistakes_are_one_line_and_exit_2(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["gridworld", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_a_bad_move_writes_no_video(tmp_path, capsys):
    mp4 = tmp_path / "run.mp4"
    assert main(["gridworld", "w51pp", "--moves", "east jump", "--video", str(mp4)]) == 2
    assert not mp4.exists() and list(tmp_path.iterdir()) == []


def test_help_lists_the_worlds_and_their_noise(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["gridworld", "--help"])
    assert exit.value.code == 0
    out = capsys.readouterr().out
    assert "w51ns   5x1 as w51pp; noisy sensor (true color 0.8, each other color 0.05), perfect motion." in out
    assert "w51na   5x1 as w51pp; perfect sensor, noisy motion (intended square 0.8" in out
    assert "lighter = more likely" in out
