"""The recorded frames' JPEG, and a frame drawn over a bank's frame encoded by splicing.

Every frame is encoded with a restart marker after each row of MCUs (16 pixel rows at
4:2:0: the standard's restart interval, which every decoder reads). A row's entropy-coded
segment then depends on that row's pixels alone: its blocks are transformed and quantised
on their own, the DC prediction starts afresh at each marker, and the chroma is averaged
within the row. So for a frame that is a bank's frame with a box drawn over it (the
simulated camera's, :class:`hgtool.drivers.base.FrameBasis`), the rows the box does not
touch are the bank frame's own segments, encoded once, and only the rows it touches are
encoded now, as a band: spliced, the same bytes as encoding the whole frame
(``tests/test_jpeg.py``), in a third of the time for the default scene's object. The
encoder checks the claim on each bank frame before it relies on it (an encoder that
splits rows otherwise is only ever asked for whole frames).
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from hgtool.pinhole import Box

QUALITY = 85
MCU_PX = 16  # an MCU's size at 4:2:0 (the luma's 2×2 blocks over one of each chroma)
# the bank, which of its frames, the box drawn over it (x0, y0, x1, y1): a FrameBasis
Basis = tuple[np.ndarray, int, Box]
_RESTART = re.compile(rb"\xff[\xd0-\xd7]")  # in entropy-coded data a 0xFF is stuffed or a marker
_EOI = b"\xff\xd9"
_BANKS_KEPT = 4


def fits(bank: np.ndarray, bgr: np.ndarray) -> bool:
    """Whether ``bgr`` can be one of ``bank``'s frames: their size and type."""
    return bank.shape[1:] == bgr.shape and bank.dtype == bgr.dtype


def params(width: int, quality: int = QUALITY) -> list[int]:
    """cv2.imencode's parameters: 4:2:0, and a restart marker after each row of MCUs."""
    return [cv2.IMWRITE_JPEG_QUALITY, quality,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420,
            cv2.IMWRITE_JPEG_RST_INTERVAL, -(-width // MCU_PX)]


def marker(row: int) -> bytes:
    """The restart marker that ends MCU row ``row`` (RST0..RST7, in turn)."""
    return bytes((0xFF, 0xD0 + row % 8))


def scan_start(jpeg: bytes) -> tuple[int, int]:
    """Where the start-of-scan marker is, and where the entropy-coded data after it begins."""
    at = 2  # past SOI; each segment: a marker, and a length that counts itself
    while jpeg[at] == 0xFF:
        kind, length = jpeg[at + 1], int.from_bytes(jpeg[at + 2 : at + 4], "big")
        if kind == 0xDA:
            return at, at + 2 + length
        at += 2 + length
    raise ValueError("no start of scan in the JPEG")


def _ended(segments: list[bytes], first: int, last: int) -> list[bytes]:
    """MCU rows ``first``… as the frame holds them: each segment with the restart marker
    that follows it, but for row ``last``, the frame's last."""
    return [s + marker(r) if r < last else s for r, s in enumerate(segments, first)]


class _Rows:
    """One frame's JPEG cut at its restart markers: the header, each MCU row's segment, and
    the segments with the marker that follows each (none after the last)."""

    def __init__(self, jpeg: bytes) -> None:
        self.sos, self.start = scan_start(jpeg)
        self.head = jpeg[: self.start]
        self.segments = _RESTART.split(jpeg[self.start : -len(_EOI)])
        self.rows = _ended(self.segments, 0, len(self.segments) - 1)


class JpegEncoder:
    """``encode(bgr, basis)``: the frame's JPEG; a frame with a basis by splicing."""

    def __init__(self, quality: int = QUALITY) -> None:
        self.quality = quality
        # id(bank) → the bank (held, so that its id stays its own) and its frames' rows,
        # or None for a frame whose rows the check refused
        self._banks: dict[int, tuple[np.ndarray, dict[int, _Rows | None]]] = {}

    def encode(self, bgr: np.ndarray, basis: Basis | None = None) -> bytes:
        if basis is not None:
            spliced = self._spliced(bgr, *basis)
            if spliced is not None:
                return spliced
        return self._whole(bgr)

    def _whole(self, bgr: np.ndarray) -> bytes:
        ok, jpeg = cv2.imencode(".jpg", bgr, params(bgr.shape[1], self.quality))
        if not ok:
            raise ValueError("JPEG encoding failed")
        return jpeg.tobytes()

    def _spliced(self, bgr: np.ndarray, bank: np.ndarray, which: int,
                 box: Box) -> bytes | None:
        if not fits(bank, bgr) or bgr.ndim != 3:
            return None
        base = self._rows(bank, which)
        if base is None:
            return None
        x0, y0, x1, y1 = box
        if x1 <= x0 or y1 <= y0:  # nothing drawn: the bank's frame itself
            return b"".join((base.head, *base.rows, _EOI))
        r0, r1 = y0 // MCU_PX, -(-y1 // MCU_PX)
        band = self._whole(bgr[r0 * MCU_PX : r1 * MCU_PX])
        segments = _RESTART.split(band[base.start : -len(_EOI)])
        if len(segments) != r1 - r0 or band[base.sos : base.sos + 2] != b"\xff\xda":
            return None  # not cut as the bank's frame was: encode it whole
        drawn = _ended(segments, r0, len(base.rows) - 1)
        return b"".join((base.head, *base.rows[:r0], *drawn, *base.rows[r1:], _EOI))

    def _rows(self, bank: np.ndarray, which: int) -> _Rows | None:
        """Bank frame ``which``'s rows, encoded and checked the first time they are asked."""
        entry = self._banks.get(id(bank))
        if entry is None or entry[0] is not bank:
            while len(self._banks) >= _BANKS_KEPT:
                del self._banks[next(iter(self._banks))]
            entry = self._banks[id(bank)] = (bank, {})
        frames = entry[1]
        if which not in frames:
            frame = bank[which]
            rows = _Rows(self._whole(frame))
            n = -(-frame.shape[0] // MCU_PX)
            # the claim checked: a row for each MCU row, and a band of rows encodes as they do
            band = _Rows(self._whole(frame[MCU_PX * (n // 2) : MCU_PX * (n // 2 + 1)])) \
                if n > 1 else rows
            ok = len(rows.segments) == n and band.start == rows.start \
                and band.segments == rows.segments[n // 2 : n // 2 + 1]
            frames[which] = rows if ok else None
        return frames[which]
