"""P2OS, the Pioneer's serial protocol, in three layers (as pyserial's serial.threaded does).

1. Frames: ``checksum``, ``frame`` and ``PacketReader``, which finds packets in any byte
   stream and skips (and counts) garbage, bad checksums, truncated packets and bad counts.
2. Packets: robot-to-client payloads decoded into frozen dataclasses in SI units, with the
   conversion factors of the robot's subclass: the SYNC2 name strings (``RobotIdentity``),
   the standard SIP (``Sip``, with ``OdometryTracker`` for the 15-bit position wrap) and the
   CONFIGpac (``ConfigPacket``). Each has its encoder too, for the emulator's side.
3. Commands: ``encode_command`` (client to robot, 0x3B/0x1B/0x2B arguments) and
   ``decode_command`` (the robot's side).

Facts are from ARIA (``ArRobotPacket``, ``ArRobot::processMotorPacket``,
``ArRobotConfigPacketReader``) via reference/pioneer.md. Protocol units live only here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from beliefbot.maps import LAB_TYPE, Pose, RobotType, robot_type, robot_types, wrap_angle

from .errors import RobotError

HEADER = b"\xfa\xfb"
#: smallest count byte: a type byte and the 2-byte checksum
MIN_COUNT = 3
#: largest payload a reader accepts by default ("200 in practice"; manuals say 200 to 249)
MAX_PAYLOAD = 200

ARG_INT = 0x3B   # positive integer argument follows (uint16, LSB first)
ARG_NINT = 0x1B  # negative integer: its magnitude follows
ARG_STR = 0x2B   # string: a length byte, then the characters

SYNC0, SYNC1, SYNC2 = 0, 1, 2

#: SIP packet types: 0x32 stopped, 0x33 moving; Player accepts 0x30-0x34
SIP_STOPPED, SIP_MOVING = 0x32, 0x33
SIP_TYPES = frozenset(range(0x30, 0x35))
CONFIG_PAC = 0x20

#: ARIA's "stopped" thresholds (ArRobot myStoppedVel, myStoppedRotVel)
STOPPED_VEL_MPS = 0.004
STOPPED_ROT_VEL_RADPS = math.radians(1.0)


class P2OSError(RobotError):
    """A P2OS packet that cannot be encoded or decoded, or an exchange that failed."""


class Cmd(IntEnum):
    """Client command numbers (ARIA ArCommands). Commands 0-2 are SYNC0-2 before the sync."""

    PULSE = 0
    OPEN = 1
    CLOSE = 2
    ENABLE = 4
    SETA = 5
    SETV = 6
    SETO = 7
    MOVE = 8
    SETRV = 10
    VEL = 11
    HEAD = 12
    DHEAD = 13
    CONFIG = 18
    RVEL = 21
    SETRA = 23
    SONAR = 28
    STOP = 29
    VEL2 = 32
    BUMPSTALL = 44
    SONARCYCLE = 48
    HOSTBAUD = 50
    E_STOP = 55


# ---------------------------------------------------------------------------------------------
# Layer 1: frames


def checksum(payload: bytes) -> int:
    """The P2OS checksum of a payload: big-endian byte pairs summed to 16 bits, an odd last
    byte XORed into the low byte."""
    n = len(payload)
    even = n - (n & 1)
    total = sum(struct.unpack_from(f">{even // 2}H", payload)) & 0xFFFF
    if n & 1:
        total ^= payload[-1]
    return total


def frame(payload: bytes) -> bytes:
    """Header, count, payload and checksum (most significant byte first) of one packet."""
    if not 1 <= len(payload) <= 255 - 2:
        raise P2OSError(f"a P2OS payload holds 1 to 253 bytes, not {len(payload)}")
    return HEADER + bytes([len(payload) + 2]) + payload + checksum(payload).to_bytes(2, "big")


@dataclass(frozen=True)
class ReaderStats:
    """What a PacketReader has seen so far.

    garbage_bytes counts every byte it discarded, the bytes of rejected packets included, so
    that bytes fed = bytes of accepted frames + garbage_bytes + bytes still pending.
    A rejected packet with another header inside its span counts as truncated (it was cut
    short by the next packet); otherwise as a bad checksum.
    """

    packets: int = 0
    garbage_bytes: int = 0
    bad_checksums: int = 0
    truncated: int = 0
    bad_counts: int = 0


class PacketReader:
    """Finds P2OS packets in a byte stream fed in arbitrary pieces; never raises on its input.

    After a rejected packet the hunt resumes one byte past its header, so an intact packet
    that began inside the rejected span is still found. A count byte below 3 or above
    ``max_payload + 2`` is rejected at once.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD):
        self.max_count = max_payload + 2
        self._buf = bytearray()
        self._packets = self._garbage = self._bad_checksums = self._truncated = self._bad_counts = 0

    @property
    def stats(self) -> ReaderStats:
        return ReaderStats(self._packets, self._garbage, self._bad_checksums, self._truncated,
                           self._bad_counts)

    @property
    def pending(self) -> int:
        """Bytes held back: the start of a packet that has not fully arrived."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget pending bytes (after the caller flushed its input); they count as garbage."""
        self._garbage += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data``; return the payloads (type byte first, no checksum) of every
        valid packet completed by it, in stream order."""
        buf = self._buf
        buf += data
        found: list[bytes] = []
        pos = 0
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                # a last 0xFA may be the first half of a header
                end = len(buf) - 1 if buf.endswith(HEADER[:1]) else len(buf)
                end = max(end, pos)
                self._garbage += end - pos
                pos = end
                break
            self._garbage += start - pos
            pos = start
            if len(buf) < start + 3:
                break
            count = buf[start + 2]
            if not MIN_COUNT <= count <= self.max_count:
                self._bad_counts += 1
                self._garbage += 1
                pos = start + 1
                continue
            end = start + 3 + count
            if len(buf) < end:
                break
            payload = bytes(buf[start + 3:end - 2])
            if checksum(payload) == (buf[end - 2] << 8 | buf[end - 1]):
                found.append(payload)
                self._packets += 1
                pos = end
                continue
            if buf.find(HEADER, start + 2, end) >= 0:
                self._truncated += 1
            else:
                self._bad_checksums += 1
            self._garbage += 1
            pos = start + 1
        del buf[:pos]
        return found


# ---------------------------------------------------------------------------------------------
# Layer 3 (client side first, it is small): commands


def _int_arg(value: int) -> bytes:
    if not -0x8000 <= value <= 0x7FFF:
        raise P2OSError(f"a P2OS integer argument is a signed 16-bit value, not {value}")
    if value >= 0:
        return bytes([ARG_INT]) + value.to_bytes(2, "little")
    return bytes([ARG_NINT]) + (-value).to_bytes(2, "little")


def command_payload(number: int, arg: int | str | bytes | None = None) -> bytes:
    """The payload of a client command: its number, then an optional typed argument."""
    if not 0 <= number <= 255:
        raise P2OSError(f"a P2OS command number is a byte, not {number}")
    head = bytes([number])
    if arg is None:
        return head
    if isinstance(arg, bool) or not isinstance(arg, (int, str, bytes)):
        raise P2OSError(f"command {number}: argument {arg!r} is not an int, str or bytes")
    if isinstance(arg, int):
        return head + _int_arg(arg)
    text = arg.encode("latin-1") if isinstance(arg, str) else arg
    if len(text) > 200:
        raise P2OSError(f"command {number}: a string argument holds at most 200 bytes, "
                        f"not {len(text)}")
    return head + bytes([ARG_STR, len(text)]) + text


def encode_command(number: int, arg: int | str | bytes | None = None) -> bytes:
    """One whole client command frame, e.g. ``encode_command(Cmd.VEL, 200)``."""
    return frame(command_payload(number, arg))


def vel2_arg(left: int, right: int) -> int:
    """VEL2's argument: left wheel in the high byte, right in the low, each a signed byte of
    Vel2Divisor units (20 mm/s), packed as ARIA's com2Bytes does into a signed 16-bit value."""
    for name, v in (("left", left), ("right", right)):
        if not -128 <= v <= 127:
            raise P2OSError(f"VEL2 {name} wheel speed {v} is not a signed byte")
    packed = ((left & 0xFF) << 8) | (right & 0xFF)
    return packed - 0x10000 if packed >= 0x8000 else packed


