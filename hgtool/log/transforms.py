"""The /tf message: the arm's link frames and the camera, each in the one before.

From poses given as plain floats, row by row: the writer process builds it
(:data:`hgtool.log.wire.BUILT_THERE`) from what the loop hands over, so it
imports nothing of the arm's model, and floats cross to it for a tenth of what arrays cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hgtool.log.schemas import stamp
from hgtool.rotation import quaternion_of_rows

Pose = Sequence[Sequence[float]]  # a 4×4 pose's rows


def tf_message(t_ns: int, steps: Sequence[Pose], links: Sequence[str],
               camera_in_gripper: Pose) -> dict[str, Any]:
    """/tf: base → ``links`` … → camera, from the DH steps of the arm's reported joint
    angles (``mount.arm.joint_transforms(q)``: each link in the one before, no inverse
    needed) and the camera's pose in the last link (``mount.rows_in_gripper``)."""
    ts = stamp(t_ns)
    poses = (*steps, camera_in_gripper)
    transforms = []
    parent = "base"
    for child, pose in zip((*links, "camera"), poses, strict=True):
        transforms.append(_transform(ts, parent, child, pose))
        parent = child
    return {"transforms": transforms}


def _transform(ts: dict[str, int], parent: str, child: str, pose: Pose) -> dict[str, Any]:
    x, y, z, w = quaternion_of_rows(pose)
    return {"timestamp": ts, "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": pose[0][3], "y": pose[1][3], "z": pose[2][3]},
            "rotation": {"x": x, "y": y, "z": z, "w": w}}
