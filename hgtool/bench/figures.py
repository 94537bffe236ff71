"""The paper's figures from recordings, with matplotlib (no display needed).

Figure 7: distance of the object from the image centre against time, guided vs not.
Figure 8: the end-effector's path toward the object (top view), guided vs not.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no window, no display

import matplotlib.pyplot as plt

from hgtool.log import files
from hgtool.log.series import TrialSeries


def _panels(groups: Sequence[tuple[str, Sequence[TrialSeries]]], title: str):
    fig, axes = plt.subplots(len(groups), 1, figsize=(7, 3.2 * len(groups)), squeeze=False,
                             sharex=True)
    fig.suptitle(title)
    return fig, [a[0] for a in axes]


def _top_view(ax, label: str) -> None:
    """An axis for end-effector paths seen from above, the robot's left on the left."""
    ax.set_title(label)
    ax.set_xlabel("y (mm, left +)")
    ax.invert_xaxis()
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def figure7(groups: Sequence[tuple[str, Sequence[TrialSeries]]], path: Path) -> None:
    fig, axes = _panels(groups, "Distance from the image centre (Figure 7)")
    cmap = plt.get_cmap("tab10")
    for ax, (label, series) in zip(axes, groups, strict=True):
        for s in series:
            ax.plot(s.t_s, s.distance_px, color=cmap(s.place % 10), lw=1, alpha=0.8)
        ax.set_title(label)
        ax.set_ylabel("distance (px)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time since the trial's start (s)")
    _save(fig, path)


def figure8(groups: Sequence[tuple[str, Sequence[TrialSeries]]], path: Path) -> None:
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 4.6), squeeze=False,
                             sharex=True, sharey=True)
    fig.suptitle("End-effector paths toward the object, top view (Figure 8)")
    cmap = plt.get_cmap("tab10")
    for ax, (label, series) in zip(axes[0], groups, strict=True):
        for s in series:
            if len(s.ee_xy) == 0:
                continue
            ax.plot(s.ee_xy[:, 1] * 1000, s.ee_xy[:, 0] * 1000, color=cmap(s.place % 10), lw=1)
            ax.plot(s.ee_xy[-1, 1] * 1000, s.ee_xy[-1, 0] * 1000, "o", color=cmap(s.place % 10),
                    ms=3)
        _top_view(ax, label)
    axes[0][0].set_ylabel("x (mm, forward)")
    _save(fig, path)


def figure_replay(trials, path: Path, force: bool = False) -> None:
    """Figures 9 and 10 side by side: the end-effector's path as teleoperated and as the
    model replays it (top view); without teleoperated trials, the replayed paths alone."""
    pairs = [t for t in trials if t.taught_xy is not None]
    panels = [("teleoperated (Figure 9)", [t.taught_xy for t in pairs]),
              ("learned, replayed (Figure 10)", [t.learned_xy for t in pairs])] if pairs else \
        [("replayed", [t.learned_xy for t in trials if t.learned_xy is not None])]
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4.6), squeeze=False,
                             sharex=True, sharey=True)
    fig.suptitle("End-effector path, top view")
    cmap = plt.get_cmap("tab10")
    for ax, (label, paths) in zip(axes[0], panels, strict=True):
        for i, xy in enumerate(paths):
            ax.plot(xy[:, 1] * 1000, xy[:, 0] * 1000, color=cmap(i % 10), lw=1.2)
            ax.plot(xy[-1, 1] * 1000, xy[-1, 0] * 1000, "o", color=cmap(i % 10), ms=4)
            ax.plot(xy[0, 1] * 1000, xy[0, 0] * 1000, "s", color="k", ms=3)
        _top_view(ax, label)
    axes[0][0].set_ylabel("x (mm, forward)")
    _save(fig, path, force)


def plot_recording(series: Sequence[TrialSeries], path: Path, title: str,
                   force: bool = False) -> None:
    """One recording's trials: distance from the centre against time, and the
    end-effector's path from above (Figures 7 and 8 for a single recording)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.4))
    fig.suptitle(title)
    cmap = plt.get_cmap("tab10")
    for s in series:
        label = f"trial {s.trial + 1} ({'guided' if s.guided else 'unguided'}, {s.outcome})"
        left.plot(s.t_s, s.distance_px, color=cmap(s.trial % 10), lw=1, label=label)
        if len(s.ee_xy):
            right.plot(s.ee_xy[:, 1] * 1000, s.ee_xy[:, 0] * 1000, color=cmap(s.trial % 10), lw=1)
            right.plot(s.ee_xy[-1, 1] * 1000, s.ee_xy[-1, 0] * 1000, "o",
                       color=cmap(s.trial % 10), ms=3)
    left.set_xlabel("time since the trial's start (s)")
    left.set_ylabel("distance from the image centre (px)")
    left.grid(alpha=0.3)
    if len(series) <= 10:
        left.legend(fontsize=7)
    _top_view(right, "end-effector path")
    right.set_ylabel("x (mm, forward)")
    _save(fig, path, force)


def _save(fig, path: Path, force: bool = False) -> None:
    """Write a figure as PNG; the bounding box takes in every label (tight_layout alone
    left the lowest axis label of the side-by-side panels cut off)."""
    fig.tight_layout()
    try:
        with files.replacing(path, force) as f:  # never through a link, over a file only if forced
            fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
