"""The colour mask computed where the sampled grid says it can be set is the whole frame's
mask, to the bit."""

import cv2
import numpy as np
import pytest
from conftest import view_from_above

from hgtool.guidance.colour_mask import ColourMask
from hgtool.pinhole import Intrinsics
from hgtool.sim.camera import Renderer, Scene, SceneObject

RED = ((170, 120, 70), (12, 255, 255))  # the shipped rigs' range, which wraps
GREEN = ((45, 100, 60), (75, 255, 255))


def views(scene: Scene, n: int, seed: int) -> list[np.ndarray]:
    """Rendered views from random poses over the object: far, near, cut by the border, with
    fingers in front of the lens, and none at all."""
    intr = Intrinsics.from_fov(320, 240, 54.0)
    renderer = Renderer(intr, (150, 158, 166), (40, 70, 225), 3.0, seed=seed, scene=scene)
    red = SceneObject(0.30, 0.02, 0.4, (0.025, 0.03), 0.01)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pose, fingers = view_from_above(rng, spread_m=0.05, heights_m=(0.04, 0.5),
                                        fingers=0.3)
        out.append(renderer.render(red, pose, float(rng.uniform(0, 60)), fingers))
    return out


HARD = Scene(distractors=((SceneObject(0.33, -0.03, 1.1, (0.05, 0.02), 0.01), (30, 40, 200)),
                          (SceneObject(0.26, 0.07, 0.3, (0.03, 0.03), 0.01), (200, 60, 20))),
             texture=10.0, light_drift=0.15, white_balance_drift=0.05, shadow=0.4)


@pytest.mark.parametrize("scene", [Scene(), HARD], ids=["plain", "hard"])
def test_the_sparse_mask_of_rendered_views_is_the_full_frames(scene):
    mask = ColourMask(*RED, kernel_px=3)
    frames = views(scene, 150, seed=5)
    seen = cut = 0
    for image in frames:
        full = mask.full(image)
        assert np.array_equal(mask(image), full)
        part, (x0, y0, x1, y1) = mask.part(image)  # the box holds every pixel set
        assert np.array_equal(part, full[y0:y1, x0:x1])
        assert np.count_nonzero(part) == np.count_nonzero(full)
        seen += int(np.count_nonzero(full) > 20)
        cut += bool(full[0].any() or full[-1].any() or full[:, 0].any() or full[:, -1].any())
    assert seen > 60 and cut > 10, (seen, cut)


@pytest.mark.parametrize("k", [2, 3, 4, 5])
@pytest.mark.parametrize("colours", [RED, GREEN], ids=["red", "green"])
def test_the_sparse_mask_of_blobs_specks_and_borders_is_the_full_frames(k, colours):
    """Boxes of every size, many touching or hanging over the border (which the opening
    counts as set), on frames of odd sizes, some with specks everywhere."""
    mask = ColourMask(*colours, kernel_px=k)
    hue = 0 if colours is RED else 60
    bgr = cv2.cvtColor(np.array([[[hue, 220, 200]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]
    rng = np.random.default_rng(k)
    sparse = 0
    for _ in range(400):
        w, h = (int(n) for n in rng.integers(4 * k, 90, 2))
        image = np.full((h, w, 3), 150, np.uint8)
        for _ in range(int(rng.integers(0, 5))):
            x, y = (int(n) for n in rng.integers(-3, (w, h)))
            bw, bh = (int(n) for n in rng.integers(1, 2 * k + 3, 2))
            image[max(y, 0) : y + bh, max(x, 0) : x + bw] = bgr
        if rng.random() < 0.2:
            image[rng.random((h, w)) < 0.15] = bgr
        full = mask.full(image)
        assert np.array_equal(mask(image), full)
        sparse += bool(full.any())
    assert sparse > 100


def test_without_an_opening_every_pixel_is_looked_at():
    mask = ColourMask(*RED, kernel_px=1)
    image = np.full((60, 80, 3), 150, np.uint8)
    image[31, 41] = (40, 70, 225)  # one pixel: no grid would find it
    assert np.count_nonzero(mask(image)) == 1


def test_the_detector_finds_the_same_in_the_box_as_in_the_whole_frame(monkeypatch):
    """The contours sought only in the box the mask can be set in, and one blob's moments
    read off the mask without its outline drawn: the same targets as the whole frame's,
    among distractors of a similar hue and on a textured table."""
    from hgtool.guidance.vision import Detector

    frames = views(HARD, 150, seed=9)
    boxed = Detector(Intrinsics.from_fov(320, 240, 54.0), *RED, (0.025, 0.03))
    whole = Detector(Intrinsics.from_fov(320, 240, 54.0), *RED, (0.025, 0.03))
    monkeypatch.setattr(whole.mask, "part",
                        lambda image: (whole.mask.full(image), (0, 0, 320, 240)))
    seen = mixed = 0
    for image in frames:
        a, b = boxed.detect(image), whole.detect(image)
        assert repr(a) == repr(b)  # NaN fields alike
        seen += a.detected
        mixed += a.detected and a.confidence < 1.0
    assert seen > 60 and mixed > 10, (seen, mixed)


EVERY_COLOUR = np.arange(1 << 24, dtype=np.uint32)


@pytest.mark.parametrize("low, high", [
    RED, GREEN, ((100, 50, 50), (130, 255, 255)),  # the shipped red, a green, a blue
    ((0, 1, 0), (29, 255, 255)), ((151, 255, 0), (29, 255, 255)),  # R's sector, its edges
    ((31, 30, 0), (89, 255, 255)), ((91, 200, 250), (149, 255, 255)),  # G's and B's whole
])
def test_the_grids_sieve_passes_every_colour_the_threshold_does(low, high):
    """All 2²⁴ colours: none that the threshold passes is left out by the sieve (so the box
    it gives holds the mask), and it leaves out most others."""
    from hgtool.guidance.colour_mask import sieve, threshold

    image = np.stack([EVERY_COLOUR >> 16, EVERY_COLOUR >> 8, EVERY_COLOUR], -1).astype(np.uint8)
    image = image.reshape(4096, 4096, 3)
    passes = threshold(image, low, high) > 0
    sieved = cv2.transform(image, sieve(low, high)) > 0
    assert not (passes & ~sieved).any()
    assert sieved.sum() < 0.6 * passes.size


def test_no_sieve_for_a_hue_range_across_two_sectors():
    from hgtool.guidance.colour_mask import sieve

    assert sieve((20, 100, 50), (40, 255, 255)) is None  # orange to yellow: R's and G's
    assert sieve((0, 100, 50), (179, 255, 255)) is None  # every hue
    assert sieve((80, 100, 50), (100, 255, 255)) is None


def test_a_scene_the_sieve_lets_through_is_bounded_by_the_exact_grid():
    """A wood-coloured table (hue 17: near red's range, not in it) passes the red sieve
    everywhere; the box is then the one the colour itself spans on the grid, not the frame."""
    mask = ColourMask(*RED, kernel_px=3)
    image = np.full((240, 320, 3), (30, 110, 170), np.uint8)
    image[100:130, 200:240] = (40, 40, 220)
    assert mask.full(image[:1, :1]).max() == 0  # the table is not red
    assert mask.part(image)[1] == (198, 99, 241, 133)
    assert np.array_equal(mask(image), mask.full(image))
