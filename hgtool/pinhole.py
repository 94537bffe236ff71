"""The pinhole camera: intrinsics from the diagonal field of view, and projection.

Pixel coordinates are continuous with the origin at the top-left corner of the image
(pixel (i, j) covers [i, i+1) × [j, j+1)), so the image centre is (W/2, H/2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

Box = tuple[int, int, int, int]  # a region of an image: pixels x0 ≤ x < x1, y0 ≤ y < y1


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    f: float  # focal length, px

    @classmethod
    def from_fov(cls, width: int, height: int, fov_diag_deg: float) -> Intrinsics:
        """f = (diagonal / 2) / tan(fov / 2): 392 px for 320×240 at 54°."""
        half_diag = math.hypot(width, height) / 2
        return cls(width, height, half_diag / math.tan(math.radians(fov_diag_deg) / 2))

    @property
    def center(self) -> tuple[float, float]:
        return (self.width / 2, self.height / 2)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N×2) of camera-frame points (N×3, z > 0)."""
        z = points_cam[:, 2:3]
        return points_cam[:, :2] * (self.f / z) + self._center_px

    @cached_property
    def _center_px(self) -> np.ndarray:
        center = np.array(self.center)
        center.flags.writeable = False
        return center


def to_camera(points_base: np.ndarray, camera_pose: np.ndarray) -> np.ndarray:
    """Base-frame points (N×3) in the camera frame of ``camera_pose`` (4×4)."""
    r, t = camera_pose[:3, :3], camera_pose[:3, 3]
    return (points_base - t) @ r


def offset_in_view(point_base: np.ndarray, intrinsics: Intrinsics,
                   camera_pose: np.ndarray) -> tuple[float, float] | None:
    """Where a point (base frame, shape (1, 3)) appears, in px from the image centre
    (u right, v down); None when it is behind the camera or outside the image."""
    cam = to_camera(point_base, camera_pose)
    if cam[0, 2] <= 1e-3:
        return None
    u, v = intrinsics.project(cam)[0]
    if not (0 <= u < intrinsics.width and 0 <= v < intrinsics.height):
        return None
    cx, cy = intrinsics.center
    return (float(u - cx), float(v - cy))


def offsets_in_view(point_base: np.ndarray, intrinsics: Intrinsics,
                    camera_poses: np.ndarray) -> np.ndarray:
    """:func:`offset_in_view` from many camera poses (T×4×4) at once, with the same
    arithmetic: (T, 2) px, a row of NaN where the point is behind the camera or outside.
    ``point_base``: one point (1×3) for all the poses, or one for each (T×3)."""
    cam = ((point_base - camera_poses[:, :3, 3])[:, None, :] @ camera_poses[:, :3, :3])[:, 0]
    return view_offsets(cam, intrinsics)


def view_offsets(cam: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Points each in its own camera's frame (T×3) as :func:`offsets_in_view` sees them:
    (T, 2) px from the image centre, a row of NaN where one is behind or outside."""
    ahead = cam[:, 2] > 1e-3
    z = np.where(ahead, cam[:, 2], 1.0)[:, None]
    cx, cy = intrinsics.center
    px = cam[:, :2] * (intrinsics.f / z) + np.array([cx, cy])
    u, v = px[:, 0], px[:, 1]
    inside = ahead & (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    return np.where(inside[:, None], px - np.array([cx, cy]), np.nan)


def backproject_to_plane(u: float, v: float, intrinsics: Intrinsics, camera_pose: np.ndarray,
                         z: float) -> np.ndarray | None:
    """The base-frame point (x, y, z) on the horizontal plane at ``z`` seen at pixel (u, v)."""
    cx, cy = intrinsics.center
    ray = camera_pose[:3, :3] @ np.array([(u - cx) / intrinsics.f, (v - cy) / intrinsics.f, 1.0])
    origin = camera_pose[:3, 3]
    if abs(ray[2]) < 1e-9:
        return None
    s = (z - origin[2]) / ray[2]
    return origin + s * ray if s > 0 else None


def side_px(width: float, height: float, area: float, clipped: bool) -> float:
    """A seen object's side in pixels: √area when whole, its longest visible extent when
    cut by the image's border (its bounding box, px, and its area)."""
    return max(width, height) if clipped else math.sqrt(area)