def split_vel2(arg: int) -> tuple[int, int]:
    """(left, right) signed bytes from a VEL2 argument; the inverse of vel2_arg."""
    packed = arg & 0xFFFF

    def signed(b: int) -> int:
        return b - 256 if b >= 128 else b

    return signed(packed >> 8), signed(packed & 0xFF)


@dataclass(frozen=True)
class CommandPacket:
    """A client command as the robot reads it: number, and int, bytes or None argument."""

    number: int
    arg: int | bytes | None = None


def decode_command(payload: bytes) -> CommandPacket:
    """Read a client command payload (the robot's side)."""
    if not payload:
        raise P2OSError("empty command payload")
    number = payload[0]
    if len(payload) == 1:
        return CommandPacket(number)
    kind = payload[1]
    if kind in (ARG_INT, ARG_NINT):
        if len(payload) < 4:
            raise P2OSError(f"command {number}: integer argument cut short ({len(payload)} bytes)")
        value = int.from_bytes(payload[2:4], "little")
        return CommandPacket(number, value if kind == ARG_INT else -value)
    if kind == ARG_STR:
        if len(payload) < 3 or len(payload) < 3 + payload[2]:
            raise P2OSError(f"command {number}: string argument cut short ({len(payload)} bytes)")
        return CommandPacket(number, bytes(payload[3:3 + payload[2]]))
    raise P2OSError(f"command {number}: unknown argument type 0x{kind:02x}; "
                    "expected 0x3b, 0x1b or 0x2b")


