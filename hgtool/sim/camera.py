"""The simulated eye-in-hand camera: renders what the camera sees from its pose.

A uniform table with mild vignetting and the brightly coloured object lying on it, drawn
with anti-aliased, sub-pixel edges through the same pinhole model the detector assumes,
plus Gaussian sensor noise. BGR, like a webcam through OpenCV.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from hgtool.drivers.base import FrameBasis
from hgtool.pinhole import Box, Intrinsics, to_camera

OBJECT_THICKNESS_M = 0.01  # the simulated object's height: a 1 cm thick block
_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly
_NOISE_BANK = 8


@dataclass(frozen=True)
class SceneObject:
    """A flat rectangle on the table: centre (m, base frame), yaw (rad), size (m)."""

    x: float
    y: float
    yaw: float
    size: tuple[float, float]  # along its own x, y
    z: float  # height of its top face

    def corners(self) -> np.ndarray:
        """Its top face's corners (4×3, base frame; read-only, computed once: an object is
        drawn every frame, and one that moves is a new one)."""
        return self._corners

    def center(self) -> np.ndarray:
        """Its top face's centre (1×3, base frame; read-only)."""
        return self._center

    @cached_property
    def _corners(self) -> np.ndarray:
        hx, hy = self.size[0] / 2, self.size[1] / 2
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        rot = np.array([[c, -s], [s, c]])
        xy = local @ rot.T + np.array([self.x, self.y])
        out = np.column_stack([xy, np.full(4, self.z)])
        out.flags.writeable = False
        return out

    @cached_property
    def _center(self) -> np.ndarray:
        out = np.array([[self.x, self.y, self.z]])
        out.flags.writeable = False
        return out


@dataclass(frozen=True)
class Scene:
    """What makes a scene hard (the rig file's ``[sim]``; none of it by default): other
    objects and their colours, a table texture (grey levels), light that drifts, and the
    arm's shadow."""

    distractors: tuple[tuple[SceneObject, tuple[int, int, int]], ...] = ()
    texture: float = 0.0
    table_z: float = 0.0
    light_drift: float = 0.0
    white_balance_drift: float = 0.0
    period_s: float = 60.0
    shadow: float = 0.0  # the arm's shadow's depth at contact (0: none)
    shadow_radius_m: float = 0.03


SHADOW_FADE_M = 0.15  # fingertips this high: no shadow to see
JAW_BGR = (45, 45, 50)  # the gripper's fingers: dark grey, nothing like the object
TEXEL_M, TEXTURE_M = 0.002, 1.2  # the table's texture: 2 mm texels over 1.2 m around the base


Polygon = tuple[np.ndarray, tuple[int, ...]]  # an outline as cv2 draws it, and its colour


