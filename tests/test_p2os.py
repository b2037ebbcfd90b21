"""P2OS frames, packets and commands, against the reference's bytes and a real ARIA<->AMRISim
capture."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from fake_pioneer import TURNING_CAPTURE, aria_poses, read_capture

from beliefbot.robot.errors import RobotError
from beliefbot.robot.p2os import (
    SUBCLASS_FACTORS, Cmd, CommandPacket, ConfigPacket, OdometryTracker, P2OSError, PacketReader,
    RobotIdentity, Sip, SonarReading, checksum, decode_command, decode_config, decode_sip,
    decode_sync2, encode_command, encode_config, encode_sip, encode_sync2, factors_for, frame,
    position_units, split_vel2, vel2_arg, wrap_delta,
)

P3DX = SUBCLASS_FACTORS["p3dx"]

CAPTURED = read_capture()
TO_ROBOT = [c for c in CAPTURED if c.direction == "C->S"]
FROM_ROBOT = [c for c in CAPTURED if c.direction == "S->C"]
SIPS = [c for c in FROM_ROBOT if c.kind == 0x32]


def payload_of(raw: bytes) -> bytes:
    return raw[3:-2]


# --- layer 1: frames ------------------------------------------------------------------------


def test_capture_is_what_this_file_expects():
    assert len(CAPTURED) == 48
    assert len(SIPS) == 20 and all(c.count == 86 for c in SIPS)
    assert all(c.count == len(c.raw) - 3 for c in CAPTURED)


@pytest.mark.parametrize("payload, expected", [
    (b"\x00", "fafb03000000"),                  # SYNC0
    (b"\x01", "fafb03010001"),                  # SYNC1
    (b"\x02", "fafb03020002"),                  # SYNC2
    (b"\x04\x3b\x01\x00", "fafb06043b0100053b"),  # ENABLE 1
    (b"\x0b\x3b\xc8\x00", "fafb060b3bc800d33b"),  # VEL +200
])
def test_reference_worked_frames(payload, expected):
    assert frame(payload).hex() == expected


def test_checksum_by_hand_odd_and_even():
    # even: 0x0102 + 0x0304 = 0x0406; pairs are big-endian
    assert checksum(bytes([1, 2, 3, 4])) == 0x0406
    # odd: 0x0241 + 0x4d -> the last byte is XORed into the low byte, not added or shifted
    assert checksum(bytes([0x02, 0x41, 0x4D])) == 0x0241 ^ 0x4D == 0x020C
    assert checksum(bytes([0xFF, 0xFF, 0x01])) == 0xFFFF ^ 0x01
    # the sum keeps 16 bits: 0xFFFF + 0x0002 = 0x10001 -> 0x0001
    assert checksum(bytes([0xFF, 0xFF, 0x00, 0x02])) == 0x0001
    # the public-driver bug of treating an odd payload as even (padding a zero) differs
    assert checksum(b"\x01") == 0x0001   # not 0x0100


def test_every_capture_checksum_verifies():
    for c in CAPTURED:
        payload = payload_of(c.raw)
        assert checksum(payload) == int.from_bytes(c.raw[-2:], "big"), c
        assert frame(payload) == c.raw


def test_reader_finds_every_capture_frame_in_one_piece_and_byte_by_byte():
    for direction in ("C->S", "S->C"):
        frames = [c.raw for c in CAPTURED if c.direction == direction]
        stream = b"".join(frames)
        whole = PacketReader()
        assert whole.feed(stream) == [payload_of(f) for f in frames]
        single = PacketReader()
        found = [p for i in range(len(stream)) for p in single.feed(stream[i:i + 1])]
        assert found == [payload_of(f) for f in frames]
        assert single.stats == whole.stats
        assert whole.stats.packets == len(frames) and whole.stats.garbage_bytes == 0


def test_reader_rejects_a_checksum_whose_last_byte_alone_matches():
    good = frame(b"\x0b\x3b\xc8\x00")  # checksum d3 3b
    wrong_high = good[:-2] + bytes([good[-2] ^ 0x10]) + good[-1:]
    reader = PacketReader()
    assert reader.feed(wrong_high + good) == [payload_of(good)]
    assert reader.stats.bad_checksums == 1


def test_reader_counts_each_kind_of_damage():
    a, b = frame(b"\x32" + bytes(range(40))), frame(b"\x02AMRISim\0")
    reader = PacketReader()
    stream = (b"\x00\x11garbage" + a[:20] + b                 # a truncated by b
              + b"\xfa\xfb\xff" + a                            # an oversize count, then a
              + b"\xfa\xfb\x02" + b                            # a count too small for a packet
              + a[:-1] + bytes([a[-1] ^ 1]) + b)               # a bad checksum
    found = reader.feed(stream)
    assert found == [payload_of(b), payload_of(a), payload_of(b), payload_of(b)]
    s = reader.stats
    assert (s.packets, s.truncated, s.bad_counts, s.bad_checksums) == (4, 1, 2, 1)
    assert len(stream) == sum(len(frame(p)) for p in found) + s.garbage_bytes + reader.pending


def test_reader_keeps_a_split_header():
    b = frame(b"\x00")
    reader = PacketReader()
    assert reader.feed(b"xx\xfa") == [] and reader.pending == 1
    assert reader.feed(b[1:]) == [b"\x00"]
    assert reader.stats.garbage_bytes == 2


def test_reader_max_payload_is_configurable():
    big = frame(bytes(230))
    assert PacketReader().feed(big) == []
    assert PacketReader(max_payload=249).feed(big) == [bytes(230)]


payloads = st.binary(min_size=1, max_size=200)
no_header_garbage = st.binary(max_size=30).map(lambda b: b.replace(b"\xfa", b"\x00"))


@st.composite
def damaged_streams(draw):
    """(stream, intact payloads in order): packets, some corrupted or truncated, garbage between."""
    intact, parts = [], []
    for payload in draw(st.lists(payloads, max_size=12)):
        raw = frame(payload)
        damage = draw(st.sampled_from(["none", "none", "flip", "truncate", "header"]))
        if damage == "none":
            intact.append(payload)
        elif damage == "flip":
            i = draw(st.integers(3, len(raw) - 1))
            raw = raw[:i] + bytes([raw[i] ^ draw(st.integers(1, 255))]) + raw[i + 1:]
        elif damage == "truncate":
            raw = raw[:draw(st.integers(0, len(raw) - 1))]
        else:  # a stray header with any count
            raw = b"\xfa\xfb" + bytes([draw(st.integers(0, 255))])
        parts.append(raw)
        parts.append(draw(no_header_garbage))
    # enough quiet bytes at the end to settle any span that claims more than it holds
    parts.append(bytes(PacketReader().max_count + 3))
    return b"".join(parts), intact


def is_subsequence(needles: list, haystack: list) -> bool:
    it = iter(haystack)
    return all(any(n == h for h in it) for n in needles)


@settings(derandomize=True, max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(damaged_streams(), st.lists(st.integers(1, 64), max_size=20))
def test_reader_recovers_every_intact_packet(case, cuts):
    stream, intact = case
    reader = PacketReader()
    found, pos = [], 0
    for cut in cuts:
        found += reader.feed(stream[pos:pos + cut])
        pos += cut
    found += reader.feed(stream[pos:])
    assert is_subsequence(intact, found)
    assert reader.pending == 0
    assert len(stream) == sum(len(frame(p)) for p in found) + reader.stats.garbage_bytes
    assert reader.stats.packets == len(found)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=10))
def test_reader_never_raises_on_any_bytes(chunks):
    reader = PacketReader()
    found = [p for chunk in chunks for p in reader.feed(chunk)]
    fed = sum(map(len, chunks))
    assert fed == sum(len(frame(p)) for p in found) + reader.stats.garbage_bytes + reader.pending
    stream = b"".join(chunks)
    assert all(1 <= len(p) <= 200 and frame(p) in stream for p in found)


# --- layer 3: commands ------------------------------------------------------------------------

# Every client frame in the capture, read by hand: (command, argument)
CAPTURE_COMMANDS = [
    (0, None), (1, None), (2, None), (Cmd.OPEN, 1), (Cmd.CONFIG, 1), (0x3E, 1), (Cmd.ENABLE, 1),
    (Cmd.SETV, 3000), (Cmd.SETA, 300), (Cmd.SETA, -300), (Cmd.SETRV, 150), (Cmd.SETRA, 100),
    (Cmd.SETRA, -100), (Cmd.PULSE, None), (Cmd.VEL, 200), (Cmd.RVEL, 0), (Cmd.VEL, 200),
    (Cmd.RVEL, 0), (Cmd.VEL, 0), (Cmd.RVEL, 0), (Cmd.VEL, 0), (Cmd.RVEL, 0), (Cmd.ENABLE, 0),
    (Cmd.CLOSE, 1),
]


def test_every_capture_command_encodes_byte_for_byte():
    assert len(TO_ROBOT) == len(CAPTURE_COMMANDS)
    for c, (number, arg) in zip(TO_ROBOT, CAPTURE_COMMANDS, strict=True):
        assert encode_command(number, arg) == c.raw, (c.t, number, arg)
        assert decode_command(payload_of(c.raw)) == CommandPacket(number, arg)


def test_negative_argument_is_its_magnitude_behind_0x1b():
    assert encode_command(Cmd.SETA, -300).hex() == "fafb06051b2c01311c"
    assert encode_command(Cmd.VEL, -200).hex()[6:14] == "0b1bc800"
    assert encode_command(Cmd.RVEL, -32768)[4:7] == b"\x1b\x00\x80"


def test_string_argument_has_length_byte():
    payload = encode_command(50, "hi")[3:-2]
    assert payload == bytes([50, 0x2B, 2]) + b"hi"
    assert decode_command(payload) == CommandPacket(50, b"hi")


def test_command_argument_errors_are_p2os_errors():
    with pytest.raises(P2OSError, match="signed 16-bit"):
        encode_command(Cmd.VEL, 40000)
    with pytest.raises(P2OSError, match="not an int"):
        encode_command(Cmd.VEL, 1.5)
    with pytest.raises(P2OSError, match="unknown argument type 0x99"):
        decode_command(bytes([11, 0x99, 0, 0]))
    with pytest.raises(P2OSError, match="cut short"):
        decode_command(bytes([11, 0x3B, 1]))
    assert issubclass(P2OSError, RobotError)


def test_vel2_packs_left_high_right_low_as_aria_com2bytes():
    # ARIA: comInt(VEL2, ((left & 0xff) << 8) + (right & 0xff)) as a short: -1, 2 -> 0xff02 -> -254
    assert vel2_arg(-1, 2) == -254
    assert encode_command(Cmd.VEL2, vel2_arg(-1, 2))[3:7] == bytes([32, 0x1B, 0xFE, 0x00])
    assert vel2_arg(10, 5) == 0x0A05
    for left, right in [(-128, 127), (0, -1), (127, -128), (5, 5)]:
        assert split_vel2(vel2_arg(left, right)) == (left, right)
    with pytest.raises(P2OSError, match="left wheel speed 200"):
        vel2_arg(200, 0)


# --- layer 2: robot packets ---------------------------------------------------------------------


def test_factors_follow_the_reference_table():
    assert (P3DX.dist_mm, P3DX.angle_rad, P3DX.vel, P3DX.range_mm, P3DX.diff) == \
        (0.485, 0.001534, 1.0, 1.0, 0.0056)
    p2 = SUBCLASS_FACTORS["p2dx"]
    assert (p2.dist_mm, p2.range_mm) == (0.84, 0.268)
    amigo = SUBCLASS_FACTORS["amigo"]
    assert (amigo.dist_mm, amigo.vel, amigo.diff) == (0.5083, 0.6154, 0.011)
    assert factors_for(" P3DX ") == P3DX
    with pytest.raises(P2OSError, match="subclass 'p3at-sh' has no known conversion factors"):
        factors_for("p3at-sh")


def test_sync_replies_of_the_capture():
    echoes = [c for c in FROM_ROBOT if c.kind in (0, 1)]
    assert [payload_of(c.raw) for c in echoes] == [b"\x00", b"\x01"]
    sync2 = next(c for c in FROM_ROBOT if c.kind == 2)
    identity = decode_sync2(payload_of(sync2.raw))
    assert identity == RobotIdentity("AMRISim", "Pioneer", "p3dx")
    assert frame(encode_sync2(identity)) == sync2.raw


def test_sync2_with_missing_strings_reads_them_empty():
    assert decode_sync2(b"\x02robot\0") == RobotIdentity("robot", "", "")
    with pytest.raises(P2OSError, match="not a SYNC2 reply"):
        decode_sync2(b"\x32")


def test_capture_configpac_decodes_by_hand():
    raw = next(c for c in FROM_ROBOT if c.kind == 0x20).raw
    assert len(raw) - 3 == 121
    config = decode_config(payload_of(raw))
    assert (config.robot_class, config.subclass, config.serial_number, config.name) == \
        ("Pioneer", "p3dx", "SIM", "AMRISim")
    assert (config.trans_vel_top_mm_s, config.rot_vel_top_deg_s, config.pwm_max) == \
        (9999, 9999, 400)
    assert (config.trans_vel_max_mm_s, config.rot_vel_max_deg_s) == (3000, 150)
    assert (config.trans_accel_mm_s2, config.trans_decel_mm_s2) == (300, 300)
    assert (config.rot_accel_deg_s2, config.rot_decel_deg_s2) == (100, 100)
    assert (config.watchdog_ms, config.sip_cycle_ms, config.front_sonar, config.rear_sonar) == \
        (2000, 100, 1, 1)
    assert config.reset_baud == 2 and config.firmware_version == "S.0"
    assert config.lat_vel_top_mm_s == 9999 and config.powerbot_charge_threshold == 0
    # AMRISim's packet ends there: the newer fields are absent, not zero
    assert config.pdb_port is None and config.bootloader_version is None
    assert config.gyro_fw_version is None
    assert_allclose([config.trans_vel_max_mps, config.rot_vel_max_radps, config.trans_accel_mps2,
                     config.watchdog_s], [3.0, math.radians(150), 0.3, 2.0])
    assert frame(encode_config(config)) == raw


def test_config_fields_match_the_wire_order():
    names = [f.name for f in dataclasses.fields(ConfigPacket)]
    from beliefbot.robot import p2os
    assert names == [name for name, _ in p2os._CONFIG_FIELDS]
    full = decode_config(encode_config(ConfigPacket("Pioneer", "p3dx", "1", **{
        n: (7 if fmt != "s" else "x") for n, fmt in p2os._CONFIG_FIELDS[3:]})))
    assert full.gyro_fw_version == 7 and full.bootloader_version == "x"
    with pytest.raises(P2OSError, match="not a CONFIGpac"):
        decode_config(b"\x32")


def test_first_capture_sip_by_hand():
    sip = decode_sip(payload_of(SIPS[0].raw), P3DX)
    assert (sip.x_raw, sip.y_raw, sip.theta, sip.left_mps, sip.right_mps) == (0, 0, 0.0, 0.0, 0.0)
    assert sip.battery_v == 13.0 and sip.stall_bumpers == 0 and not sip.stalled
    assert sip.flags == 0x1E and sip.sonars_on and not sip.motors_enabled
    assert [r.index for r in sip.sonars] == list(range(16))
    # readings 0, 3, 4, 15: 0x0917, 0x0246, 0x029f, 0x08ab mm; 0x1388 (5000 mm) is no echo
    assert_allclose([sip.sonars[i].range_m for i in (0, 1, 3, 4, 15)],
                    [2.327, 5.0, 0.582, 0.671, 2.219])
    assert sip.io.digin == 0xFF and sip.io.digout == 0xFF
    assert sip.real_battery_v == 13.0 and sip.charge_state == 0 and sip.rot_vel_radps == 0.0
    assert sip.fault_flags == 0 and sip.lat_vel_mps == 0.0
    assert sip.temperature_c == -127 and sip.state_of_charge == 0
    assert sip.uc_time_us is None and sip.flags3 is None and sip.extra == b""
    assert sip.stopped and not sip.moving


def test_capture_sips_follow_the_session():
    sips = [(c.t, decode_sip(payload_of(c.raw), P3DX)) for c in SIPS]
    # ENABLE 1 went at 0.970 s and ENABLE 0 at 2.731 s; the flags (0x1f, else 0x1e) say so
    # from the SIP after the next
    assert [t for t, sip in sips if sip.motors_enabled] == [t for t, _ in sips if 1.1 < t < 2.85]
    assert all(len(sip.sonars) == 16 and sip.sonars_on for _, sip in sips)
    # at 1.506 s: x 0x0006, both wheels 0x001e = 30 mm/s, accelerating at 300 mm/s^2
    t, sip = sips[5]
    assert t == 1.506 and sip.x_raw == 6
    assert_allclose([sip.left_mps, sip.right_mps], [0.030, 0.030])
    assert not sip.stopped
    peak = max(s.left_mps for _, s in sips)
    assert peak == 0.200
    tracker = OdometryTracker(P3DX)
    poses = [tracker.update(s) for _, s in sips]
    assert_allclose(poses[-1].x, 0x198 * 0.485 / 1000)
    assert all(p.y == 0.0 and p.theta == 0.0 for p in poses)


def test_capture_sips_reencode_byte_for_byte():
    for c in SIPS:
        assert frame(encode_sip(decode_sip(payload_of(c.raw), P3DX), P3DX)) == c.raw


def test_sip_round_trip_with_heading_motion_and_optional_fields():
    sip = Sip(moving=True, x_raw=0x7FF0, y_raw=12, theta=-1.5, left_mps=-0.1, right_mps=0.25,
              battery_v=12.5, stall_bumpers=0x0101, control=0.5, flags=0x1F, compass_deg=180,
              sonars=(SonarReading(3, 1.234), SonarReading(4, 5.0)), rot_vel_radps=None)
    back = decode_sip(encode_sip(sip, P3DX), P3DX)
    assert back.io is None and back.real_battery_v is None
    assert back.moving and back.stalled and back.x_raw == 0x7FF0 and back.compass_deg == 180
    assert_allclose(back.theta, -1.5, atol=P3DX.angle_rad / 2)
    assert_allclose([back.left_mps, back.right_mps, back.control], [-0.1, 0.25, 0.5], atol=1e-3)
    assert back.sonars == sip.sonars
    # p2dx sonar units are 0.268 mm: 1.234 m -> 4604 units -> 1.233872 m
    p2 = SUBCLASS_FACTORS["p2dx"]
    assert_allclose(decode_sip(encode_sip(sip, p2), p2).sonars[0].range_m,
                    round(1234 / 0.268) * 0.268e-3)


def test_sip_decode_errors():
    with pytest.raises(P2OSError, match="not a SIP"):
        decode_sip(b"\x20abc", P3DX)
    with pytest.raises(P2OSError, match="shorter than its 20 fixed bytes"):
        decode_sip(b"\x32" + bytes(5), P3DX)
    head = payload_of(SIPS[0].raw)[:20]
    with pytest.raises(P2OSError, match="too short for its 16 sonar readings"):
        decode_sip(head + bytes(10), P3DX)


# --- the 15-bit position wrap -----------------------------------------------------------------


def test_wrap_delta_follows_arias_rule():
    assert wrap_delta(0x0010 - 0x7FF0) == 0x20          # forward across the wrap
    assert wrap_delta(0x7FF0 - 0x0010) == -0x20         # backward across it
    assert wrap_delta(0x1000) == 0x1000 and wrap_delta(-0x1000) == -0x1000
    # ARIA's two ifs run in turn: past 0x1000 the first flips, and below 0x7000 the second
    # flips it back; the second, running last, is not undone. Steps of more than 0x1000
    # units (2 m on a P3-DX) between two SIPs 100 ms apart do not happen.
    assert wrap_delta(0x1001) == 0x1001 and wrap_delta(0x6FFF) == 0x6FFF
    assert wrap_delta(0x7000) == -0x1000 and wrap_delta(0x7001) == -0x0FFF
    assert wrap_delta(-0x7001) == 0x0FFF and wrap_delta(-0x1001) == 0x6FFF


def sip_at(x_raw: int, y_raw: int = 0) -> Sip:
    return Sip(moving=False, x_raw=x_raw, y_raw=y_raw, theta=0.0, left_mps=0.0, right_mps=0.0,
               battery_v=13.0, stall_bumpers=0, control=0.0, flags=0, compass_deg=0, sonars=())


def test_tracker_accumulates_across_wraps_by_hand():
    tracker = OdometryTracker(P3DX)
    raws = [0x7000, 0x7800, 0x0000, 0x0800, 0x1000]   # 0x800 units forward each time
    poses = [tracker.update(sip_at(x, 0x7FFF - x)) for x in raws]
    assert_allclose([p.x for p in poses], [(0x7000 + 0x800 * i) * 0.485e-3 for i in range(5)])
    assert_allclose([p.y for p in poses], [(0x0FFF - 0x800 * i) * 0.485e-3 for i in range(5)])


@settings(derandomize=True, max_examples=100, deadline=None)
@given(st.integers(-10**6, 10**6), st.lists(st.integers(-0x1000, 0x1000), min_size=1, max_size=50))
def test_tracker_recovers_any_path_with_small_steps(start, steps):
    tracker = OdometryTracker(P3DX)
    true_units = start
    first = tracker.update(sip_at(true_units & 0x7FFF))
    for step in steps:
        true_units += step
        pose = tracker.update(sip_at(true_units & 0x7FFF))
    assert_allclose(pose.x - first.x, (true_units - start) * 0.485e-3, atol=1e-9)


def test_position_units_wrap_to_15_bits():
    assert position_units(0.485, P3DX) == 1000
    assert position_units(-0.000485, P3DX) == 0x7FFF
    assert position_units(20.0, P3DX) == round(20000 / 0.485) & 0x7FFF


def test_stopped_means_still_and_not_pushing():
    still = sip_at(0)
    assert still.stopped
    assert not dataclasses.replace(still, left_mps=0.005).stopped
    assert not dataclasses.replace(still, rot_vel_radps=math.radians(2)).stopped
    # a stalled wheel reads zero while its motor pushes; a pressed bumper alone is rest
    assert not dataclasses.replace(still, stall_bumpers=0x0100).stopped
    bumped = dataclasses.replace(still, stall_bumpers=0x0002)
    assert bumped.stopped and bumped.stalled and not bumped.wheels_stalled


# --- heading, y and wheel order: the turning capture against what ARIA printed ----------------


def test_the_turning_capture_decodes_to_the_poses_aria_printed():
    """reference/p2os-capture-turning.log: forward at 150 mm/s turning counter-clockwise at
    20 deg/s. Each pose ARIA printed (0.5 s apart, then the final one) is the decoded pose of
    a SIP, in order, to ARIA's printed rounding: x, y in mm, heading in degrees, vel the mean
    of the wheels, rotvel the SIP's ROTVEL. No round trip through our own encoder."""
    turning = read_capture(TURNING_CAPTURE)
    assert all(c.kind in (0, 1, 2, 0x20, 0x32) for c in turning if c.direction == "S->C")
    tracker = OdometryTracker(P3DX)
    decoded = []
    for c in turning:
        if c.direction == "S->C" and c.kind == 0x32:
            sip = decode_sip(payload_of(c.raw), P3DX)
            decoded.append((c.t, tracker.update(sip), sip))

    def printed_as(pose, sip, row) -> bool:
        vel = (sip.left_mps + sip.right_mps) / 2 * 1000
        close = [(pose.x * 1000, row["x"]), (pose.y * 1000, row["y"]),
                 (math.degrees(pose.theta), row["th"]), (vel, row["vel"])]
        if row["rotvel"] is not None:
            close.append((math.degrees(sip.rot_vel_radps), row["rotvel"]))
        return all(abs(ours - theirs) <= 0.05 + 1e-9 for ours, theirs in close)

    rows = aria_poses()
    assert len(rows) == 7
    matched, at = [], 0
    for row in rows:
        at = next(i for i in range(at, len(decoded)) if printed_as(*decoded[i][1:], row))
        matched.append(decoded[at][0])
    # the timed rows are 0.5 s apart on ARIA's clock: on the capture's, give or take a SIP
    assert_allclose(np.diff(matched[:6]), 0.5, atol=0.1 + 0.005)
    # the conventions the capture settles: heading counter-clockwise positive, y to the left positive, the
    # left wheel first in the SIP (the right, outer wheel is the faster one)
    _, last, _ = decoded[-1]
    assert last.theta > 0 and last.y > 0
    cruising = [s for _, _, s in decoded if s.rot_vel_radps and s.right_mps > 0.2]
    assert cruising and all(s.right_mps > s.left_mps for s in cruising)
    # ARIA's rotation from the wheels, (right - left) / 2 x DiffConvFactor, is the heading's
    # rate: over the steady part of the turn, 20 deg/s both ways within 2 %
    steady = [(t, p) for t, p, s in decoded if (s.left_mps, s.right_mps) == (0.087, 0.212)]
    (t0, p0), (t1, p1) = steady[0], steady[-1]
    wheels = (0.212 - 0.087) * 1000 / 2 * P3DX.diff
    assert (p1.theta - p0.theta) / (t1 - t0) == pytest.approx(wheels, rel=0.02)
    assert math.degrees(wheels) == pytest.approx(20.0, rel=0.005)