# ---------------------------------------------------------------------------------------------
# Layer 2: robot packets


@dataclass(frozen=True)
class ConversionFactors:
    """Protocol units to SI for one robot type (ARIA params/*.p, read by maps.robot_type).

    dist_mm: DistConvFactor, mm per position unit. angle_rad: AngleConvFactor, rad per
    heading unit. vel: VelConvFactor, mm/s per wheel-speed unit. range_mm: RangeConvFactor, mm
    per sonar unit. diff: DiffConvFactor, turn rate [rad/s] = (right - left) [mm/s] / 2 x diff.
    """

    dist_mm: float
    angle_rad: float
    vel: float
    range_mm: float
    diff: float

    @classmethod
    def of(cls, robot: RobotType) -> ConversionFactors:
        return cls(dist_mm=robot.dist_conv_mm, angle_rad=robot.angle_conv_rad, vel=robot.vel_conv,
                   range_mm=robot.range_conv_mm, diff=robot.diff_conv)


def type_for(subclass: str) -> RobotType:
    """The built-in robot type of a subclass named in the SYNC2 reply ("p3dx": all 16 sonars)."""
    name = subclass.strip().lower()
    if name not in robot_types() or name == LAB_TYPE:
        raise P2OSError(f"robot subclass {subclass!r} has no known conversion factors; known: "
                        f"{', '.join(sorted(SUBCLASS_FACTORS))} (name the robot type: "
                        "?robot=NAME or ?robot=FILE.p)")
    return robot_type(name)


#: the conversion factors of every built-in subclass
SUBCLASS_FACTORS = {t.subclass: ConversionFactors.of(t)
                    for t in map(robot_type, robot_types()) if t.name != LAB_TYPE}


def factors_for(subclass: str) -> ConversionFactors:
    """The conversion factors of a subclass named in the SYNC2 reply ("p3dx", ...)."""
    return ConversionFactors.of(type_for(subclass))


@dataclass(frozen=True)
class RobotIdentity:
    """The three name strings of the SYNC2 reply."""

    name: str
    robot_class: str
    subclass: str


def decode_sync2(payload: bytes) -> RobotIdentity:
    """The SYNC2 echo: type 2, then robot name, class and subclass, each NUL-terminated.
    Missing strings read as empty (some firmware sends fewer)."""
    if not payload or payload[0] != SYNC2:
        raise P2OSError(f"not a SYNC2 reply: {payload[:1].hex() or 'empty'}")
    parts = bytes(payload[1:]).split(b"\0")
    name, robot_class, subclass = ([p.decode("latin-1") for p in parts[:3]] + ["", "", ""])[:3]
    return RobotIdentity(name, robot_class, subclass)


def encode_sync2(identity: RobotIdentity) -> bytes:
    """The SYNC2 reply payload for ``identity``."""
    return bytes([SYNC2]) + b"".join(s.encode("latin-1") + b"\0" for s in
                                     (identity.name, identity.robot_class, identity.subclass))


