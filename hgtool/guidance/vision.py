"""Find the brightly coloured object by colour thresholding.

HSV threshold (the range wraps around hue 180 when low > high, for reds), a morphological
opening against sensor noise, then the blob that is the object. With one blob, that one.
With more (a distractor of a similar hue), each is scored by how well it matches the
object the rig file describes and where it was: its shape (the rectangle's aspect ratio),
its size (f·√A/Z pixels at the depth Z the camera's height above the table gives, when
the detector is told it; else the size last seen), and its distance from where the object
was in the last frames. ``confidence`` (0..1) says how clearly it won: the best score's
share of the two best, times how well it matches. Works the same on rendered and real
webcam frames.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from hgtool.geometry import rig_intrinsics
from hgtool.guidance.colour_mask import ColourMask
from hgtool.pinhole import Intrinsics, side_px
from hgtool.rig import Rig, triple

NAN = float("nan")


@dataclass(frozen=True)
class Target:
    """The object as seen in one frame. Pixel coordinates from the top-left corner."""

    detected: bool
    u: float = NAN
    v: float = NAN
    offset_u: float = NAN  # u - W/2 (right positive)
    offset_v: float = NAN  # v - H/2 (down positive)
    width: float = 0.0  # bounding box, px
    height: float = 0.0
    area: float = 0.0  # px
    depth_m: float = NAN  # from the known object size; NaN when the object is cut by the border
    clipped: bool = False  # touches the image border: only part of it is in view
    confidence: float = 1.0  # how sure the detector is that this is the object (0..1)
    # the object's edges against the image's u axis, toward +v (deg, −45..45: a block is the
    # same every 90°); NaN when no edge of it is in view long enough to tell
    angle_deg: float = NAN

    @property
    def size_px(self) -> float:
        """The object's side in pixels (:func:`side_px`); NaN when it is not seen."""
        return side_px(self.width, self.height, self.area, self.clipped) if self.detected else NAN

    def inside(self, half_side_px: float) -> bool:
        """Whether the object's centre lies inside the centre square '□' of that half side."""
        return (
            self.detected
            and abs(self.offset_u) <= half_side_px
            and abs(self.offset_v) <= half_side_px
        )


NOT_FOUND = Target(detected=False, confidence=0.0)
TRACK_FRAMES = 15  # a position older than this many frames says nothing of where it is

Point = tuple[float, float]


def paper_marks(center: Point, half_side: float,
                target: Target) -> tuple[list[Point], list[tuple[Point, Point]]]:
    """The marks of the paper's view (its Figure 6): the corners of the centre square '□',
    and the two strokes of the '+' at the object, each as long as the object is wide or
    tall (none when the object is not seen). Pixel coordinates."""
    cx, cy = center
    box = [(cx - half_side, cy - half_side), (cx + half_side, cy - half_side),
           (cx + half_side, cy + half_side), (cx - half_side, cy + half_side)]
    if not target.detected:
        return box, []
    u, v, hw, hh = target.u, target.v, target.width / 2, target.height / 2
    return box, [((u - hw, v), (u + hw, v)), ((u, v - hh), (u, v + hh))]


MIN_EDGE_PX = 8.0  # a cut block's angle is read off a visible edge at least this long


def edge_angle_deg(contour: np.ndarray, size: tuple[int, int] | None = None) -> float:
    """The angle (deg, −45..45) of a blob's edges from the image's u axis toward +v, folded
    to the quarter turn (a block's faces repeat every 90°): its minimum-area rectangle's;
    for a blob cut by the border of an image of ``size`` (w, h), its longest straight edge
    that is not the border's (NaN if none is ``MIN_EDGE_PX`` long)."""
    if size is None:
        _, _, angle = cv2.minAreaRect(contour)
        return (float(angle) + 45.0) % 90.0 - 45.0
    w, h = size
    poly = cv2.approxPolyDP(contour, 1.5, True)[:, 0, :].astype(float)
    best, angle = MIN_EDGE_PX, math.nan
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        on_border = any((abs(a[k] - e) <= 1 and abs(b[k] - e) <= 1)
                        for k, e in ((0, 0), (0, w - 1), (1, 0), (1, h - 1)))
        length = math.hypot(*(b - a))
        if not on_border and length > best:
            best, angle = length, math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
    return angle if math.isnan(angle) else (angle + 45.0) % 90.0 - 45.0


