"""The recorded frames' JPEG: a frame drawn over a bank's frame, spliced from the bank's
rows and a band of the rows drawn, is the whole frame's JPEG to the byte."""

import cv2
import numpy as np
import pytest
from conftest import view_from_above

from hgtool.log import jpeg
from hgtool.log.jpeg import JpegEncoder


def whole(frame: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", frame, jpeg.params(frame.shape[1]))
    assert ok
    return data.tobytes()


def test_rendered_views_spliced_are_the_whole_frames_jpeg():
    """300 views of the default kind of scene (far, near, cut by the border, with fingers,
    and none): the encoder's JPEG from the view's basis is cv2's of the whole view."""
    from hgtool.pinhole import Intrinsics
    from hgtool.sim.camera import Renderer, Scene, SceneObject

    intr = Intrinsics.from_fov(320, 240, 54.0)
    red = SceneObject(0.30, 0.02, 0.4, (0.04, 0.04), 0.01)
    scene = Scene(distractors=((SceneObject(0.33, -0.03, 1.1, (0.05, 0.02), 0.01),
                                (200, 60, 20)),))
    renderer = Renderer(intr, (120, 120, 120), (30, 30, 220), 3.0, seed=4, scene=scene)
    encoder = JpegEncoder()
    rng = np.random.default_rng(0)
    rows_drawn = []
    for _ in range(300):
        pose, fingers = view_from_above(rng)
        view = renderer.render(red, pose, 0.0, fingers)
        basis = renderer.basis(view)
        assert basis is not None
        assert encoder.encode(view, basis) == whole(view) == encoder.encode(view)
        x0, y0, x1, y1 = basis.box
        rows_drawn.append(0 if x1 <= x0 else -(-y1 // 16) - y0 // 16)
    # the splice did its work: views with nothing drawn, a few rows, and most of them
    assert min(rows_drawn) == 0 and max(rows_drawn) >= 10 and np.median(rows_drawn) <= 8


@pytest.mark.parametrize("size", [(240, 320), (243, 317), (16, 40), (30, 8), (8, 30)])
def test_boxes_anywhere_on_frames_of_any_size(size):
    """Boxes inside, at each border, empty, one row, the whole frame, on frames whose sides
    are not whole MCUs (the last row and column partly padding) and on one MCU row."""
    rng = np.random.default_rng(sum(size))
    h, w = size
    bank = rng.integers(0, 256, (3, h, w, 3), dtype=np.uint8)
    encoder = JpegEncoder()
    for i in range(60):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        box = [(x0, y0, int(rng.integers(x0, w + 1)), int(rng.integers(y0, h + 1))),
               (0, 0, 0, 0), (0, 0, w, h), (0, y0, w, h), (x0, 0, w, 1), (0, h - 1, 1, h)][i % 6]
        k = i % len(bank)
        frame = bank[k].copy()
        frame[box[1]:box[3], box[0]:box[2]] = rng.integers(0, 256, (box[3] - box[1],
                                                                    box[2] - box[0], 3))
        assert encoder.encode(frame, (bank, k, box)) == whole(frame), (size, box)


def test_restart_markers_do_not_change_the_pixels():
    """A recording's frames decode as they did before the markers (the same coefficients)."""
    frame = np.random.default_rng(1).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    _, plain = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, jpeg.QUALITY])
    marked = JpegEncoder().encode(frame)
    assert marked.count(b"\xff\xd0") == 2 and len(marked) > len(plain)  # rows 0 and 8
    assert np.array_equal(cv2.imdecode(plain, cv2.IMREAD_COLOR),
                          cv2.imdecode(np.frombuffer(marked, np.uint8), cv2.IMREAD_COLOR))


def test_an_encoder_that_does_not_cut_rows_so_gets_whole_frames(monkeypatch):
    """Where a frame's JPEG does not have a segment per MCU row (here: no restart markers),
    the check refuses the bank's frames and every frame is encoded whole."""
    monkeypatch.setattr(jpeg, "params", lambda width, quality=85: [cv2.IMWRITE_JPEG_QUALITY,
                                                                   quality])
    rng = np.random.default_rng(2)
    bank = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    frame = bank[1].copy()
    frame[10:30, 5:20] = 0
    encoder = JpegEncoder()
    assert encoder.encode(frame, (bank, 1, (5, 10, 20, 30))) == \
        cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
    assert encoder._banks[id(bank)][1] == {1: None}


def test_banks_are_held_while_kept_and_let_go_after():
    """The encoder keeps the rows of a few banks (each held, so its id is its own)."""
    encoder = JpegEncoder()
    rng = np.random.default_rng(3)
    banks = [rng.integers(0, 256, (1, 32, 32, 3), dtype=np.uint8) for _ in range(6)]
    for bank in banks:
        assert encoder.encode(bank[0], (bank, 0, (0, 0, 0, 0))) == whole(bank[0])
    assert [entry[0] for entry in encoder._banks.values()] == banks[-jpeg._BANKS_KEPT:]