@dataclass(frozen=True)
class SonarReading:
    """One sonar range in a SIP: its index in the ring(s) (0-31) and range [m]."""

    index: int
    range_m: float


@dataclass(frozen=True)
class SipIO:
    """The first trailing SIP group: gripper state, selected analog port, analog, digital I/O."""

    grip_state: int
    anport: int
    analog: int
    digin: int
    digout: int


@dataclass(frozen=True)
class Sip:
    """A standard server information packet, in SI units.

    x_raw, y_raw: XPOS, YPOS, the low 15 bits of the position in DistConvFactor units (they
    wrap around; OdometryTracker accumulates them). theta [rad] in [-pi, pi). left_mps,
    right_mps: wheel speeds. control: heading setpoint [rad], not wrapped. stall_bumpers: bit
    0 left wheel stalled, bit 8 right, other bits bumpers. flags: bit 0 motors enabled, bits
    1-4 sonar arrays on, bit 5 stop button. sonars: the readings fired since the last SIP.
    battery_v: BATTERY, one byte of tenths of a volt; real_battery_v: BATTERYX10, two bytes of
    tenths of a volt (what ARIA calls the real battery voltage); both in volts. Trailing
    fields are None when the firmware did not send them; ``extra`` holds any bytes
    past the known ones.
    """

    moving: bool
    x_raw: int
    y_raw: int
    theta: float
    left_mps: float
    right_mps: float
    battery_v: float
    stall_bumpers: int
    control: float
    flags: int
    compass_deg: int
    sonars: tuple[SonarReading, ...]
    io: SipIO | None = None
    real_battery_v: float | None = None
    charge_state: int | None = None
    rot_vel_radps: float | None = None
    fault_flags: int | None = None
    lat_vel_mps: float | None = None
    temperature_c: int | None = None
    state_of_charge: int | None = None
    uc_time_us: int | None = None
    flags3: int | None = None
    extra: bytes = b""

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x01)

    @property
    def sonars_on(self) -> bool:
        return bool(self.flags & 0x1E)

    @property
    def wheels_stalled(self) -> bool:
        """The left (bit 0) or right (bit 8) wheel is stalled."""
        return bool(self.stall_bumpers & 0x0101)

    @property
    def stalled(self) -> bool:
        """A wheel stalled or a bumper pressed."""
        return self.stall_bumpers != 0

    @property
    def stopped(self) -> bool:
        """At rest: both wheels within ARIA's 4 mm/s, the reported turn rate (if any) within
        1 deg/s, and no wheel stalled (a stalled wheel reads still while its motor pushes)."""
        return (abs(self.left_mps) <= STOPPED_VEL_MPS and abs(self.right_mps) <= STOPPED_VEL_MPS
                and (self.rot_vel_radps is None or abs(self.rot_vel_radps) <= STOPPED_ROT_VEL_RADPS)
                and not self.wheels_stalled)


# x, y, th, lvel, rvel, battery, stall+bumpers, control, flags, compass, sonar count
_SIP_HEAD = struct.Struct("<HHhhhBHhHBB")
_SONAR = struct.Struct("<BH")
# Trailing SIP fields in ARIA's order: (field, struct format). Each is read only if all its
# bytes are there.
_SIP_TAIL = (
    ("io", "<BBBBB"),
    ("real_battery_v", "<H"),
    ("charge_state", "<B"),
    ("rot_vel_radps", "<h"),
    ("fault_flags", "<H"),
    ("lat_vel_mps", "<h"),
    ("temperature_c", "<b"),
    ("state_of_charge", "<B"),
    ("uc_time_us", "<I"),
    ("flags3", "<I"),
)


def _tail_from_raw(name: str, raw: tuple, f: ConversionFactors):
    if name == "io":
        return SipIO(*raw)
    value = raw[0]
    if name == "real_battery_v":
        return value / 10.0
    if name == "rot_vel_radps":
        return math.radians(value / 10.0)
    if name == "lat_vel_mps":
        return value * f.vel / 1000.0
    return value


def _tail_to_raw(name: str, value, f: ConversionFactors) -> tuple:
    if name == "io":
        return (value.grip_state, value.anport, value.analog, value.digin, value.digout)
    if name == "real_battery_v":
        return (round(value * 10.0),)
    if name == "rot_vel_radps":
        return (round(math.degrees(value) * 10.0),)
    if name == "lat_vel_mps":
        return (round(value * 1000.0 / f.vel),)
    return (value,)


