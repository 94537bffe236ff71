"""The recording's contract: topics, their schemas (JSON Schema), and message builders.

Foxglove's well-known schemas are registered under their own names with JSON encoding, so
the Foxglove app shows images, overlays, transforms and plots without custom code. Times
are ``{"sec", "nsec"}``; NaN is written as null (JSON has no NaN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_NUM = {"type": ["number", "null"]}
_POINT2 = {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
_VEC3 = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUAT = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}
_COLOR = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("r", "g", "b", "a")},
}


def _obj(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props}


def _arr(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.CompressedImage": _obj("foxglove.CompressedImage", {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    }),
    "foxglove.ImageAnnotations": _obj("foxglove.ImageAnnotations", {
        "circles": _arr({"type": "object", "properties": {
            "timestamp": _TIME, "position": _POINT2, "diameter": {"type": "number"},
            "thickness": {"type": "number"}, "fill_color": _COLOR, "outline_color": _COLOR}}),
        "points": _arr({"type": "object", "properties": {
            "timestamp": _TIME,
            "type": {"type": "integer", "description": "0 unknown, 1 points, 2 line loop, "
                     "3 line strip, 4 line list"},
            "points": _arr(_POINT2), "outline_color": _COLOR, "outline_colors": _arr(_COLOR),
            "fill_color": _COLOR, "thickness": {"type": "number"}}}),
        "texts": _arr({"type": "object", "properties": {
            "timestamp": _TIME, "position": _POINT2, "text": {"type": "string"},
            "font_size": {"type": "number"}, "text_color": _COLOR,
            "background_color": _COLOR}}),
    }),
    "foxglove.JointStates": _obj("foxglove.JointStates", {
        "timestamp": _TIME,
        "joints": _arr({"type": "object", "properties": {
            "name": {"type": "string"}, "position": _NUM, "velocity": _NUM, "effort": _NUM}}),
    }),
    "foxglove.FrameTransforms": _obj("foxglove.FrameTransforms", {
        "transforms": _arr({"type": "object", "properties": {
            "timestamp": _TIME, "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"}, "translation": _VEC3, "rotation": _QUAT}}),
    }),
    "foxglove.Log": _obj("foxglove.Log", {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer"},
    }),
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {
        "deletions": _arr({"type": "object"}),
        "entities": _arr({"type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
            "lifetime": _TIME, "frame_locked": {"type": "boolean"},
            "arrows": _arr({"type": "object", "properties": {
                "pose": {"type": "object", "properties": {"position": _VEC3,
                                                           "orientation": _QUAT}},
                "shaft_length": {"type": "number"}, "shaft_diameter": {"type": "number"},
                "head_length": {"type": "number"}, "head_diameter": {"type": "number"},
                "color": _COLOR}})}}),
    }),
    "hgtool.Target": _obj("hgtool.Target", {
        "detected": {"type": "boolean"}, "u": _NUM, "v": _NUM,
        "offset_u": _NUM, "offset_v": _NUM, "width": _NUM, "height": _NUM, "area": _NUM,
        "depth_m": _NUM, "clipped": {"type": "boolean"},
        "category": {"enum": ["far", "near", "too_close", "centered", "none"]},
        "confidence": {"type": "number", "description": "how sure the detector is that this "
                       "is the object, 0..1 (1: the only candidate)"},
        "angle_deg": {"type": ["number", "null"], "description": "the object's edges from "
                      "the image's u axis toward +v, deg, -45..45 (null: cut by the border)"},
    }),
    "hgtool.GuidanceForce": _obj("hgtool.GuidanceForce", {
        "enabled": {"type": "boolean"}, "fx": _NUM, "fy": _NUM,
        "k_x": _NUM, "k_y": _NUM, "waypoint_x": _NUM, "waypoint_y": _NUM, "sigma": _NUM,
        "category": {"type": "string"},
        "rendered": {"enum": ["constant", "rumble", "none"]},
    }),
    "hgtool.JoystickState": _obj("hgtool.JoystickState", {
        "x": _NUM, "y": _NUM, "twist": _NUM, "throttle": _NUM,
        "buttons": _arr({"type": "string"}),
    }),
    "hgtool.TrialEvent": _obj("hgtool.TrialEvent", {
        "trial": {"type": "integer"}, "place": {"type": "integer"},
        "guidance": {"type": "boolean"},
        "event": {"enum": ["start", "centered", "timeout", "abort", "grasped", "missed",
                           "pushed", "dropped", "lifted"]},
        "task": {"enum": ["center", "grasp"], "description": "on start events of a grasp "
                 "trial (absent: centring)"},
        "elapsed_ms": _NUM,
    }),
    "hgtool.LoopTiming": _obj("hgtool.LoopTiming", {
        "stages_us": {"type": "object", "additionalProperties": {"type": "number"},
                      "description": "the tick's measured cost, with hardware; a simulated "
                      "(virtual-time) run records frame_seq only, so that its file is the "
                      "seed's alone"},
        "work_us": _NUM, "frame_age_us": _NUM, "frame_seq": {"type": "integer"},
    }),
    "hgtool.SimTruth": _obj("hgtool.SimTruth", {
        "object": _arr({"type": "number"}), "object_yaw_deg": _NUM,
        "end_effector": _arr({"type": "number"}), "camera": _arr({"type": "number"}),
        "object_px": {"type": ["array", "null"], "items": {"type": "number"},
                      "description": "the object's centre as it truly projects, px from the "
                      "image centre (u right, v down); null when out of view"},
    }),
}

TOPICS: dict[str, str] = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/vision/target": "hgtool.Target",
    "/guidance/force": "hgtool.GuidanceForce",
    "/joystick/state": "hgtool.JoystickState",
    "/arm/command": "foxglove.JointStates",
    "/arm/state": "foxglove.JointStates",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/trial": "hgtool.TrialEvent",
    "/loop/timing": "hgtool.LoopTiming",
    "/sim/truth": "hgtool.SimTruth",
    "/log": "foxglove.Log",
    "/replay/prediction": "foxglove.JointStates",
}

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def num(x: float) -> float | None:
    """A float for JSON: NaN and infinities become null."""
    x = float(x)
    return x if math.isfinite(x) else None


def joint_states(t_ns: int, names: tuple[str, ...], positions: Any) -> dict[str, Any]:
    if hasattr(positions, "tolist"):  # an array's floats at once, not its scalars one by one
        positions = positions.tolist()
    return {
        "timestamp": stamp(t_ns),
        "joints": [{"name": n, "position": num(p)} for n, p in zip(names, positions, strict=False)],
    }


def log_message(t_ns: int, level: str, message: str, name: str = "hgtool") -> dict[str, Any]:
    return {"timestamp": stamp(t_ns), "level": LOG_LEVELS[level], "message": message,
            "name": name, "file": "", "line": 0}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


GREEN = _color(0.1, 0.9, 0.2)
YELLOW = _color(1.0, 0.85, 0.1)


def view_annotations(t_ns: int, box: Sequence[tuple[float, float]],
                     strokes: Sequence[tuple[tuple[float, float], tuple[float, float]]]
                     ) -> dict[str, Any]:
    """The paper's view (:func:`hgtool.guidance.vision.paper_marks`): ``box`` the corners
    of the centre square '□', ``strokes`` the '+' at the object (none when it is not seen)."""
    ts = stamp(t_ns)
    points = [{"timestamp": ts, "type": 2, "points": [{"x": x, "y": y} for x, y in box],
               "outline_color": YELLOW, "outline_colors": [], "fill_color": _color(0, 0, 0, 0),
               "thickness": 1.0}]
    if strokes:
        cross = [{"x": x, "y": y} for stroke in strokes for x, y in stroke]
        points.append({"timestamp": ts, "type": 4, "points": cross, "outline_color": GREEN,
                       "outline_colors": [], "fill_color": _color(0, 0, 0, 0),
                       "thickness": 2.0})
    return {"circles": [], "points": points, "texts": []}


def force_arrow(t_ns: int, fx: float, fy: float) -> dict[str, Any]:
    """/scene: the guidance force as an arrow in the camera frame (x right, y down in the
    image), 10 cm at full force; a zero force is an empty scene."""
    ts = stamp(t_ns)
    magnitude = math.hypot(fx, fy)
    entity: dict[str, Any] = {"timestamp": ts, "frame_id": "camera", "id": "guidance-force",
                              "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True,
                              "arrows": []}
    if magnitude > 0:
        # the stick's forward is the image's up (−y): the arrow turns about the optical axis
        angle = math.atan2(-fy, fx)
        q = {"x": 0.0, "y": 0.0, "z": math.sin(angle / 2), "w": math.cos(angle / 2)}
        entity["arrows"].append({
            "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.05}, "orientation": q},
            "shaft_length": 0.1 * magnitude, "shaft_diameter": 0.004, "head_length": 0.015,
            "head_diameter": 0.01, "color": {"r": 0.0, "g": 0.8, "b": 1.0, "a": 1.0}})
    return {"deletions": [], "entities": [entity]}
