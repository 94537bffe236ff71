"""Per-channel statistics of a dataset's frames, as LeRobot's ``stats.json`` keeps them."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np


class ChannelHistogram:
    """Per-channel statistics of frames, from how often each of the 256 levels occurs in
    each channel: exact over every frame, at under 0.2 ms a 320×240 frame (a sample of the
    frames stacked as floats took 2 GB for 100 trials)."""

    def __init__(self) -> None:
        self.counts = np.zeros((3, 256), np.int64)  # R, G, B
        self.frames = 0

    def add(self, bgr: np.ndarray) -> None:
        for c in range(3):
            hist = cv2.calcHist([bgr], [2 - c], None, [256], [0, 256])  # exact below 2²⁴ px
            self.counts[c] += hist.ravel().astype(np.int64)
        self.frames += 1

    def stats(self) -> dict[str, Any]:
        """min, max, mean and std (over every pixel, the levels scaled to 0..1) per RGB
        channel, shaped (3, 1, 1) as LeRobot's, and the frames' count."""
        levels = np.arange(256) / 255.0
        n = self.counts.sum(axis=1)
        mean = self.counts @ levels / n
        var = (self.counts * (levels[None, :] - mean[:, None]) ** 2).sum(axis=1) / n
        present = [np.flatnonzero(row) for row in self.counts]
        per_channel = {"min": [levels[p[0]] for p in present],
                       "max": [levels[p[-1]] for p in present],
                       "mean": mean.tolist(), "std": np.sqrt(var).tolist()}
        return {**{k: [[[float(x)]] for x in v] for k, v in per_channel.items()},
                "count": [self.frames]}