class Renderer:
    def __init__(self, intrinsics: Intrinsics, table_bgr: tuple[int, int, int],
                 object_bgr: tuple[int, int, int], noise_std: float, seed: int,
                 scene: Scene = Scene()) -> None:
        self.intrinsics = intrinsics
        self.object_bgr = tuple(int(c) for c in object_bgr)
        w, h = intrinsics.width, intrinsics.height
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        shade = (1.0 - 0.15 * r2)[..., None]  # lens vignetting, 15% at the corners
        self.table = np.clip(np.array(table_bgr, np.float32) * shade, 0, 255).astype(np.uint8)
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.noise_pos, self.noise_neg = noise_bank(rng, (h, w, 3), noise_std)
        self.with_noise = noise_std > 0
        self.scene, self.table_bgr = scene, np.array(table_bgr, np.float32)
        self.texture: np.ndarray | None = None
        if scene.texture > 0:  # blotches a few cm across, fixed to the table
            n = round(TEXTURE_M / TEXEL_M)
            raw = cv2.GaussianBlur(rng.normal(0.0, 1.0, (n, n)).astype(np.float32), (0, 0), 6)
            blotch = raw * (scene.texture / max(float(raw.std()), 1e-6))
            tex = np.clip(self.table_bgr[None, None, :] + blotch[..., None], 0, 255)
            self.texture = tex.astype(np.uint8)
            self.vignette = shade.astype(np.float32)
        # a table that looks the same from every pose: its noisy frames made once
        self.noisy_table: np.ndarray | None = None
        if self.with_noise and self.texture is None and scene.light_drift == 0 \
                and scene.white_balance_drift == 0 and scene.shadow == 0:
            bank = np.repeat(self.table[None], _NOISE_BANK, axis=0)
            for k in range(_NOISE_BANK):
                cv2.add(bank[k], self.noise_pos[k], dst=bank[k])
                cv2.subtract(bank[k], self.noise_neg[k], dst=bank[k])
            bank.flags.writeable = False
            self.noisy_table = bank
        self._basis: tuple[np.ndarray, FrameBasis] | None = None  # the last frame's
        # the last frame's outlines of the objects on the table, and what they were drawn
        # from: a read-only pose and the object (the distractors stay where they are)
        self._outlines: tuple[np.ndarray, SceneObject, list[Polygon]] | None = None

    def _table(self, camera_pose: np.ndarray) -> np.ndarray:
        """The table as the camera sees it: its texture through the plane's homography."""
        if self.texture is None:
            return self.table.copy()
        k = np.array([[self.intrinsics.f, 0, self.intrinsics.center[0]],
                      [0, self.intrinsics.f, self.intrinsics.center[1]], [0, 0, 1.0]])
        r, t = camera_pose[:3, :3], camera_pose[:3, 3]
        half = TEXTURE_M / 2
        # texel (i, j) lies at (−half + i·s, −half + j·s, table_z) in the base frame
        origin = np.array([-half, -half, self.scene.table_z]) - t
        h = k @ r.T @ np.column_stack([[TEXEL_M, 0, 0], [0, TEXEL_M, 0], origin])
        w, hh = self.intrinsics.width, self.intrinsics.height
        image = cv2.warpPerspective(self.texture, h, (w, hh), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE)
        return (image.astype(np.float32) * self.vignette).astype(np.uint8)

    def _light(self, image: np.ndarray, t: float) -> np.ndarray:
        """The light's level and colour as they drift (a slow sine, channels out of step)."""
        s = self.scene
        if s.light_drift == 0 and s.white_balance_drift == 0:
            return image
        phase = 2 * math.pi * t / s.period_s
        gains = [1.0 + s.light_drift * math.sin(phase)
                 + s.white_balance_drift * math.sin(phase * 1.7 + 2.1 * c) for c in range(3)]
        return cv2.multiply(image, (gains[0], gains[1], gains[2], 1.0), dtype=cv2.CV_8U)

    def _polygon(self, obj: SceneObject, camera_pose: np.ndarray) -> np.ndarray | None:
        """The object's outline as cv2.fillConvexPoly takes it (fixed point, ``_SHIFT``
        bits), or None when it cannot be drawn (behind the camera, or far off the image)."""
        corners = self.object_pixels(obj, camera_pose)
        return None if corners is None else _fixed(corners)

    def _jaw(self, box: np.ndarray, camera_pose: np.ndarray) -> np.ndarray | None:
        """A box's (a finger's) outline as it covers the image, as :meth:`_polygon`'s."""
        cam = to_camera(box, camera_pose)
        if not (cam[:, 2] > 5e-3).all():
            return None
        return _fixed(cv2.convexHull(self.intrinsics.project(cam).astype(np.float32))
                      .reshape(-1, 2))

    def object_pixels(self, obj: SceneObject, camera_pose: np.ndarray) -> np.ndarray | None:
        """The object's corners in pixels (4×2), or None when it is behind the camera."""
        cam = to_camera(obj.corners(), camera_pose)
        if (cam[:, 2] <= 1e-3).any():
            return None
        return self.intrinsics.project(cam)

    def _shadow(self, image: np.ndarray, camera_pose: np.ndarray,
                tip: tuple[float, float, float]) -> np.ndarray:
        """The arm's shadow on the table under the fingertips at ``tip`` (base frame):
        ``shadow`` deep at contact, fading to nothing by ``SHADOW_FADE_M`` up, wider and
        softer as it fades (a lamp of some size over the table)."""
        s = self.scene
        height = max(tip[2] - s.table_z, 0.0)
        depth = s.shadow * max(0.0, 1.0 - height / SHADOW_FADE_M)
        if depth <= 0.0:
            return image
        radius = s.shadow_radius_m * (1.0 + 2.0 * height / SHADOW_FADE_M)
        a = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
        ring = np.column_stack([tip[0] + radius * np.cos(a), tip[1] + radius * np.sin(a),
                                np.full(len(a), s.table_z)])
        cam = to_camera(ring, camera_pose)
        if (cam[:, 2] <= 1e-3).any():
            return image
        pts = self.intrinsics.project(cam)
        if not (np.abs(pts) < 1e5).all():
            return image
        # a soft shadow has no detail to lose: drawn and blurred at a quarter of the size
        h, w = image.shape[:2]
        small = np.zeros((h // 4 + 1, w // 4 + 1), np.float32)
        cv2.fillConvexPoly(small, np.round(pts * 4).astype(np.int32), 1.0, cv2.LINE_AA, 4)
        soft = 1.0 + 12.0 * height / SHADOW_FADE_M  # px, full size
        small = cv2.GaussianBlur(small, (0, 0), max(soft / 4, 0.5))
        light = cv2.resize(1.0 - depth * small, (w + 4 - w % 4, h + 4 - h % 4),
                           interpolation=cv2.INTER_LINEAR)[:h, :w]
        return cv2.multiply(image, cv2.merge([light] * 3), dtype=cv2.CV_8U)

    def render(self, obj: SceneObject, camera_pose: np.ndarray, t: float = 0.0,
               solids: Sequence[np.ndarray] = (),
               tip: tuple[float, float, float] | None = None) -> np.ndarray:
        """The view from ``camera_pose`` at time ``t``; ``solids``: boxes in front of the
        table (8 corners each, base frame: the gripper's fingers), drawn dark over it all;
        ``tip``: where the fingertips are (base frame), for the arm's shadow."""
        flat = self._flat(obj, camera_pose)
        jaws: list[Polygon] = []
        for box in solids:
            pts = self._jaw(box, camera_pose)
            if pts is not None:
                jaws.append((pts, JAW_BGR))
        k = int(self.rng.integers(_NOISE_BANK)) if self.with_noise else 0
        if self.noisy_table is not None:
            return self._render_on_fixed_table(flat + jaws, k)
        image = self._table(camera_pose)
        for pts, bgr in flat:
            cv2.fillConvexPoly(image, pts, bgr, cv2.LINE_AA, _SHIFT)
        if tip is not None and self.scene.shadow > 0:
            image = self._shadow(image, camera_pose, tip)
        for pts, bgr in jaws:
            cv2.fillConvexPoly(image, pts, bgr, cv2.LINE_AA, _SHIFT)
        image = self._light(image, t)
        if self.with_noise:
            cv2.add(image, self.noise_pos[k], dst=image)
            cv2.subtract(image, self.noise_neg[k], dst=image)
        return image

    def _flat(self, obj: SceneObject, camera_pose: np.ndarray) -> list[Polygon]:
        """The outlines of what lies on the table, the object on top of the distractors; a
        pose that cannot change (read-only) and is the last frame's sees the same ones."""
        last = self._outlines
        if last is not None and last[0] is camera_pose and last[1] is obj:
            return last[2]
        flat: list[Polygon] = []
        for other, bgr in (*self.scene.distractors, (obj, self.object_bgr)):
            pts = self._polygon(other, camera_pose)
            if pts is not None:
                flat.append((pts, bgr))
        if not camera_pose.flags.writeable:
            self._outlines = (camera_pose, obj, flat)
        return flat

    def basis(self, image: np.ndarray) -> FrameBasis | None:
        """What ``image``, the last frame rendered, was made from, if it was drawn on the
        fixed table (it is then read-only: a change would make its basis untrue)."""
        return self._basis[1] if self._basis is not None and self._basis[0] is image else None

    def _render_on_fixed_table(self, polygons: list[Polygon], k: int) -> np.ndarray:
        """What :meth:`render` draws, to the bit, when the table looks the same from every
        pose (no texture, light or shadow): the table with noise bank ``k``'s noise is made
        once, and only the box the polygons cover is drawn and given its noise."""
        image, box = self._on_fixed_table(polygons, k)
        assert self.noisy_table is not None
        image.flags.writeable = False
        self._basis = (image, FrameBasis(self.noisy_table, k, box))
        return image

    def _on_fixed_table(self, polygons: list[Polygon], k: int
                        ) -> tuple[np.ndarray, Box]:
        assert self.noisy_table is not None
        image = self.noisy_table[k].copy()
        if not polygons:
            return image, (0, 0, 0, 0)
        h, w = image.shape[:2]
        # the pixels the outlines touch (in Python ints: a few points, where numpy's calls
        # cost more than the comparisons); an anti-aliased edge reaches a pixel past the
        # outline: two of margin
        xs, ys = zip(*(xy for pts, _ in polygons for xy in (pts >> _SHIFT).tolist()),
                     strict=True)
        x0, y0 = max(min(xs) - 2, 0), max(min(ys) - 2, 0)
        x1, y1 = min(max(xs) + 3, w), min(max(ys) + 3, h)
        if x0 >= x1 or y0 >= y1:
            return image, (0, 0, 0, 0)
        patch = self.table[y0:y1, x0:x1].copy()
        origin = np.array([x0, y0], np.int32) << _SHIFT
        for pts, bgr in polygons:
            cv2.fillConvexPoly(patch, pts - origin, bgr, cv2.LINE_AA, _SHIFT)
        cv2.add(patch, self.noise_pos[k][y0:y1, x0:x1], dst=patch)
        cv2.subtract(patch, self.noise_neg[k][y0:y1, x0:x1], dst=patch)
        image[y0:y1, x0:x1] = patch
        return image, (x0, y0, x1, y1)


def noise_bank(rng: np.random.Generator, shape: tuple[int, int, int], std: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """``_NOISE_BANK`` frames of Gaussian sensor noise (``std`` grey levels), as their
    positive and negative parts (cv2.add and subtract saturate on uint8). Drawn a frame at
    a time (the same draws as all at once), so that what is cast is still in the cache:
    0.03 s less of set-up than a bank's arrays at once."""
    pos = np.empty((_NOISE_BANK, *shape), np.uint8)
    neg = np.empty((_NOISE_BANK, *shape), np.uint8)
    part = np.empty(shape)
    for k in range(_NOISE_BANK):
        noise = rng.normal(0.0, std, size=shape)
        pos[k] = np.clip(noise, 0, 255, out=part)
        neg[k] = np.clip(np.negative(noise, out=noise), 0, 255, out=part)
    return pos, neg


_FIXED_LIMIT = (1 << 30) >> _SHIFT  # cv2's fixed-point coordinates must not overflow


def _fixed(pixels: np.ndarray) -> np.ndarray | None:
    """Pixel coordinates as cv2.fillConvexPoly takes them: ``_SHIFT`` fractional bits,
    shifted by half a pixel (it samples pixel centres at integer coordinates); None when
    they are too far off the image to draw (checked before the cast, which would wrap)."""
    pts = np.rint((pixels - 0.5) * (1 << _SHIFT))  # np.round's own rounding, without its wrapper
    return pts.astype(np.int32) if (np.abs(pts) < _FIXED_LIMIT).all() else None
