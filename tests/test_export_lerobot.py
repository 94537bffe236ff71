"""hgtool export lerobot: the LeRobotDataset v3.0 layout, checked against the format as
LeRobot documents it (parquet schemas, the video's frame count, the meta files)."""

import json

import pytest
from conftest import one_line_exit_2, run_cli

pa = pytest.importorskip("pyarrow")
av = pytest.importorskip("av")
import pyarrow.parquet as pq  # noqa: E402

from hgtool.rig import Rig  # noqa: E402
from hgtool.session import RecordOptions, Session  # noqa: E402
from hgtool.sim.devices import SimCamera  # noqa: E402


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("lerobot") / "r.mcap"
    Session(Rig(), RecordOptions(out=path, trials=3, seed=5, command="test", view=False)).run()
    return path


def video_frames(path) -> int:
    with av.open(str(path)) as c:
        return sum(1 for _ in c.decode(video=0))


def test_the_dataset_is_laid_out_as_lerobot_writes_it(recording, tmp_path, capsys):
    root = tmp_path / "ds"
    code, out, err = run_cli(["export", "lerobot", str(recording), "--root", str(root),
                              "--json"], capsys)
    assert code == 0, err
    result = json.loads(out)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30
    assert info["total_episodes"] == result["episodes"] == 3
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    assert data.num_rows == info["total_frames"] == result["frames"]
    for key, feature in info["features"].items():
        if feature["dtype"] == "video":
            assert feature["shape"] == [240, 320, 3] and feature["info"]["video.codec"] == "av1"
            continue
        column = data.column(key)
        if feature["shape"] != [1]:  # vectors: fixed-size lists of float32
            assert column.type == pa.list_(pa.float32(), feature["shape"][0])
        else:  # shape [1]: a plain column, as LeRobot's features → datasets' Value read it
            assert not pa.types.is_list(column.type)
    video = root / "videos" / "observation.images.wrist" / "chunk-000" / "file-000.mp4"
    assert video_frames(video) == info["total_frames"]
    rows = data.to_pylist()
    assert all(abs(r["timestamp"] - r["frame_index"] / 30) < 1e-6 for r in rows)
    assert [r["index"] for r in rows] == list(range(len(rows)))
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    key = "videos/observation.images.wrist"
    for i, ep in enumerate(episodes):
        mine = [r for r in rows if r["episode_index"] == i]
        assert ep["length"] == len(mine) == ep["dataset_to_index"] - ep["dataset_from_index"]
        assert mine[0]["index"] == ep["dataset_from_index"]
        assert ep[f"{key}/to_timestamp"] - ep[f"{key}/from_timestamp"] == pytest.approx(
            len(mine) / 30)
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    assert tasks.column("task_index").to_pylist() == [0]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]
    stats = json.loads((root / "meta" / "stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 6
    assert len(stats["observation.images.wrist"]["mean"]) == 3  # per channel, (3, 1, 1)
    # the arm's state is what it reported; the action what was commanded
    first = rows[0]
    assert len(first["observation.state"]) == len(first["action"]) == 6


# the fields of LeRobot 0.7.1's DatasetInfo: it warns of any other when it opens a dataset
LEROBOT_INFO = {"codebase_version", "fps", "features", "total_episodes", "total_frames",
                "total_tasks", "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb",
                "data_path", "video_path", "storage_format", "robot_type", "splits", "tools"}


def test_provenance_goes_to_the_dataset_card_not_into_info(recording, tmp_path, capsys):
    from hgtool import __version__

    root = tmp_path / "ds"
    code, _, err = run_cli(["export", "lerobot", str(recording), "--root", str(root),
                            "--repo-id", "lab/centre_demos"], capsys)
    assert code == 0, err
    assert set(json.loads((root / "meta" / "info.json").read_text())) <= LEROBOT_INFO
    card = (root / "README.md").read_text()
    front, body = card.split("---\n")[1:3]
    assert "- LeRobot" in front and "data_files: data/*/*.parquet" in front
    assert body.startswith("\n# lab/centre_demos\n") and f"hgtool {__version__}" in body
    assert "3 episodes" in body and "`r.mcap`: 3 episodes" in body
    assert "`observation.state`: float32 [6], j1, j2, j3, j4, j5, gripper" in body


def test_dropped_frames_are_filled_so_timestamps_stay_capture_times(tmp_path, monkeypatch):
    from hgtool.clock import VirtualClock
    from hgtool.export.lerobot import export

    real = SimCamera.read
    n = {"reads": 0}

    def stalling(self):
        n["reads"] += 1
        if n["reads"] == 40:  # inside the first trial: the loop falls 5 frames behind
            assert isinstance(self.clock, VirtualClock)
            self.clock.sleep_until(self.clock.now() + 0.21)
        return real(self)

    monkeypatch.setattr(SimCamera, "read", stalling)
    rec = tmp_path / "r.mcap"
    Session(Rig(), RecordOptions(out=rec, trials=1, seed=5, command="test", view=False)).run()
    said: list[str] = []
    result = export([rec], tmp_path / "ds", progress=said.append)
    assert result["filled_frames"] == 5
    assert said == [f"reading {rec}", f"encoding the video: frame 0 of {result['frames']:,}"]
    from hgtool.log.reader import read_recording

    r = read_recording(rec, topics=["/trial", "/loop/timing"])
    start, end = r.trial_spans()[0]
    seqs = [m.data["frame_seq"] for m in r.topic("/loop/timing")
            if start.log_time <= m.log_time <= end.log_time]
    assert result["frames"] == seqs[-1] - seqs[0] + 1  # one row per frame period


def test_an_existing_root_is_refused_and_nothing_is_written(recording, tmp_path, capsys):
    root = tmp_path / "ds"
    root.mkdir()
    (root / "keep").write_text("x")
    assert "already exists" in one_line_exit_2(["export", "lerobot", str(recording), "--root",
                                                str(root)], capsys)
    assert [p.name for p in root.iterdir()] == ["keep"]


@pytest.mark.parametrize("repo_id", ["bad id/x", "a/b/c", "me/x--y", "me/..x", "me/", ""])
def test_a_repo_id_the_hub_would_refuse_is_one_line_and_nothing_is_written(repo_id, recording,
                                                                          tmp_path, capsys):
    err = one_line_exit_2(["export", "lerobot", str(recording), "--root", str(tmp_path / "ds"),
                           "--repo-id", repo_id], capsys)
    assert err.startswith("hgtool: error: --repo-id: expected [NAMESPACE/]NAME")
    assert list(tmp_path.iterdir()) == []


def test_the_encoder_leaves_the_threads_scheduling_as_it_was(recording, tmp_path, capsys):
    """SVT-AV1, run as root, makes the thread that opened it SCHED_FIFO at priority 99;
    everything started from it after would inherit that (in the tests: a busy headless
    browser that took both cores from the rest of the suite)."""
    import os

    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    code, _, err = run_cli(["export", "lerobot", str(recording), "--root", str(tmp_path / "ds")],
                           capsys)
    assert code == 0, err
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == before


def test_the_image_statistics_are_those_of_every_pixel_of_every_frame():
    """From per-channel histograms: the same min, max, mean and std (RGB, 0..1) as numpy's
    over all the frames' pixels at once, with no frame left out."""
    import numpy as np

    from hgtool.export.image_stats import ChannelHistogram

    rng = np.random.default_rng(3)
    frames = [rng.integers(lo, 256, (24, 32, 3), dtype=np.uint8) for lo in (0, 40, 90, 7, 200)]
    hist = ChannelHistogram()
    for f in frames:
        hist.add(f)
    stats = hist.stats()
    rgb = np.stack([f[..., ::-1] for f in frames]).reshape(-1, 3) / 255.0
    for key, want in (("min", rgb.min(0)), ("max", rgb.max(0)), ("mean", rgb.mean(0)),
                      ("std", rgb.std(0))):
        got = np.array(stats[key]).reshape(3)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15), key
    assert stats["count"] == [len(frames)]


@pytest.mark.parametrize("good", [0, 30])
def test_a_frame_that_is_no_jpeg_is_named_and_nothing_is_left(recording, tmp_path, monkeypatch,
                                                              capfd, good):
    """The first frame, or one while the video is being encoded (which then ends without
    an error of the encoder's own on stderr)."""
    from hgtool.errors import BadInput
    from hgtool.export import lerobot

    real, n = lerobot._jpeg, iter(range(10**6))
    monkeypatch.setattr(lerobot, "_jpeg", lambda m, where: real(m, where) if next(n) < good
                        else b"\xff\xd8 not a jpeg")
    with pytest.raises(BadInput, match=r"r\.mcap: trial 1: a /camera/image message is not a JPEG"):
        lerobot.export([recording], tmp_path / "ds")
    assert list(tmp_path.iterdir()) == []  # neither the dataset nor its private folder
    assert "Svt" not in capfd.readouterr().err


def test_frames_of_another_size_are_refused_by_episode():
    import cv2
    import numpy as np

    from hgtool.errors import BadInput
    from hgtool.export.image_stats import ChannelHistogram
    from hgtool.export.lerobot import Episode, _decoded, _frames

    def jpeg(w, h):
        return cv2.imencode(".jpg", np.full((h, w, 3), 128, np.uint8))[1].tobytes()

    small = jpeg(32, 24)
    episodes = [Episode("a.mcap", 0, [small, small]), Episode("b.mcap", 4, [jpeg(64, 48)])]
    frames = _frames(episodes, _decoded(small, "a.mcap"), ChannelHistogram())
    assert [f.shape for f in (next(frames), next(frames))] == [(24, 32, 3)] * 2
    with pytest.raises(BadInput, match=r"b\.mcap: trial 5: a frame of 64×48 px, the first of 32×24"):
        next(frames)


def test_recordings_of_another_frame_size_are_refused_before_anything_is_written(
        recording, tmp_path, capsys):
    from hgtool.rig import CameraCfg

    big = tmp_path / "big.mcap"
    Session(Rig(camera=CameraCfg(width=640, height=480)),
            RecordOptions(out=big, trials=1, seed=5, command="test", view=False)).run()
    root = tmp_path / "ds"
    err = one_line_exit_2(["export", "lerobot", str(recording), str(big), "--root", str(root)],
                          capsys)
    assert "big.mcap: frames of 640×480 px, the others' of 320×240" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.mcap"]


def test_picks_that_lifted_are_episodes_of_their_own_task(recording, tmp_path, capsys):
    """A grasp trial succeeds when it lifts (not when it centres, on the way), and its
    task text says it picks; with centring trials beside it, the dataset has both tasks,
    each frame indexed to its own; --task names one task for every episode."""
    from hgtool.export.lerobot import DEFAULT_TASK, PICK_TASK
    from hgtool.rig import load_rig
    from hgtool.rig_file import RIGS

    picks, centred = tmp_path / "g.mcap", tmp_path / "c.mcap"
    so101 = load_rig(RIGS / "so101.toml")
    Session(so101, RecordOptions(out=picks, trials=2, seed=3, command="test", view=False,
                                 task="grasp")).run()
    Session(so101, RecordOptions(out=centred, trials=3, seed=5, command="test", view=False)).run()
    # one dataset is one robot's: the Pioneer Arm's centring beside the SO-101's picks is not
    err = one_line_exit_2(["export", "lerobot", str(picks), str(recording), "--root",
                           str(tmp_path / "two")], capsys)
    assert "r.mcap: recorded on another arm than the others" in err
    assert not (tmp_path / "two").exists()
    root = tmp_path / "ds"
    code, out, err = run_cli(["export", "lerobot", str(picks), str(centred), "--root",
                              str(root), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["episodes"] == 2 + 3  # the two picks, and the centred trials
    tasks = pq.read_table(root / "meta" / "tasks.parquet").column("task").to_pylist()
    assert tasks == [PICK_TASK, DEFAULT_TASK]
    episodes = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    for ep in episodes.to_pylist():
        rows = data[ep["dataset_from_index"]:ep["dataset_to_index"]]
        assert {r["task_index"] for r in rows} == {tasks.index(ep["tasks"][0])}
    picked = [ep for ep in episodes.to_pylist() if ep["tasks"] == [PICK_TASK]]
    assert len(picked) == 2 and json.loads((root / "meta" / "info.json").read_text())[
        "total_tasks"] == 2
    code, _, err = run_cli(["export", "lerobot", str(picks), "--root", str(tmp_path / "one"),
                            "--task", "pick it"], capsys)
    assert code == 0, err
    assert pq.read_table(tmp_path / "one" / "meta" / "tasks.parquet").column(
        "task").to_pylist() == ["pick it"]


def test_the_card_names_recordings_by_file_unless_two_share_a_name():
    from hgtool.export.card import dataset_card

    features = {"action": {"dtype": "float32", "shape": [6], "names": ["j1"]}}
    card = dataset_card("x/y", "0.1", 30, 10, ["t"], [("/a/r.mcap", "t"), ("/b/s.mcap", "t")],
                        features)
    assert "- `r.mcap`: 1 episode\n" in card and "- `s.mcap`: 1 episode\n" in card
    card = dataset_card("x/y", "0.1", 30, 10, ["t"], [("/a/r.mcap", "t"), ("/b/r.mcap", "t")],
                        features)
    assert "- `/a/r.mcap`: 1 episode\n" in card and "- `/b/r.mcap`: 1 episode\n" in card
