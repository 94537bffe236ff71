"""The P2OS / ARCOS serial protocol, as the Pioneer Arm's controller speaks it.

Framing, both directions::

    0xFA 0xFB  N  payload…  chk_hi chk_lo       N = len(payload) + 2, at most 200

The checksum adds the payload as 16-bit big-endian words (an odd last byte is XORed in),
kept to 16 bits, and is sent high byte first. Integer arguments are sent low byte first
after an argument-type byte: 0x3B positive, 0x1B negative (absolute value), 0x2B string
(length byte, then the bytes).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

HEADER = b"\xfa\xfb"
MAX_N = 200

ARG_INT, ARG_NINT, ARG_STR = 0x3B, 0x1B, 0x2B

# client commands
SYNC0 = PULSE = 0
SYNC1 = OPEN = 1
SYNC2 = CLOSE = 2
HOSTBAUD = 50
ARM_INFO, ARM_STATUS, ARM_INIT, ARM_CHECK, ARM_POWER = 70, 71, 72, 73, 74
ARM_HOME, ARM_PARK, ARM_POS, ARM_SPEED, ARM_STOP = 75, 76, 77, 78, 79
ARM_AUTOPARK, ARM_GRIPPARK = 80, 81
ALL_JOINTS = 255

# controller replies (SIP types)
ARMPAC, ARMINFOPAC = 0xA0, 0xA1

BAUD_CODES = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}


def checksum(payload: bytes) -> int:
    total = 0
    for i in range(0, len(payload) - 1, 2):
        total = (total + ((payload[i] << 8) | payload[i + 1])) & 0xFFFF
    if len(payload) % 2:
        total ^= payload[-1]
    return total


def frame(payload: bytes) -> bytes:
    if len(payload) + 2 > MAX_N:
        raise ValueError(f"P2OS packet too long ({len(payload) + 2} > {MAX_N})")
    chk = checksum(payload)
    return HEADER + bytes([len(payload) + 2]) + payload + bytes([chk >> 8, chk & 0xFF])


def command(cmd: int, arg: int | str | bytes | None = None) -> bytes:
    """One framed client command, with an integer or string argument."""
    payload = bytes([cmd])
    if isinstance(arg, int):
        kind = ARG_INT if arg >= 0 else ARG_NINT
        a = abs(arg)
        if a > 0xFFFF:
            raise ValueError(f"P2OS integer argument out of range: {arg}")
        payload += bytes([kind, a & 0xFF, a >> 8])
    elif arg is not None:
        data = arg.encode() if isinstance(arg, str) else arg
        if len(data) > 199:
            raise ValueError("P2OS string argument longer than 199 bytes")
        payload += bytes([ARG_STR, len(data)]) + data
    return frame(payload)


def int_arg(payload: bytes) -> int | None:
    """The integer argument of a command payload, if it has one."""
    if len(payload) >= 4 and payload[1] in (ARG_INT, ARG_NINT):
        value = payload[2] | (payload[3] << 8)
        return value if payload[1] == ARG_INT else -value
    return None


def joint_arg(joint: int, value: int) -> int:
    """ARM_POS / ARM_SPEED argument: low byte the value, high byte the joint (1-6)."""
    return ((joint & 0xFF) << 8) | (value & 0xFF)


class PacketReader:
    """Splits a byte stream into payloads; after garbage or a bad checksum it drops bytes up
    to the next 0xFA 0xFB and carries on.

    Payloads may hold 0xFA 0xFB themselves (a position of 250 next to 251), so after a
    corrupted packet the next header found can be a fake one whose length byte promises
    more than has come. Waiting for it would hold back the real packets behind it; if a
    complete packet with a good checksum already follows, the fake is dropped instead.
    """

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.dropped = 0  # bytes thrown away while resynchronising
        self.bad = 0  # packets with a bad checksum or length

    def feed(self, data: bytes) -> Iterator[bytes]:
        self.buffer += data
        buf = self.buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                keep = 1 if buf.endswith(HEADER[:1]) else 0
                self.dropped += len(buf) - keep
                del buf[: len(buf) - keep]
                return
            if start:
                self.dropped += start
                del buf[:start]
            found = _packet_at(buf, 0)
            if found is _INCOMPLETE:
                later = _complete_packet_at(buf, 2)
                if later is None:
                    return
                self.bad += 1
                self.dropped += later
                del buf[:later]
            elif found is None:
                self.bad += 1
                self.dropped += 2
                del buf[:2]  # resync: look for the next header after this one
            else:
                assert isinstance(found, bytes)
                del buf[: len(found) + 5]
                yield found


_INCOMPLETE = object()  # not all of the packet has come yet


def _packet_at(buf: bytearray, k: int) -> bytes | object | None:
    """The payload of the packet whose header is at ``k``; None if its length or checksum
    is bad; ``_INCOMPLETE`` if more bytes are needed to tell."""
    if len(buf) < k + 3:
        return _INCOMPLETE
    n = buf[k + 2]
    if n < 3 or n > MAX_N:
        return None
    if len(buf) < k + 3 + n:
        return _INCOMPLETE
    payload = bytes(buf[k + 3 : k + 1 + n])
    return payload if (buf[k + 1 + n] << 8) | buf[k + 2 + n] == checksum(payload) else None


def _complete_packet_at(buf: bytearray, start: int) -> int | None:
    """Where the first complete packet with a good checksum begins at or after ``start``."""
    k = buf.find(HEADER, start)
    while k >= 0:
        if isinstance(_packet_at(buf, k), bytes):
            return k
        k = buf.find(HEADER, k + 1)
    return None


@dataclass(frozen=True)
class ArmPac:
    """ARMpac (0xA0): power, connection, which joints move, and six positions (ticks)."""

    powered: bool
    connected: bool
    moving: tuple[bool, ...]
    ticks: tuple[int, ...]


def parse_armpac(payload: bytes, status_first: bool = True) -> ArmPac:
    """``status_first``: the manual's and Player's order (status byte, then motion byte);
    False: ARIA's reading of the two bytes as one little-endian word, motion bits low."""
    if len(payload) < 9 or payload[0] != ARMPAC:
        raise ValueError("not an ARMpac")
    status, motion = (payload[1], payload[2]) if status_first else (payload[2], payload[1])
    return ArmPac(bool(status & 1), bool(status & 2), tuple(bool(motion >> i & 1) for i in range(6)),
                  tuple(payload[3:9]))


