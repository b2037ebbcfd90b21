"""Benchmark: finding and decoding P2OS packets, against a byte-at-a-time baseline.

The stream is 86-byte SIPs like the reference capture's (16 sonars and the trailing fields
each), with garbage between them, fed in 64-byte reads. Figures:
- reader_mb_per_s: PacketReader finding the packets (framing and checksums).
- bytewise_mb_per_s: a byte-at-a-time state machine (header, count, body, checksum, as
  ARIA's receiver works) over the same stream, in the same run; reader_vs_bytewise_x the
  ratio; same_packets_as_bytewise that both found the same packets.
- decode_us_per_sip: decode_sip into the SI dataclass.
- line_headroom_x: framing plus decoding throughput over what the fastest Pioneer serial
  line carries (115200 baud, 11.5 kB/s); sip_rate_headroom_x: SIPs framed and decoded per
  second over the 10 per second a robot sends.
"""

from __future__ import annotations

import time

import numpy as np

from beliefbot.robot.p2os import (
    HEADER, SUBCLASS_FACTORS, PacketReader, Sip, SipIO, SonarReading, checksum, decode_sip,
    encode_sip, frame,
)

P3DX = SUBCLASS_FACTORS["p3dx"]


def sip_frames(n: int, rng: np.random.Generator) -> list[bytes]:
    """n SIP frames laid out as the capture's: 16 sonars, then the 16 trailing bytes."""
    frames = []
    for _ in range(n):
        ranges = rng.uniform(0.2, 5.0, 16)
        x_raw, y_raw = (int(v) for v in rng.integers(0, 0x8000, 2))
        sip = Sip(moving=True, x_raw=x_raw, y_raw=y_raw,
                  theta=float(rng.uniform(-3, 3)), left_mps=0.2, right_mps=0.25, battery_v=13.0,
                  stall_bumpers=0, control=0.0, flags=0x1F, compass_deg=0,
                  sonars=tuple(SonarReading(i, float(r)) for i, r in enumerate(ranges)),
                  io=SipIO(0, 0, 0, 0xFF, 0xFF), real_battery_v=13.0, charge_state=0,
                  rot_vel_radps=0.1, fault_flags=0, lat_vel_mps=0.0, temperature_c=-127,
                  state_of_charge=0)
        frames.append(frame(encode_sip(sip, P3DX)))
    return frames


def bytewise_payloads(stream: bytes, chunk: int) -> list[bytes]:
    """The baseline: one byte at a time through header, count, body states; a bad packet is
    dropped whole and the hunt for the next header starts after it."""
    found, state, body, count, prev = [], 0, bytearray(), 0, -1
    for start in range(0, len(stream), chunk):
        for b in stream[start:start + chunk]:
            if state == 0:
                if prev == HEADER[0] and b == HEADER[1]:
                    state = 1
                prev = b
            elif state == 1:
                count, body, state = b, bytearray(), (2 if b >= 3 else 0)
            else:
                body.append(b)
                if len(body) == count:
                    payload = bytes(body[:-2])
                    if checksum(payload) == (body[-2] << 8 | body[-1]):
                        found.append(payload)
                    state, prev = 0, -1
    return found


def make_stream(n_sips: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    parts = []
    for sip in sip_frames(n_sips, rng):
        parts.append(sip)
        garbage = rng.integers(0, 256, int(rng.integers(0, 12)), dtype=np.uint8).tobytes()
        parts.append(garbage.replace(b"\xfa", b"\x00"))
    return b"".join(parts)


def run(args) -> dict:
    stream = make_stream(args.repeat or 4000, seed=0)
    chunk = 64

    t0 = time.perf_counter()
    reader = PacketReader()
    payloads = [p for i in range(0, len(stream), chunk) for p in reader.feed(stream[i:i + chunk])]
    reader_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    sips = [decode_sip(p, P3DX) for p in payloads]
    decode_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    baseline = bytewise_payloads(stream, chunk)
    bytewise_s = time.perf_counter() - t0

    mb = len(stream) / 1e6
    both_s = reader_s + decode_s
    return {
        "stream_bytes": len(stream), "sips": len(sips),
        "same_packets_as_bytewise": payloads == baseline,
        "reader_mb_per_s": mb / reader_s, "bytewise_mb_per_s": mb / bytewise_s,
        "reader_vs_bytewise_x": bytewise_s / reader_s,
        "decode_us_per_sip": 1e6 * decode_s / len(sips),
        "line_headroom_x": (len(stream) / both_s) / 11_520.0,
        "sip_rate_headroom_x": (len(sips) / both_s) / 10.0,
    }
