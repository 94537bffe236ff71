"""The object's pixels: an HSV threshold and a morphological opening, computed only where
they can be set.

The opening with a k×k square keeps only pixels that lie in a k×k square of the
threshold's pixels (a square may hang over the border, which it counts as set), and every
such square holds a pixel of the grid of every k-th row and column and the last. So the
threshold on that grid, a ninth of the frame, says where the opened mask can be set at
all: within k of the grid's pixels that pass. The mask is thresholded and opened only in
that box (with k more around it, for the opening to see what the whole frame's sees) and
is zero elsewhere: the same mask, to the bit, as thresholding and opening the whole frame
(``tests/test_colour_mask.py``), in half the time for an object a sixth of the frame
across at 320×240.

The grid need not be thresholded exactly: any superset of its passing pixels bounds the
mask as well (the box is then only larger). Where the hue range lies inside one sector of
OpenCV's hue circle, the pixels that pass have that sector's channel c as their value V,
and their saturation bounds the other two: a·c − (o₁ + o₂)/2 ≥ 0 (:func:`sieve`), one
``cv2.transform`` in half the exact threshold's time, checked on all 2²⁴ colours.
"""

from __future__ import annotations

import cv2
import numpy as np

from hgtool.pinhole import Box

Hsv = tuple[int, int, int]
DENSE_SHARE = 0.5  # a box over this share of the frame: the whole frame at once is as quick


def threshold(image_bgr: np.ndarray, low: Hsv, high: Hsv) -> np.ndarray:
    """The pixels whose HSV lies in ``low``..``high`` (255) as a mask; the hue range wraps
    around 180 when low's hue is above high's (reds)."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    if low[0] <= high[0]:
        return cv2.inRange(hsv, low, high)
    # saturation and value in range, hue not in the gap between high and low: the same
    # pixels as two ranges, in less time
    gap = cv2.inRange(cv2.extractChannel(hsv, 0), high[0] + 1, low[0] - 1)
    return cv2.subtract(cv2.inRange(hsv, (0, low[1], low[2]), (255, high[1], high[2])), gap)


# OpenCV's 8-bit hue (0..179) by which channel is V, the largest (ties go to R, then G):
# R's runs from 150 through 0 to 30, G's from 30 to 90, B's from 90 to 150
_SECTORS = ((2, lambda h: h <= 29 or h >= 151), (1, lambda h: 31 <= h <= 89),
            (0, lambda h: 91 <= h <= 149))


def sieve(low: Hsv, high: Hsv) -> np.ndarray | None:
    """A ``cv2.transform`` matrix (1×4, on BGR) giving a nonzero value for every pixel the
    threshold ``low``..``high`` passes, and for some more; None where the hue range does
    not lie inside one sector. A pixel that passes has V = c, the sector's channel, and
    saturation S ≥ S_low, so its smallest channel is at most c·(1 − (S_low − ½)/255) (S is
    rounded) and the other two sum to at most c·(2 − (S_low − ½)/255)."""
    hues = range(low[0], high[0] + 1) if low[0] <= high[0] else [*range(low[0], 180),
                                                                   *range(high[0] + 1)]
    for channel, inside in _SECTORS:
        if all(inside(h) for h in hues):
            m = np.array([[-0.5, -0.5, -0.5, 1.0]], np.float32)  # +1: a pixel on the bound is 1
            m[0, channel] = 1.0 - (low[1] - 0.5) / 510 + 0.005  # a margin for the rounding
            return m
    return None


class ColourMask:
    """``mask(image)``: the pixels of the colour ``low``..``high`` after an opening with a
    ``kernel_px`` square (none for 1), computed where the sampled grid says they can be."""

    def __init__(self, low: Hsv, high: Hsv, kernel_px: int = 3) -> None:
        self.low, self.high, self.k = low, high, kernel_px
        self.kernel = (cv2.getStructuringElement(cv2.MORPH_RECT, (kernel_px, kernel_px))
                       if kernel_px > 1 else None)
        self._sieve = sieve(low, high)  # for the grid: a superset of what passes, sooner
        self._grids: dict[tuple[int, int], tuple[list[int], list[int],
                                                 tuple[np.ndarray, np.ndarray]]] = {}

    def full(self, image_bgr: np.ndarray) -> np.ndarray:
        """The mask from the whole frame at once."""
        mask = threshold(image_bgr, self.low, self.high)
        if self.kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self.kernel)
        return mask

    def __call__(self, image_bgr: np.ndarray) -> np.ndarray:
        part, (x0, y0, x1, y1) = self.part(image_bgr)
        h, w = image_bgr.shape[:2]
        if (x0, y0, x1, y1) == (0, 0, w, h):
            return part
        mask = np.zeros((h, w), np.uint8)
        mask[y0:y1, x0:x1] = part
        return mask

    def part(self, image_bgr: np.ndarray) -> tuple[np.ndarray, Box]:
        """The mask in the box (x0, y0, x1, y1) outside which it is zero, and the box: all a
        detector needs to read, without a frame of zeros around it."""
        h, w = image_bgr.shape[:2]
        if self.kernel is None or min(w, h) < 4 * self.k:
            return self.full(image_bgr), (0, 0, w, h)
        rows, cols, maps = self._grid(w, h)
        grid = cv2.remap(image_bgr, *maps, cv2.INTER_NEAREST)
        rule = self._sieve if grid.ndim == 3 else None
        coarse = threshold(grid, self.low, self.high) if rule is None else cv2.transform(grid, rule)
        bx, by, bw, bh = cv2.boundingRect(coarse)
        if rule is not None and bw * bh > DENSE_SHARE * coarse.size:  # much let through (a
            bx, by, bw, bh = cv2.boundingRect(threshold(grid, self.low, self.high))  # warm table)
        if bw == 0:  # no sampled pixel has the colour: nothing survives the opening
            return np.zeros((0, 0), np.uint8), (0, 0, 0, 0)
        k = self.k
        # the opened mask can be set within k of a sampled pixel that passes; it is as
        # the full frame's where the opening sees k beyond that
        x0, x1 = cols[bx] - k, cols[bx + bw - 1] + k + 1
        y0, y1 = rows[by] - k, rows[by + bh - 1] + k + 1
        cx0, cy0, cx1, cy1 = max(x0 - k, 0), max(y0 - k, 0), min(x1 + k, w), min(y1 + k, h)
        if (cx1 - cx0) * (cy1 - cy0) > DENSE_SHARE * w * h:
            return self.full(image_bgr), (0, 0, w, h)
        part = self.full(image_bgr[cy0:cy1, cx0:cx1])
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        return part[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0], (x0, y0, x1, y1)

    def _grid(self, w: int, h: int) -> tuple[list[int], list[int], tuple[np.ndarray, np.ndarray]]:
        """The grid's rows and columns: every ``k``-th and the last (a square the opening
        keeps may hang over the border, which it counts as set), and the maps for
        ``cv2.remap`` to sample them."""
        if (w, h) not in self._grids:
            rows = sorted({*range(0, h, self.k), h - 1})
            cols = sorted({*range(0, w, self.k), w - 1})
            map_x = np.tile(np.array(cols, np.float32), (len(rows), 1))
            map_y = np.tile(np.array(rows, np.float32)[:, None], (1, len(cols)))
            self._grids[(w, h)] = rows, cols, (map_x, map_y)
        return self._grids[(w, h)]
