import json
import math

import numpy as np
import pytest

from beliefbot.maps import PIONEER_3DX, Pose
from beliefbot.robot import LogError, LogHeader, LogWriter, StepRecord, read_log


def header(**kw):
    return LogHeader(robot="sim:tutorial", map_name="tutorial", map_hash="abc", geometry=PIONEER_3DX,
                     step_duration_s=0.25, seed=7, **kw)


def steps(n, rng):
    out = []
    for k in range(n):
        out.append(StepRecord(t=0.25 * (k + 1), command=(0.3, -0.1 * k), odometry=Pose(0.1 * k, 0.0, 0.01 * k),
                              sonar=rng.uniform(0.1, 5.0, 8), stalled=k == 2,
                              true_pose=None if k == 1 else Pose(1 + 0.1 * k, 2.0, math.pi / 3)))
    return out


def test_round_trip_is_exact(tmp_path, rng):
    path = tmp_path / "run" / "log.jsonl"
    written = steps(4, rng)
    with LogWriter(path, header(extra={"world": "tutorial"})) as w:
        for s in written:
            w.write_step(s)
    first = json.loads(path.read_text().splitlines()[0])
    assert first["format"] == "beliefbot-log" and first["version"] == 2 and first["map"] == {
        "name": "tutorial", "hash": "abc"}
    log = read_log(path)
    assert not log.truncated and log.header.seed == 7 and log.header.extra == {"world": "tutorial"}
    assert log.header.geometry.same_as(PIONEER_3DX)
    for a, b in zip(written, log.steps):
        assert a.t == b.t and a.command == b.command and a.odometry == b.odometry and a.stalled == b.stalled
        np.testing.assert_array_equal(a.sonar, b.sonar)  # float repr round-trips bit for bit
        assert a.true_pose == b.true_pose


def test_each_line_is_flushed_as_written(tmp_path, rng):
    path = tmp_path / "log.jsonl"
    w = LogWriter(path, header())
    w.write_step(steps(1, rng)[0])
    assert len(read_log(path).steps) == 1  # readable while still open
    w.close()


def test_a_cut_off_last_line_is_reported_and_the_rest_kept(tmp_path, rng, caplog):
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        for s in steps(3, rng):
            w.write_step(s)
    text = path.read_text()
    path.write_text(text[: len(text) - 20])  # cut into the last step line
    log = read_log(path)
    assert log.truncated and len(log.steps) == 2
    assert "cut off" in caplog.text


@pytest.mark.parametrize("first, match", [
    ({"format": "other-log", "version": 1}, "format 'other-log' is not a 'beliefbot-log'"),
    ({"format": "beliefbot-log", "version": 3}, "version 3 is not supported; expected one of 1, 2"),
    ({"format": "beliefbot-log", "version": 1, "robot": "x"}, "missing header field 'map'"),
])
def test_other_formats_and_versions_are_refused(tmp_path, first, match):
    path = tmp_path / "log.jsonl"
    path.write_text(json.dumps(first) + "\n")
    with pytest.raises(LogError, match=match):
        read_log(path)


def test_malformed_lines_name_the_line(tmp_path, rng):
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        for s in steps(2, rng):
            w.write_step(s)
    lines = path.read_text().splitlines()
    bad = json.loads(lines[1])
    bad["sonar"] = bad["sonar"][:7]
    path.write_text("\n".join([lines[0], json.dumps(bad), lines[2]]) + "\n")
    with pytest.raises(LogError, match=r"line 2: field 'sonar': expected 8 ranges"):
        read_log(path)
    path.write_text("\n".join([lines[0], "{not json", lines[2]]) + "\n")
    with pytest.raises(LogError, match="line 2 is not JSON"):
        read_log(path)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(LogError, match="no such log file"):
        read_log(tmp_path / "nope.jsonl")
    (tmp_path / "empty.jsonl").write_text("")
    with pytest.raises(LogError, match="empty file"):
        read_log(tmp_path / "empty.jsonl")


