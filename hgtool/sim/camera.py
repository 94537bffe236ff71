"""The simulated eye-in-hand camera: renders what the camera sees from its pose.

A uniform table with mild vignetting and the brightly coloured object lying on it, drawn
with anti-aliased, sub-pixel edges through the same pinhole model the detector assumes,
plus Gaussian sensor noise. BGR, like a webcam through OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from hgtool.pinhole import Intrinsics, to_camera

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
        hx, hy = self.size[0] / 2, self.size[1] / 2
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        rot = np.array([[c, -s], [s, c]])
        xy = local @ rot.T + np.array([self.x, self.y])
        return np.column_stack([xy, np.full(4, self.z)])

    def center(self) -> np.ndarray:
        return np.array([[self.x, self.y, self.z]])


class Renderer:
    def __init__(self, intrinsics: Intrinsics, table_bgr: tuple[int, int, int],
                 object_bgr: tuple[int, int, int], noise_std: float, seed: int) -> None:
        self.intrinsics = intrinsics
        self.object_bgr = tuple(int(c) for c in object_bgr)
        w, h = intrinsics.width, intrinsics.height
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        shade = (1.0 - 0.15 * r2)[..., None]  # lens vignetting, 15% at the corners
        self.table = np.clip(np.array(table_bgr, np.float32) * shade, 0, 255).astype(np.uint8)
        rng = np.random.default_rng(seed)
        self.rng = rng
        noise = rng.normal(0.0, noise_std, size=(_NOISE_BANK, h, w, 3))
        # cv2.add/subtract saturate on uint8: keep the positive and negative parts apart
        self.noise_pos = np.clip(noise, 0, 255).astype(np.uint8)
        self.noise_neg = np.clip(-noise, 0, 255).astype(np.uint8)
        self.with_noise = noise_std > 0

    def object_pixels(self, obj: SceneObject, camera_pose: np.ndarray) -> np.ndarray | None:
        """The object's corners in pixels (4×2), or None when it is behind the camera."""
        cam = to_camera(obj.corners(), camera_pose)
        if np.any(cam[:, 2] <= 1e-3):
            return None
        return self.intrinsics.project(cam)

    def render(self, obj: SceneObject, camera_pose: np.ndarray) -> np.ndarray:
        image = self.table.copy()
        corners = self.object_pixels(obj, camera_pose)
        if corners is not None:
            # fillConvexPoly samples pixel centres at integer coordinates: shift by half a pixel
            pts = np.round((corners - 0.5) * (1 << _SHIFT)).astype(np.int32)
            if np.all(np.abs(pts) < (1 << 30) >> _SHIFT):
                cv2.fillConvexPoly(image, pts, self.object_bgr, cv2.LINE_AA, _SHIFT)
        if self.with_noise:
            k = int(self.rng.integers(_NOISE_BANK))
            cv2.add(image, self.noise_pos[k], dst=image)
            cv2.subtract(image, self.noise_neg[k], dst=image)
        return image