def decode_sip(payload: bytes, factors: ConversionFactors) -> Sip:
    """Decode a standard SIP payload (type 0x30-0x34) with a subclass's conversion factors."""
    if not payload or payload[0] not in SIP_TYPES:
        raise P2OSError(f"packet type 0x{payload[0] if payload else 0:02x} is not a SIP")
    if len(payload) < 1 + _SIP_HEAD.size:
        raise P2OSError(f"SIP of {len(payload)} bytes is shorter than its "
                        f"{1 + _SIP_HEAD.size} fixed bytes")
    x, y, th, lvel, rvel, battery, stall, control, flags, compass, count = \
        _SIP_HEAD.unpack_from(payload, 1)
    pos = 1 + _SIP_HEAD.size
    if len(payload) < pos + count * _SONAR.size:
        raise P2OSError(f"SIP of {len(payload)} bytes is too short for its {count} sonar readings")
    sonars = []
    for _ in range(count):
        index, rng = _SONAR.unpack_from(payload, pos)
        pos += _SONAR.size
        sonars.append(SonarReading(index, rng * factors.range_mm / 1000.0))
    tail = {}
    for name, fmt in _SIP_TAIL:
        size = struct.calcsize(fmt)
        if len(payload) - pos < size:
            break
        tail[name] = _tail_from_raw(name, struct.unpack_from(fmt, payload, pos), factors)
        pos += size
    return Sip(
        moving=payload[0] == SIP_MOVING, x_raw=x & 0x7FFF, y_raw=y & 0x7FFF,
        theta=wrap_angle(th * factors.angle_rad),
        left_mps=lvel * factors.vel / 1000.0, right_mps=rvel * factors.vel / 1000.0,
        battery_v=battery / 10.0, stall_bumpers=stall, control=control * factors.angle_rad,
        flags=flags, compass_deg=2 * compass, sonars=tuple(sonars), extra=bytes(payload[pos:]),
        **tail)