def gap(step, **kw):
    from beliefbot.robot import GapRecord
    values = dict(step=step, t=1.25, duration_s=3.5, reason="tcp://x: cannot read from the robot",
                  odometry_before=Pose(0.4, 0.1, 0.2), odometry_after=Pose(0.0, 0.0, 0.0),
                  max_motion=(0.75, -0.5), attempts=2)
    values.update(kw)
    return GapRecord(**values)


def test_a_gap_is_a_line_of_its_own_kind_before_its_steps_line(tmp_path, rng):
    path = tmp_path / "log.jsonl"
    written = steps(4, rng)
    with LogWriter(path, header()) as w:
        for k, s in enumerate(written):
            if k == 2:
                w.write_gap(gap(2))
            w.write_step(s)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[3]["kind"] == "gap" and "kind" not in lines[2] and "kind" not in lines[4]
    log = read_log(path)
    assert len(log.steps) == 4 and log.gaps == [gap(2)]   # every field round-trips exactly


def test_a_version_1_log_still_reads(tmp_path, rng):
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        for s in steps(3, rng):
            w.write_step(s)
    lines = path.read_text().splitlines()
    first = json.loads(lines[0])
    first["version"] = 1
    path.write_text("\n".join([json.dumps(first)] + lines[1:]) + "\n")
    log = read_log(path)
    assert len(log.steps) == 3 and log.gaps == []


@pytest.mark.parametrize("change, match", [
    ({"step": 5}, "field 'step' is 5, but 1 steps come before it"),
    ({"duration_s": -1}, "field 'duration_s': expected seconds >= 0"),
    ({"max_motion": [1.0]}, "field 'max_motion': expected \\[forward_m, turn_rad\\]"),
    ({"odometry_after": [0, 0]}, "field 'odometry_after': expected \\[x, y, theta\\]"),
    ({"attempts": 0}, "field 'attempts': expected a positive integer"),
])
def test_a_malformed_gap_names_its_line_and_field(tmp_path, rng, change, match):
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        w.write_step(steps(1, rng)[0])
        w.write_gap(gap(1))
    lines = path.read_text().splitlines()
    bad = {**json.loads(lines[2]), **change}
    path.write_text("\n".join(lines[:2] + [json.dumps(bad)]) + "\n")
    with pytest.raises(LogError, match="line 3: gap: " + match):
        read_log(path)


def test_a_line_of_an_unknown_kind_is_skipped_with_a_warning(tmp_path, rng, caplog):
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        w.write_step(steps(1, rng)[0])
    with open(path, "a") as f:
        f.write(json.dumps({"kind": "teleport", "t": 3.0}) + "\n")
    assert len(read_log(path).steps) == 1 and "kind 'teleport'" in caplog.text


def test_a_kidnap_is_a_line_of_its_own_kind_between_its_steps(tmp_path, rng):
    from beliefbot.robot.log import KidnapRecord
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        for k, s in enumerate(steps(3, rng)):
            if k == 2:
                w.write_kidnap(KidnapRecord(2, Pose(1.5, 2.5, -0.5)))
            w.write_step(s)
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[3] == {"kind": "kidnap", "step": 2, "to": [1.5, 2.5, -0.5]}
    log = read_log(path)
    assert len(log.steps) == 3 and log.kidnaps == [KidnapRecord(2, Pose(1.5, 2.5, -0.5))]


@pytest.mark.parametrize("change, match", [
    ({"step": 0}, "field 'step' is 0, but 1 steps come before it"),
    ({"to": [1, 2]}, "field 'to': expected \\[x, y, theta\\]"),
    ({"to": None}, "field 'to': expected \\[x, y, theta\\]"),
])
def test_a_malformed_kidnap_names_its_line_and_field(tmp_path, rng, change, match):
    from beliefbot.robot.log import KidnapRecord
    path = tmp_path / "log.jsonl"
    with LogWriter(path, header()) as w:
        w.write_step(steps(1, rng)[0])
        w.write_kidnap(KidnapRecord(1, Pose(1.0, 1.0, 0.0)))
    lines = path.read_text().splitlines()
    bad = {**json.loads(lines[2]), **change}
    path.write_text("\n".join(lines[:2] + [json.dumps(bad)]) + "\n")
    with pytest.raises(LogError, match="line 3: kidnap: " + match):
        read_log(path)
