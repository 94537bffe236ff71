"""Open an `hgtool export lerobot` dataset with LeRobot's own LeRobotDataset, decode every
frame, and check that each frame's timestamp is its index over the fps.

LeRobot (0.6 and later) needs Python 3.12 and pins its own torch, so it lives in a venv
of its own, never in hgtool's:

    python3.12 -m venv lr && lr/bin/pip install 'lerobot[dataset]'
    hgtool export lerobot r.mcap --root ds --repo-id local/hg_centre
    lr/bin/python examples/load_in_lerobot.py ds local/hg_centre
"""

import sys
from importlib.metadata import version

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main(root: str, repo_id: str) -> int:
    ds = LeRobotDataset(repo_id, root=root)
    print(f"lerobot {version('lerobot')}: {ds.num_episodes} episodes, {ds.num_frames} frames "
          f"at {ds.fps} fps")
    print("features:", ", ".join(sorted(ds.features)))
    off = 0
    for i in range(len(ds)):  # every frame, its video frame decoded
        item = ds[i]
        off += abs(float(item["timestamp"]) - int(item["frame_index"]) / ds.fps) > 1e-4
    first = ds[0]
    print(f"decoded {len(ds)} frames ({tuple(first['observation.images.wrist'].shape)}); "
          f"timestamps off frame_index/fps: {off}; task: {first['task']!r}")
    return 1 if off else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