def encode_sip(sip: Sip, factors: ConversionFactors) -> bytes:
    """The payload of ``sip`` (the robot's side). Heading goes out as 0..4095 units;
    trailing fields are written up to the first None."""
    th = round(sip.theta / factors.angle_rad) % round(2 * math.pi / factors.angle_rad)
    parts = [bytes([SIP_MOVING if sip.moving else SIP_STOPPED]), _SIP_HEAD.pack(
        sip.x_raw & 0x7FFF, sip.y_raw & 0x7FFF, th,
        round(sip.left_mps * 1000.0 / factors.vel), round(sip.right_mps * 1000.0 / factors.vel),
        round(sip.battery_v * 10.0), sip.stall_bumpers, round(sip.control / factors.angle_rad),
        sip.flags, sip.compass_deg // 2, len(sip.sonars))]
    for r in sip.sonars:
        units = min(0xFFFF, round(r.range_m * 1000.0 / factors.range_mm))
        parts.append(_SONAR.pack(r.index, units))
    for name, fmt in _SIP_TAIL:
        value = getattr(sip, name)
        if value is None:
            break
        parts.append(struct.pack(fmt, *_tail_to_raw(name, value, factors)))
    parts.append(sip.extra)
    return b"".join(parts)


def position_units(metres: float, factors: ConversionFactors) -> int:
    """A coordinate [m] as the 15-bit XPOS/YPOS a robot would report (wrapped)."""
    return round(metres * 1000.0 / factors.dist_mm) & 0x7FFF


def wrap_delta(delta: int) -> int:
    """ARIA's rule for the change of a 15-bit position: minus 0x8000 above 0x1000, plus
    0x8000 below -0x1000."""
    if delta > 0x1000:
        delta -= 0x8000
    if delta < -0x1000:
        delta += 0x8000
    return delta


class OdometryTracker:
    """Accumulates SIP positions across the 15-bit wrap-around into an odometry Pose.

    Starts at the first SIP's position, as ARIA does; positions stay exact integers of
    DistConvFactor units until converted to metres.
    """

    def __init__(self, factors: ConversionFactors):
        self.factors = factors
        self._last: tuple[int, int] | None = None
        self._x = self._y = 0

    def update(self, sip: Sip) -> Pose:
        """Fold in one SIP; return the odometry pose (m, m, rad)."""
        if self._last is None:
            self._x, self._y = sip.x_raw, sip.y_raw
        else:
            self._x += wrap_delta(sip.x_raw - self._last[0])
            self._y += wrap_delta(sip.y_raw - self._last[1])
        self._last = (sip.x_raw, sip.y_raw)
        scale = self.factors.dist_mm / 1000.0
        return Pose(self._x * scale, self._y * scale, sip.theta)


# The CONFIGpac (type 0x20), fields in ARIA's order: "s" a NUL-terminated string, else a
# struct format. Velocities mm/s, rotations deg/s, accelerations per second, times ms.
_CONFIG_FIELDS = (
    ("robot_class", "s"), ("subclass", "s"), ("serial_number", "s"), ("four_motors", "B"),
    ("rot_vel_top_deg_s", "H"), ("trans_vel_top_mm_s", "H"), ("rot_accel_top_deg_s2", "H"),
    ("trans_accel_top_mm_s2", "H"), ("pwm_max", "H"), ("name", "s"), ("sip_cycle_ms", "B"),
    ("host_baud", "B"), ("aux1_baud", "B"), ("gripper", "H"), ("front_sonar", "H"),
    ("rear_sonar", "B"), ("low_battery_dv", "H"), ("rev_count", "H"), ("watchdog_ms", "H"),
    ("normal_mpacs", "B"), ("stall_val", "H"), ("stall_count", "H"), ("joy_vel_mm_s", "H"),
    ("joy_rot_vel_deg_s", "H"), ("rot_vel_max_deg_s", "H"), ("trans_vel_max_mm_s", "H"),
    ("rot_accel_deg_s2", "H"), ("rot_decel_deg_s2", "H"), ("rot_kp", "H"), ("rot_kv", "H"),
    ("rot_ki", "H"), ("trans_accel_mm_s2", "H"), ("trans_decel_mm_s2", "H"), ("trans_kp", "H"),
    ("trans_kv", "H"), ("trans_ki", "H"), ("front_bumps", "B"), ("rear_bumps", "B"),
    ("charger", "B"), ("sonar_cycle_ms", "B"), ("reset_baud", "B"), ("gyro_type", "B"),
    ("drift_factor", "h"), ("aux2_baud", "B"), ("aux3_baud", "B"), ("ticks_mm", "H"),
    ("shutdown_voltage_dv", "H"), ("firmware_version", "s"), ("gyro_cw", "H"), ("gyro_ccw", "H"),
    ("kinematics_delay", "B"), ("lat_vel_top_mm_s", "H"), ("lat_accel_top_mm_s2", "H"),
    ("lat_vel_max_mm_s", "H"), ("lat_accel_mm_s2", "H"), ("lat_decel_mm_s2", "H"),
    ("powerbot_charge_threshold", "H"), ("pdb_port", "B"), ("gyro_rate_limit", "H"),
    ("high_temperature_shutdown", "b"), ("power_bits", "H"), ("battery_type", "B"),
    ("state_of_charge_low", "H"), ("state_of_charge_shutdown", "H"),
    ("bootloader_version", "s"), ("config_flags", "I"), ("gyro_fw_version", "h"),
)


@dataclass(frozen=True)
class ConfigPacket:
    """The CONFIGpac (type 0x20), in the robot's own units (named in each field).

    Firmware sends the fields in ARIA's order but stops at different places: fields past the
    end of a packet are None. The SI properties give the motion limits the driver uses.
    """

    robot_class: str
    subclass: str
    serial_number: str
    four_motors: int | None = None
    rot_vel_top_deg_s: int | None = None
    trans_vel_top_mm_s: int | None = None
    rot_accel_top_deg_s2: int | None = None
    trans_accel_top_mm_s2: int | None = None
    pwm_max: int | None = None
    name: str | None = None
    sip_cycle_ms: int | None = None
    host_baud: int | None = None
    aux1_baud: int | None = None
    gripper: int | None = None
    front_sonar: int | None = None
    rear_sonar: int | None = None
    low_battery_dv: int | None = None
    rev_count: int | None = None
    watchdog_ms: int | None = None
    normal_mpacs: int | None = None
    stall_val: int | None = None
    stall_count: int | None = None
    joy_vel_mm_s: int | None = None
    joy_rot_vel_deg_s: int | None = None
    rot_vel_max_deg_s: int | None = None
    trans_vel_max_mm_s: int | None = None
    rot_accel_deg_s2: int | None = None
    rot_decel_deg_s2: int | None = None
    rot_kp: int | None = None
    rot_kv: int | None = None
    rot_ki: int | None = None
    trans_accel_mm_s2: int | None = None
    trans_decel_mm_s2: int | None = None
    trans_kp: int | None = None
    trans_kv: int | None = None
    trans_ki: int | None = None
    front_bumps: int | None = None
    rear_bumps: int | None = None
    charger: int | None = None
    sonar_cycle_ms: int | None = None
    reset_baud: int | None = None
    gyro_type: int | None = None
    drift_factor: int | None = None
    aux2_baud: int | None = None
    aux3_baud: int | None = None
    ticks_mm: int | None = None
    shutdown_voltage_dv: int | None = None
    firmware_version: str | None = None
    gyro_cw: int | None = None
    gyro_ccw: int | None = None
    kinematics_delay: int | None = None
    lat_vel_top_mm_s: int | None = None
    lat_accel_top_mm_s2: int | None = None
    lat_vel_max_mm_s: int | None = None
    lat_accel_mm_s2: int | None = None
    lat_decel_mm_s2: int | None = None
    powerbot_charge_threshold: int | None = None
    pdb_port: int | None = None
    gyro_rate_limit: int | None = None
    high_temperature_shutdown: int | None = None
    power_bits: int | None = None
    battery_type: int | None = None
    state_of_charge_low: int | None = None
    state_of_charge_shutdown: int | None = None
    bootloader_version: str | None = None
    config_flags: int | None = None
    gyro_fw_version: int | None = None

    @staticmethod
    def _si(value: int | None, scale: float) -> float | None:
        return None if value is None else value * scale

    @property
    def trans_vel_max_mps(self) -> float | None:
        return self._si(self.trans_vel_max_mm_s, 1e-3)

    @property
    def rot_vel_max_radps(self) -> float | None:
        return self._si(self.rot_vel_max_deg_s, math.pi / 180.0)

    @property
    def trans_accel_mps2(self) -> float | None:
        return self._si(self.trans_accel_mm_s2, 1e-3)

    @property
    def trans_decel_mps2(self) -> float | None:
        return self._si(self.trans_decel_mm_s2, 1e-3)

    @property
    def rot_accel_radps2(self) -> float | None:
        return self._si(self.rot_accel_deg_s2, math.pi / 180.0)

    @property
    def rot_decel_radps2(self) -> float | None:
        return self._si(self.rot_decel_deg_s2, math.pi / 180.0)

    @property
    def watchdog_s(self) -> float | None:
        return self._si(self.watchdog_ms, 1e-3)


def decode_config(payload: bytes) -> ConfigPacket:
    """Decode a CONFIGpac payload; fields past the end of the packet are None."""
    if not payload or payload[0] != CONFIG_PAC:
        kind = payload[0] if payload else 0
        raise P2OSError(f"packet type 0x{kind:02x} is not a CONFIGpac (0x20)")
    values: dict[str, object] = {}
    pos = 1
    for name, fmt in _CONFIG_FIELDS:
        if pos >= len(payload):
            break
        if fmt == "s":
            end = payload.find(b"\0", pos)
            end = len(payload) if end < 0 else end
            values[name] = bytes(payload[pos:end]).decode("latin-1")
            pos = end + 1
            continue
        size = struct.calcsize(fmt)
        if len(payload) - pos < size:
            break
        values[name] = struct.unpack_from("<" + fmt, payload, pos)[0]
        pos += size
    for name in ("robot_class", "subclass", "serial_number"):
        values.setdefault(name, "")
    return ConfigPacket(**values)


def encode_config(config: ConfigPacket) -> bytes:
    """The CONFIGpac payload of ``config``, fields written up to the first None."""
    parts = [bytes([CONFIG_PAC])]
    for name, fmt in _CONFIG_FIELDS:
        value = getattr(config, name)
        if value is None:
            break
        if fmt == "s":
            parts.append(value.encode("latin-1") + b"\0")
        else:
            parts.append(struct.pack("<" + fmt, value))
    return b"".join(parts)
