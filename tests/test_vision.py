"""The detector on rendered frames, degraded frames, and photo-like frames."""

import math

import cv2
import numpy as np
import pytest

from hgtool.guidance.vision import Detector
from hgtool.pinhole import Intrinsics
from hgtool.rig import PlaceCfg
from hgtool.sim.world import SimWorld

HEIGHT_ABOVE_OBJECT = 0.24  # camera 0.25 m above the table, object 1 cm thick


def truth(world: SimWorld) -> tuple[float, float]:
    offset = world.object_offset_px(world.camera_pose())
    assert offset is not None
    return offset


@pytest.mark.parametrize("place", range(5))
def test_finds_the_object_at_every_default_place(world, detector, rig, place):
    world.place_object(rig.trials.places[place])
    image = world.capture(0.0)
    t = detector.detect(image)
    du, dv = truth(world)
    assert t.detected and not t.clipped
    assert (t.offset_u, t.offset_v) == pytest.approx((du, dv), abs=0.5)
    # 25 × 30 mm at 0.24 m: √(f²·A)/Z ≈ 45 px a side; depth from size within 8%
    assert t.depth_m == pytest.approx(HEIGHT_ABOVE_OBJECT, rel=0.08)


def test_heavy_noise(world, detector, rng):
    image = world.capture(0.0).astype(np.int16)
    image += rng.normal(0, 25, image.shape).astype(np.int16)
    t = detector.detect(np.clip(image, 0, 255).astype(np.uint8))
    assert t.detected
    assert (t.offset_u, t.offset_v) == pytest.approx(truth(world), abs=1.5)


def test_blur(world, detector):
    image = cv2.GaussianBlur(world.capture(0.0), (0, 0), 2.5)
    t = detector.detect(image)
    assert t.detected
    assert (t.offset_u, t.offset_v) == pytest.approx(truth(world), abs=1.0)


def test_partly_out_of_view(world, detector, rig):
    # the object's centre 8 px inside the right edge: half of it is cut off
    p = world.camera_pose()
    from hgtool.pinhole import backproject_to_plane

    intr = world.intrinsics
    xyz = backproject_to_plane(intr.width - 8, intr.height / 2, intr, p,
                               rig.sim.table_z_m + 0.01)
    world.place_object(PlaceCfg(x_m=float(xyz[0]), y_m=float(xyz[1])))
    t = detector.detect(world.capture(0.0))
    assert t.detected and t.clipped
    assert math.isnan(t.depth_m)  # a cut object says nothing reliable about distance
    assert t.u > intr.width - 25
    assert t.size_px == max(t.width, t.height)


def test_not_found_on_an_empty_table(world, detector):
    world.place_object(PlaceCfg(x_m=2.0, y_m=2.0))
    assert not detector.detect(world.capture(0.0)).detected


def test_photo_like_frame_with_distractors():
    """A webcam-like frame: textured, unevenly lit background, a small red speck, a blue
    object, and the orange-red target, all blurred and noisy: the largest blob wins."""
    rng = np.random.default_rng(5)
    h, w = 240, 320
    yy, xx = np.mgrid[0:h, 0:w]
    light = 0.6 + 0.4 * (xx / w)  # light from the right
    wood = 120 + 25 * np.sin(xx / 7.0 + 3 * np.sin(yy / 23.0))
    image = np.stack([wood * 0.55, wood * 0.75, wood], axis=-1) * light[..., None]
    image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
    cv2.rectangle(image, (40, 40), (70, 75), (200, 60, 30), -1)  # blue object
    cv2.circle(image, (250, 200), 3, (30, 30, 220), -1)  # small red speck
    cv2.rectangle(image, (180, 90), (215, 130), (35, 80, 230), -1)  # the target
    image = cv2.GaussianBlur(image, (5, 5), 1.2)
    d = Detector(Intrinsics.from_fov(w, h, 54.0), (170, 120, 70), (12, 255, 255), (0.025, 0.03))
    t = d.detect(image)
    assert t.detected
    assert (t.u, t.v) == pytest.approx((198.0, 110.5), abs=1.0)
    # the 36 × 41 px rectangle, widened by the blur's ~2 px on each side
    assert 36 <= t.width <= 41 and 41 <= t.height <= 46


def test_hue_range_without_wraparound():
    image = np.full((240, 320, 3), 90, np.uint8)
    cv2.rectangle(image, (100, 100), (139, 139), (40, 200, 40), -1)  # green
    d = Detector(Intrinsics.from_fov(320, 240, 54.0), (45, 100, 60), (75, 255, 255), (0.025, 0.03))
    t = d.detect(image)
    assert t.detected and (t.u, t.v) == pytest.approx((120.0, 120.0))
    assert t.area == 40 * 40


def test_other_resolutions(rig):
    from hgtool.rig import CameraCfg

    big = rig.model_copy(update={"camera": CameraCfg(width=640, height=480)})
    world = SimWorld(big, seed=1, t0=0.0)
    image = world.capture(0.0)
    assert image.shape == (480, 640, 3)
    from hgtool.geometry import rig_intrinsics

    v = big.vision
    t = Detector(rig_intrinsics(big), tuple(v.hsv_low), tuple(v.hsv_high), (0.025, 0.03)).detect(image)
    assert (t.offset_u, t.offset_v) == pytest.approx(truth(world), abs=0.5)
    assert t.depth_m == pytest.approx(HEIGHT_ABOVE_OBJECT, rel=0.08)


def test_focal_length_of_the_papers_camera():
    assert Intrinsics.from_fov(320, 240, 54.0).f == pytest.approx(200 / math.tan(math.radians(27)))