class Detector:
    """The coloured object in a BGR frame: HSV threshold, opening, the largest blob, its
    centre, size and (from the known object size) distance."""

    @classmethod
    def for_rig(cls, rig: Rig, intrinsics: Intrinsics | None = None,
                depth_hint: Callable[[], float | None] | None = None) -> Detector:
        """The detector the rig file's ``[vision]`` and ``[camera]`` describe."""
        v = rig.vision
        return cls(intrinsics or rig_intrinsics(rig), triple(v.hsv_low), triple(v.hsv_high),
                   (v.object_size_mm[0] / 1000, v.object_size_mm[1] / 1000),
                   v.min_area_px, v.open_kernel_px, depth_hint)

    def __init__(self, intrinsics: Intrinsics, hsv_low: tuple[int, int, int],
                 hsv_high: tuple[int, int, int], object_size_m: tuple[float, float],
                 min_area_px: int = 20, open_kernel_px: int = 3,
                 depth_hint: Callable[[], float | None] | None = None) -> None:
        """``depth_hint``: how far below the camera the object's top lies now (m), if known
        (the arm's pose and the table's height): the size the object must have."""
        self.intrinsics = intrinsics
        self.low = triple(hsv_low)
        self.high = triple(hsv_high)
        self.object_area_m2 = object_size_m[0] * object_size_m[1]
        self.aspect = max(object_size_m) / min(object_size_m)
        self.depth_hint = depth_hint
        self._last: tuple[float, float, float] | None = None  # u, v, area of the object
        self._unseen = 0  # frames since
        self.min_area_px = min_area_px
        self.mask = ColourMask(self.low, self.high, open_kernel_px)  # image → the object's pixels

    def detect(self, image_bgr: np.ndarray) -> Target:
        part, (x0, y0, x1, y1) = self.mask.part(image_bgr)
        if x1 <= x0 or y1 <= y0:
            return self._lost()
        # contours are cheap on a sparse mask (connected components label every pixel), and
        # the same in the box the mask can be set in
        contours, _ = cv2.findContours(part, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE,
                                       offset=(x0, y0))
        if not contours:
            return self._lost()
        best, confidence = self._choose(contours) if len(contours) > 1 else (contours[0], 1.0)
        x, y, w, h = cv2.boundingRect(best)
        roi = part[y - y0 : y - y0 + h, x - x0 : x - x0 + w]
        if len(contours) > 1:  # the blob's own pixels: the mask inside its outline
            inside = np.zeros((h, w), np.uint8)
            cv2.drawContours(inside, [best], 0, 255, thickness=cv2.FILLED, offset=(-x, -y))
            roi = inside & roi
        m = cv2.moments(roi, binaryImage=True)
        area = m["m00"]
        if area < self.min_area_px:
            return self._lost()
        img_h, img_w = image_bgr.shape[:2]
        clipped = x == 0 or y == 0 or x + w == img_w or y + h == img_h
        # pixel centres are at +0.5 in the image's continuous coordinates
        u, v = x + m["m10"] / area + 0.5, y + m["m01"] / area + 0.5
        cx, cy = self.intrinsics.center
        # a flat object seen from above covers f²·A/Z² pixels
        depth = NAN if clipped else self.intrinsics.f * math.sqrt(self.object_area_m2 / area)
        angle = edge_angle_deg(best, (img_w, img_h) if clipped else None)
        self._last, self._unseen = (u, v, float(area)), 0
        return Target(True, u, v, u - cx, v - cy, float(w), float(h), float(area), depth, clipped,
                      round(confidence, 3), angle)

    def _lost(self) -> Target:
        self._unseen += 1
        return NOT_FOUND

    def _choose(self, contours: Sequence[np.ndarray]) -> tuple[np.ndarray, float]:
        """The blob most like the object (see the module's docs), and the confidence."""
        hint = self.depth_hint() if self.depth_hint is not None else None
        tracking = self._last is not None and self._unseen <= TRACK_FRAMES
        want_area = (self.intrinsics.f ** 2 * self.object_area_m2 / hint ** 2) if hint else \
            self._last[2] if tracking and self._last is not None else None
        scored = []
        for c in contours:
            area = cv2.contourArea(c)
            if area < self.min_area_px / 2:
                continue
            (cu, cv_), (rw, rh), _ = cv2.minAreaRect(c)
            ratio = max(rw, rh) / max(min(rw, rh), 1.0)
            match = math.exp(-abs(math.log(ratio / self.aspect)) / 0.3)  # shape
            if want_area:
                match *= math.exp(-abs(math.log(max(area, 1.0) / want_area)) / 0.5)  # size
            score = match
            if tracking and self._last is not None:
                gate = 3.0 * math.sqrt(max(self._last[2], 1.0))
                score *= math.exp(-math.hypot(cu - self._last[0], cv_ - self._last[1]) / gate)
            scored.append((score, match, c))
        if not scored:
            return max(contours, key=cv2.contourArea), 0.0
        scored.sort(key=lambda s: s[0], reverse=True)
        best_score, match, best = scored[0]
        second = scored[1][0] if len(scored) > 1 else 0.0
        share = best_score / (best_score + second) if best_score > 0 else 0.0
        return best, min(1.0, match) * share
