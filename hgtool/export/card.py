"""The dataset card (``README.md``) of an exported LeRobotDataset: what the Hugging Face
Hub shows for a dataset, and where its provenance goes.

LeRobot's ``info.json`` has a fixed set of fields, and LeRobot warns of any other when it
opens a dataset ("Unknown fields in DatasetInfo"); so which hgtool wrote the dataset, its
name and the recordings it came from are said here, in the layout of LeRobot's own card
(YAML front matter with the ``LeRobot`` tag and the parquet files as the default
configuration, then text).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def dataset_card(repo_id: str, version: str, fps: int, frames: int,
                 tasks: Sequence[str], episodes: Sequence[tuple[str, str]],
                 features: Mapping[str, Mapping[str, Any]]) -> str:
    """The card's text. ``episodes``: each episode's recording (a path) and task, in order;
    ``features``: info.json's, whose shapes and names are listed."""
    by_task = Counter(task for _, task in episodes)
    by_source = Counter(source for source, _ in episodes)
    # each recording by its file's name, unless two of them share one
    names = {source: Path(source).name for source in by_source}
    if len(set(names.values())) < len(names):
        names = {source: source for source in by_source}
    lines = [
        "---",
        "task_categories:", "- robotics",
        "tags:", "- LeRobot", "- hgtool",
        "configs:", "- config_name: default", "  data_files: data/*/*.parquet",
        "---", "",
        f"# {repo_id}", "",
        f"Demonstrations recorded with hgtool {version} "
        "(haptically guided teleoperation of an arm with an eye-in-hand camera) and "
        "exported as a LeRobotDataset v3.0 by `hgtool export lerobot`: "
        f"{_episodes(len(episodes))}, {frames} frames at {fps} fps.", "",
        "## Tasks", "",
        *(f"- {task} ({_episodes(by_task[task])})" for task in tasks), "",
        "## Features", "",
        *(f"- `{key}`: {f['dtype']} {f['shape']}" + (f", {', '.join(map(str, f['names']))}"
                                                   if f.get("names") and f["dtype"] != "video"
                                                   else "")
          for key, f in features.items()), "",
        "## Recordings", "",
        "Each episode's recording and trial are in the episodes table's `source` column.", "",
        *(f"- `{names[source]}`: {_episodes(n)}" for source, n in by_source.items()), "",
    ]
    return "\n".join(lines)


def _episodes(n: int) -> str:
    return f"{n} episode" + ("" if n == 1 else "s")
