"""Recordings → a LeRobotDataset v3.0 directory, so LeRobot's policies (ACT, Diffusion,
VLAs) can train on hgtool's guided demonstrations.

One episode per trial (the centred ones unless asked), at the camera's frame rate:

- ``observation.images.wrist``: the eye-in-hand camera, as AV1 video (LeRobot's default
  codec, through PyAV's SVT-AV1), every episode in one file;
- ``observation.state``: the arm's reported joints and gripper (rad);
- ``action``: the commanded ones (rad);
- ``observation.guidance_force``: the force the stick was given (fx, fy, −1..1);
- ``observation.target``: the detector's offset of the object from the image centre and
  its size (px: u, v, width, height; zeros when it was not seen), with
  ``observation.target_seen`` (1.0 or 0.0).

LeRobot takes ``timestamp = frame_index / fps``; a frame the camera dropped (a gap in the
loop's ``frame_seq``) is filled with the previous frame and its values, so that each
row's timestamp is still its capture time. The layout, file names and tables follow
LeRobot's own writer (``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``,
``meta/episodes/chunk-000/file-000.parquet``, ``data/chunk-000/file-000.parquet``,
``videos/<key>/chunk-000/file-000.mp4``), with a dataset card (``README.md``,
:mod:`hgtool.export.card`). Needs ``pip install 'hgtool[lerobot]'``.
"""

from __future__ import annotations

import base64
import bisect
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hgtool import __version__
from hgtool.errors import BadInput
from hgtool.export.card import dataset_card
from hgtool.export.image_stats import ChannelHistogram
from hgtool.export.video import write_video
from hgtool.learn.dataset import SUCCESS
from hgtool.log.reader import Message, Recording, find_recordings, read_recording
from hgtool.rig import Rig
from hgtool.rig_arm import KinematicsCfg
from hgtool.rig_file import rig_in_metadata

CODEBASE_VERSION = "v3.0"
REPO_ID = re.compile(r"(\b[\w.-]+\b/)?\b[\w.-]{1,96}\b")  # huggingface_hub's validate_repo_id
VIDEO_KEY = "observation.images.wrist"
JOINTS = ("j1", "j2", "j3", "j4", "j5", "gripper")
DEFAULT_TASK = "Centre the coloured object in the wrist camera's view."
PICK_TASK = ("Pick up the coloured object: centre it in the wrist camera's view, lower the "
             "open jaws around it, close them and lift it.")
TASKS = {"center": DEFAULT_TASK, "grasp": PICK_TASK}  # a trial's task, as its start says
SIGNALS = ("/arm/state", "/arm/command", "/guidance/force", "/vision/target")  # a frame's row
TOPICS = ("/trial", "/camera/image", *SIGNALS, "/loop/timing")
VECTORS = {  # feature → names of its values
    "observation.state": list(JOINTS),
    "action": list(JOINTS),
    "observation.guidance_force": ["fx", "fy"],
    "observation.target": ["offset_u", "offset_v", "width", "height"],
    "observation.target_seen": ["seen"],
}


@dataclass
class Episode:
    source: str
    trial: int
    # the frames as recorded (JPEG): decoded one at a time as the video is written, so that
    # an export holds a fortieth of the decoded frames' memory (2.5 GB for 100 trials)
    jpegs: list[bytes] = field(default_factory=list)
    values: dict[str, list[list[float]]] = field(default_factory=dict)
    filled: int = 0  # dropped frames filled with the previous one
    task: str = DEFAULT_TASK  # what the episode does, in words (LeRobot's task)

    def where(self) -> str:
        return f"{self.source}: trial {self.trial + 1}"


def _jpeg(m: Message, where: str) -> bytes:
    """The JPEG a /camera/image message holds."""
    try:
        return base64.b64decode(m.data["data"], validate=True)
    except (KeyError, TypeError, ValueError):  # binascii.Error is a ValueError
        raise BadInput(f"{where}: a /camera/image message holds no base64 'data'") from None


