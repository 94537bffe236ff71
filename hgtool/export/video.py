"""The frames of an export as LeRobot's video: AV1 through PyAV's SVT-AV1, with LeRobot's
own encoder settings, one file for every episode."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

GOP, CRF, PRESET = 2, 30, 12  # the video's encoding: LeRobot's defaults for SVT-AV1


@contextlib.contextmanager
def _scheduling_kept() -> Iterator[None]:
    """The calling thread's scheduling policy as it was, whatever the block does to it.
    SVT-AV1, run as root, leaves the thread that opened it SCHED_FIFO at priority 99, and
    every thread and process started from it after inherits that: a busy child (a browser,
    a recording) would then take both cores from everything else."""
    if not hasattr(os, "sched_getscheduler"):  # not Linux
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
            os.sched_setscheduler(0, policy, param)


def write_video(path: Path, frames: Iterable[np.ndarray], size: tuple[int, int],
                 fps: int) -> dict[str, Any]:
    """The frames (BGR, ``size`` = (w, h)) as LeRobot's AV1 video; its ``info``."""
    os.environ.setdefault("SVT_LOG", "1")  # the encoder's banner is not for the operator
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = size
    with _scheduling_kept(), av.open(str(path), "w") as container:
        stream = container.add_stream("libsvtav1", rate=fps)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        # LeRobot's own defaults (its VideoEncoderConfig): the fastest preset (PyAV's
        # default, 8, made an export of 100 trials 1.6× as long for a 2.6 % smaller video),
        # and a key frame every 2 frames, so that a seek lands near any frame
        stream.options = {"crf": str(CRF), "preset": str(PRESET)}
        stream.codec_context.gop_size = GOP
        try:
            for image in frames:
                # cvtColor: a 40th of the time of numpy's copy of the reversed channels
                rgb = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), dtype=np.uint8)
                frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
        except BaseException:  # told the end, SVT-AV1 closes without an error of its own
            with contextlib.suppress(Exception):
                stream.encode()
            raise
        for packet in stream.encode():
            container.mux(packet)
    return {"video.height": h, "video.width": w, "video.codec": "av1",
            "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
            "video.channels": 3, "has_audio": False,
            "video.g": GOP, "video.crf": CRF, "video.preset": PRESET, "video.fast_decode": 0}
