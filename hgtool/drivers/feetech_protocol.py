"""Feetech SCS/STS serial-bus servo packets (the STS3215 of the SO-100/SO-101 arms), as
Feetech's protocol manual and SCServo SDK give them (../shared/reference/feetech-sts.md):

    instruction:  0xFF 0xFF  ID  LEN  INSTR  P1 … Pn  CHK
    status:       0xFF 0xFF  ID  LEN  ERROR  P1 … Pn  CHK

LEN = n + 2, CHK = ~(ID + LEN + INSTR/ERROR + ΣP) & 0xFF, 2-byte values little-endian,
signed registers sign-magnitude. Pure functions and a reader; no I/O.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

HEADER = b"\xff\xff"
BROADCAST = 0xFE
PING, READ, WRITE, SYNC_READ, SYNC_WRITE = 0x01, 0x02, 0x03, 0x82, 0x83

# the STS3215's control table (model number 777)
MODEL_NUMBER, MIN_POSITION_LIMIT, MAX_POSITION_LIMIT = 3, 9, 11
TORQUE_ENABLE, ACCELERATION, GOAL_POSITION, GOAL_SPEED = 40, 41, 42, 46
TORQUE_LIMIT = 48  # RAM, 0-1000 (per mille of the most torque; unverified)
LOCK, PRESENT_POSITION, MOVING = 55, 56, 66
STS3215 = 777
STEPS_PER_TURN = 4096  # 0.088° a step; 2048 is the middle
POSITION_SIGN_BIT = 15


def checksum(body: bytes) -> int:
    """~(ID + LEN + INSTR + ΣP) & 0xFF over ``body`` = ID, LEN, INSTR, P…"""
    return ~sum(body) & 0xFF


def packet(servo: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction (or, with ``instruction`` the error byte, a status) packet."""
    body = bytes([servo, len(params) + 2, instruction]) + params
    return HEADER + body + bytes([checksum(body)])


def u16(value: int) -> bytes:
    return bytes([value & 0xFF, (value >> 8) & 0xFF])


def read_u16(data: bytes | bytearray, at: int = 0) -> int:
    return data[at] | (data[at + 1] << 8)


def to_sign_magnitude(value: int, bit: int = POSITION_SIGN_BIT) -> int:
    """A signed value as the servo stores it: magnitude, and ``bit`` set when negative."""
    return (-value | (1 << bit)) if value < 0 else value


def from_sign_magnitude(raw: int, bit: int = POSITION_SIGN_BIT) -> int:
    magnitude = raw & ((1 << bit) - 1)
    return -magnitude if raw & (1 << bit) else magnitude


def sync_write(address: int, values: dict[int, bytes]) -> bytes:
    """One SYNC_WRITE of equal-length ``values`` (servo id → data) at ``address``."""
    lengths = {len(v) for v in values.values()}
    if len(lengths) != 1:
        raise ValueError("sync write: every servo's data must have the same length")
    size = lengths.pop()
    params = bytes([address, size]) + b"".join(bytes([i]) + v for i, v in values.items())
    return packet(BROADCAST, SYNC_WRITE, params)


def sync_read(address: int, size: int, servos: Sequence[int]) -> bytes:
    return packet(BROADCAST, SYNC_READ, bytes([address, size, *servos]))


class PacketReader:
    """Packets out of a byte stream: (id, instruction or error, params). A packet whose
    checksum is wrong is dropped, and reading resynchronises on the next header."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.bad = 0  # packets dropped for their checksum

    def feed(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        self.buffer += data
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                del self.buffer[:-1]  # keep a lone 0xFF: it may begin the next header
                return
            del self.buffer[:start]
            if len(self.buffer) < 4:
                return
            length = self.buffer[3]
            if length < 2:
                del self.buffer[:1]
                continue
            end = 4 + length
            if len(self.buffer) < end:
                return
            body, chk = bytes(self.buffer[2:end - 1]), self.buffer[end - 1]
            if checksum(body) != chk:
                self.bad += 1
                del self.buffer[:1]  # the real header may begin at the next byte
                continue
            del self.buffer[:end]
            yield body[0], body[2], body[3:]