def _row(at: int, by_time: dict[str, dict[int, Message]]) -> dict[str, list[float]] | None:
    """The feature values logged with the frame at log time ``at`` (None if incomplete)."""
    try:
        state, command, force, target = (by_time[t][at].data for t in SIGNALS)
        state, command = state["joints"], command["joints"]
    except KeyError:
        return None
    seen = target.get("offset_u") is not None
    return {
        "observation.state": [float(j["position"]) for j in state[:6]],
        "action": [float(j["position"]) for j in command[:6]],
        "observation.guidance_force": [float(force.get("fx") or 0.0), float(force.get("fy") or 0.0)],
        "observation.target": [float(target["offset_u"]), float(target["offset_v"]),
                               float(target.get("width") or 0.0), float(target.get("height") or 0.0)]
        if seen else [0.0, 0.0, 0.0, 0.0],
        "observation.target_seen": [1.0 if seen else 0.0],
    }


def episodes_of(rec: Recording, include_failed: bool) -> list[Episode]:
    """The trials of one recording as episodes (frames from the trial's start to its end):
    those that succeeded (centred; a pick: lifted), or all of them."""
    by_time = {t: {m.log_time: m for m in rec.topic(t)} for t in SIGNALS}
    seq = {m.log_time: int(m.data["frame_seq"]) for m in rec.topic("/loop/timing")}
    images = rec.topic("/camera/image")  # in log-time order, as the reader returns them
    times = [m.log_time for m in images]
    out = []
    for start, end in rec.trial_spans():
        # a success as training counts it: a centring trial ends centred, a pick lifted
        if end is None or (end.data["event"] not in SUCCESS and not include_failed):
            continue
        ep = Episode(str(rec.path), int(start.data["trial"]),
                     task=TASKS.get(start.data.get("task", "center"), DEFAULT_TASK))
        last_seq: int | None = None
        first = bisect.bisect_left(times, start.log_time)
        for m in images[first:bisect.bisect_right(times, end.log_time)]:  # this trial's frames
            row = _row(m.log_time, by_time)
            if row is None:
                continue
            s = seq.get(m.log_time)
            if last_seq is not None and s is not None and s > last_seq + 1 and ep.jpegs:
                for _ in range(s - last_seq - 1):  # dropped: hold the previous frame
                    ep.jpegs.append(ep.jpegs[-1])
                    for series in ep.values.values():
                        series.append(series[-1])
                    ep.filled += 1
            ep.jpegs.append(_jpeg(m, ep.where()))
            for key, value in row.items():
                ep.values.setdefault(key, []).append(value)
            last_seq = s if s is not None else last_seq
        if ep.jpegs:
            out.append(ep)
    return out


def _stats(values: np.ndarray) -> dict[str, list[float]]:
    return {"min": values.min(0).tolist(), "max": values.max(0).tolist(),
            "mean": values.mean(0).tolist(), "std": values.std(0).tolist(),
            "count": [len(values)]}


def _decoded(jpeg: bytes, where: str) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise BadInput(f"{where}: a /camera/image message is not a JPEG")
    return image


def _frames(episodes: Sequence[Episode], first: np.ndarray, stats: ChannelHistogram,
            progress: Callable[[str], None] | None = None) -> Iterator[np.ndarray]:
    """Every episode's frames in order, decoded (BGR), each counted into ``stats``; the
    first is ``first``, decoded already, whose size every frame must have."""
    shape, last = first.shape, (episodes[0].jpegs[0], first)
    total, done = sum(len(ep.jpegs) for ep in episodes), 0
    for ep in episodes:
        if progress is not None:
            progress(f"encoding the video: frame {done:,} of {total:,}")
        done += len(ep.jpegs)
        for jpeg in ep.jpegs:
            if last[0] is jpeg:  # the first, or a dropped frame filled: the same one
                image = last[1]
            else:
                image = _decoded(jpeg, ep.where())
                if image.shape != shape:
                    raise BadInput(f"{ep.where()}: a frame of {image.shape[1]}×"
                                   f"{image.shape[0]} px, the first of {shape[1]}×{shape[0]}: "
                                   "one dataset has one frame size")
                last = (jpeg, image)
            stats.add(image)
            yield image


def _parquet(path: Path, columns: dict[str, Any], schema_metadata: dict[str, str] | None = None) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table(columns)
    if schema_metadata:
        table = table.replace_schema_metadata(schema_metadata)
    pq.write_table(table, path)