def encode_armpac(pac: ArmPac, status_first: bool = True) -> bytes:
    status = int(pac.powered) | int(pac.connected) << 1
    motion = sum(1 << i for i, m in enumerate(pac.moving) if m)
    pair = (status, motion) if status_first else (motion, status)
    return frame(bytes([ARMPAC, *pair, *pac.ticks]))


@dataclass(frozen=True)
class JointInfo:
    """One joint's FLASH parameters from ARMINFOpac."""

    speed: int
    home: int
    min: int
    center: int
    max: int
    ticks_per_90: int


@dataclass(frozen=True)
class ArmInfo:
    version: str
    joints: tuple[JointInfo, ...]


def parse_arminfo(payload: bytes) -> ArmInfo:
    if not payload or payload[0] != ARMINFOPAC:
        raise ValueError("not an ARMINFOpac")
    end = payload.index(0, 1)
    version = payload[1:end].decode("ascii", "replace")
    count = payload[end + 1]
    data = payload[end + 2 :]
    if len(data) < 6 * count:
        raise ValueError(f"ARMINFOpac too short for {count} joints")
    joints = tuple(JointInfo(*data[6 * i : 6 * i + 6]) for i in range(count))
    return ArmInfo(version, joints)


def encode_arminfo(info: ArmInfo) -> bytes:
    body = bytes([ARMINFOPAC]) + info.version.encode() + b"\0" + bytes([len(info.joints)])
    for j in info.joints:
        body += bytes([j.speed, j.home, j.min, j.center, j.max, j.ticks_per_90])
    return frame(body)