def _tasks_table(root: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet as pandas writes a DataFrame indexed by ``task`` (LeRobot reads it
    with pandas and takes that index)."""
    import pyarrow as pa

    pandas_meta = {
        "index_columns": ["task"], "column_indexes": [], "creator": {"library": "pyarrow"},
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode",
                     "numpy_type": "object", "metadata": None}],
        "pandas_version": "2.2.0"}
    _parquet(root / "meta" / "tasks.parquet",
             {"task_index": pa.array(range(len(tasks)), pa.int64()), "task": tasks},
             {"pandas": json.dumps(pandas_meta)})


def export(paths: Sequence[Path | str], root: Path, *, repo_id: str = "hgtool/demonstrations",
           task: str | None = None, include_failed: bool = False,
           progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Write the recordings' trials as a LeRobotDataset v3.0 at ``root`` (which must not
    exist); returns what was written (episodes, frames, filled frames, the folder).
    ``task``: every episode's task text (default: each trial's own, :data:`TASKS`);
    ``progress`` is told what is being done (a line of text) as it goes.

    Raises:
        BadInput: ``root`` exists, a recording is unreadable, or no trial qualifies.
    """
    try:
        import av  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        raise BadInput("export lerobot needs pip install 'hgtool[lerobot]' (pyarrow, av)") from None
    if not REPO_ID.fullmatch(repo_id) or "--" in repo_id or ".." in repo_id:
        raise BadInput(f"--repo-id: expected [NAMESPACE/]NAME (letters, digits, - _ .; as the "
                       f"Hugging Face Hub takes it), got {repo_id!r}")
    if root.exists() or root.is_symlink():
        raise BadInput(f"{root}: already exists; choose another --root (nothing was overwritten)")
    if not root.parent.is_dir():
        raise BadInput(f"{root}: folder {root.parent} does not exist")
    episodes: list[Episode] = []
    fps: int | None = None
    size: tuple[int, int] | None = None
    arm: KinematicsCfg | None = None
    for path in find_recordings(paths):
        if progress is not None:
            progress(f"reading {path}")
        rec = read_recording(path, topics=TOPICS)
        rate, frame, its_arm = _made_on(rec)
        if fps is not None and rate != fps:
            raise BadInput(f"{path}: recorded at {rate} fps, the others at {fps}: one dataset "
                           "has one frame rate")
        if size is not None and frame != size:
            raise BadInput(f"{path}: frames of {frame[0]}×{frame[1]} px, the others' of "
                           f"{size[0]}×{size[1]}: one dataset has one frame size")
        if arm is not None and its_arm != arm:  # the same joint names, other joints
            raise BadInput(f"{path}: recorded on another arm than the others (its rig's "
                           "[arm.kinematics]): one dataset is one robot's")
        fps, size, arm = rate, frame, its_arm
        episodes += episodes_of(rec, include_failed)
    if not episodes or fps is None:
        raise BadInput("no trials to export" + ("" if include_failed else " (only centred ones, "
                                                "and picks that lifted, count; see --include-failed)"))
    if task is not None:
        for ep in episodes:
            ep.task = task
    # written into a private folder beside ``root`` and put in place in one rename: a
    # failure halfway leaves nothing, and nothing that appears meanwhile is replaced
    final, root = root, Path(tempfile.mkdtemp(prefix=f".{root.name}.", dir=root.parent))
    try:
        result = _write(root, episodes, fps, repo_id, progress)
        os.rename(root, final)
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return {**result, "root": str(final)}


def _write(root: Path, episodes: list[Episode], fps: int, repo_id: str,
           progress: Callable[[str], None] | None) -> dict[str, Any]:
    import pyarrow as pa

    first = _decoded(episodes[0].jpegs[0], episodes[0].where())
    h, w = first.shape[:2]
    video = write_video(root / "videos" / VIDEO_KEY / "chunk-000" / "file-000.mp4", _frames(
        episodes, first, image_stats := ChannelHistogram(), progress), (w, h), fps)
    lengths = [len(ep.jpegs) for ep in episodes]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
    n = int(sum(lengths))
    columns: dict[str, Any] = {}
    for key, names in VECTORS.items():
        values = [v for ep in episodes for v in ep.values[key]]
        # LeRobot reads a feature of shape [1] as a plain column, not a list of one
        columns[key] = pa.array([v[0] for v in values], pa.float32()) if len(names) == 1 else \
            pa.array(values, pa.list_(pa.float32(), len(names)))
    frame_index = np.concatenate([np.arange(k) for k in lengths])
    columns["timestamp"] = pa.array((frame_index / fps).astype(np.float32), pa.float32())
    columns["frame_index"] = pa.array(frame_index, pa.int64())
    columns["episode_index"] = pa.array(np.repeat(np.arange(len(episodes)), lengths), pa.int64())
    columns["index"] = pa.array(np.arange(n), pa.int64())
    tasks = list(dict.fromkeys(ep.task for ep in episodes))  # in the order they first come
    columns["task_index"] = pa.array(np.repeat([tasks.index(ep.task) for ep in episodes],
                                               lengths), pa.int64())
    _parquet(root / "data" / "chunk-000" / "file-000.parquet", columns)
    _tasks_table(root, tasks)
    vk = f"videos/{VIDEO_KEY}"
    _parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet", {
        "episode_index": pa.array(range(len(episodes)), pa.int64()),
        "tasks": pa.array([[ep.task] for ep in episodes], pa.list_(pa.string())),
        "length": pa.array(lengths, pa.int64()),
        "data/chunk_index": pa.array([0] * len(episodes), pa.int64()),
        "data/file_index": pa.array([0] * len(episodes), pa.int64()),
        "dataset_from_index": pa.array(starts, pa.int64()),
        "dataset_to_index": pa.array(starts + np.array(lengths), pa.int64()),
        f"{vk}/chunk_index": pa.array([0] * len(episodes), pa.int64()),
        f"{vk}/file_index": pa.array([0] * len(episodes), pa.int64()),
        f"{vk}/from_timestamp": pa.array(starts / fps, pa.float64()),
        f"{vk}/to_timestamp": pa.array((starts + np.array(lengths)) / fps, pa.float64()),
        "meta/episodes/chunk_index": pa.array([0] * len(episodes), pa.int64()),
        "meta/episodes/file_index": pa.array([0] * len(episodes), pa.int64()),
        "source": [f"{ep.source}#trial{ep.trial}" for ep in episodes],
    })
    stats: dict[str, Any] = {key: _stats(np.array([v for ep in episodes for v in ep.values[key]]))
                             for key in VECTORS}
    stats[VIDEO_KEY] = image_stats.stats()
    for key, arr in (("timestamp", frame_index / fps), ("frame_index", frame_index),
                     ("index", np.arange(n))):
        stats[key] = _stats(np.asarray(arr, dtype=float)[:, None])
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))
    features: dict[str, Any] = {
        VIDEO_KEY: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                    "info": video}}
    for key, names in VECTORS.items():
        features[key] = {"dtype": "float32", "shape": [len(names)], "names": names}
    features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
    for key in ("frame_index", "episode_index", "index", "task_index"):
        features[key] = {"dtype": "int64", "shape": [1], "names": None}
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": "hgtool_5dof_arm",
        "total_episodes": len(episodes), "total_frames": n, "total_tasks": len(tasks),
        "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
        "fps": fps, "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    (root / "README.md").write_text(dataset_card(repo_id, __version__, fps, n, tasks, [
        (ep.source, ep.task) for ep in episodes], features))
    return {"root": str(root), "episodes": len(episodes), "frames": n, "fps": fps,
            "filled_frames": sum(ep.filled for ep in episodes)}


def _made_on(rec: Recording) -> tuple[int, tuple[int, int], KinematicsCfg]:
    """The camera's rate and frame size (w, h) and the arm's geometry, from the recording's rig."""
    rig = rig_in_metadata(rec.metadata, str(rec.path)) or Rig()  # the default if it says none
    camera = rig.camera
    if not math.isclose(camera.fps, round(camera.fps)):
        raise BadInput(f"{rec.path}: the camera ran at {camera.fps} fps; LeRobot takes whole "
                       "frame rates")
    return round(camera.fps), (camera.width, camera.height), rig.arm.kinematics
