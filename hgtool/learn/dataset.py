"""Recordings → trials (the input patterns built from them: :mod:`hgtool.learn.patterns`).

A trial runs from its ``/trial`` start event to its end event. Its steps t = 0..T are the
frames in between, aligned by ``log_time``: the object's position in the camera frame
P_O^C(t) (``/vision/target`` offset from the image centre, px; while the object is not
seen, the last seen position is carried forward) and the commanded joint angles θ(t)
(``/arm/command``, rad, joints 1..N); for a grasp trial also the object's apparent size
and angle, the gripper's command, the gripper's position as the arm last reported it
before each step (``/arm/state``) and where the object truly lay at each step.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hgtool import rig_file
from hgtool.arm_model import PIONEER, ArmKinematics
from hgtool.errors import BadInput
from hgtool.geometry import arm_kinematics, rig_intrinsics
from hgtool.log.reader import Recording, find_recordings, gc_paused, read_recording
from hgtool.pinhole import side_px
from hgtool.rig import Rig

log = logging.getLogger(__name__)

JOINT_NAMES = ("j1", "j2", "j3", "j4", "j5")  # the joints a model drives
GRASP_JOINTS = (*JOINT_NAMES, "gripper")  # and a model of --task grasp, the jaws too
TOPICS = ("/trial", "/vision/target", "/arm/command", "/arm/state", "/sim/truth",
          "/guidance/force")
N_JOINTS = 5
# what a model sees of the object at each step: the paper's P_O^C (the offset from the
# image centre, px); for a grasp also its apparent size (px: the depth cue as it comes
# near) and its edges' angle in the image (deg: how far the jaws are off square)
CENTER_VIEW = ("offset_u", "offset_v")
GRASP_VIEW = (*CENTER_VIEW, "size_px", "angle_deg")
SUCCESS = ("centered", "lifted")  # the outcomes a trial teaches by default


@dataclass(frozen=True)
class Trial:
    source: str  # the recording's path
    index: int  # the trial's number in its recording
    place: int
    guided: bool
    outcome: str  # centered (or lifted, a grasp), timeout or abort
    t_ns: np.ndarray  # (T+1,)
    obj: np.ndarray  # (T+1, 2) P_O^C: object offset from the image centre, px
    theta: np.ndarray  # (T+1, N) commanded joint angles, rad
    object_place: tuple[float, float, float] | None = None  # x, y (m), yaw (deg); simulation only
    joint_step: np.ndarray | None = None  # (N,) the arm's finest step per joint (rad), if recorded
    # (T, N) what a teacher would have commanded next at each step, where it is not what
    # was commanded (states a learned policy visited, labelled by the person: see dagger)
    target: np.ndarray | None = None
    force: np.ndarray | None = None  # (T+1, 2) the guidance force rendered (fx, fy), if logged
    # (T,) whether the teacher's hand pushes at each step (None: wherever its next
    # command differs from the current one)
    pushing: np.ndarray | None = None
    arm: ArmKinematics = PIONEER  # the arm it was recorded on (its rig file's kinematics)
    task: str = "center"  # or "grasp": obj has GRASP_VIEW's columns, theta the gripper too
    # (T+1, 4) where the simulated object truly was at each step: x, y, z (m, its top),
    # yaw (rad); a grasp's teacher reads it (the object moves: pushed, carried)
    truth: np.ndarray | None = None
    table_z: float = 0.0  # the table's height (m, base frame), from its rig file
    # (T+1,) a grasp's: the gripper's position as the arm last reported it before each step
    # (rad, ``/arm/state``): what the hand feels, the jaws stopped by a block they grip or
    # shut on nothing (the command says neither)
    gripper_reported: np.ndarray | None = None
    # another law than the rig's divided force guided it (``--guidance-law``: its provenance)
    guidance_law: str | None = None

    @property
    def steps(self) -> int:
        return len(self.t_ns) - 1

    @property
    def centered(self) -> bool:
        return self.outcome == "centered"

    @property
    def moves(self) -> np.ndarray:
        """(T,) whether the arm is driven at each step, as the hold net learns it."""
        if self.pushing is not None:
            return self.pushing
        return np.any(np.abs(self.next_theta - self.theta[:-1]) > 1e-9, axis=1)

    @property
    def next_theta(self) -> np.ndarray:
        """(T, N) θ(t+1) to learn for t = 0..T−1: the teacher's labels, else what followed."""
        return self.theta[1:] if self.target is None else self.target


@dataclass(frozen=True)
class Source:
    """One recording used for training: where, its content hash, how many trials it gave."""

    path: str
    sha256: str
    trials: int
    complete: bool
    rig: Rig | None = field(default=None, compare=False, repr=False)  # it was made on


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def task_spec(task: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The joints a model of ``task`` drives, and what it sees of the object."""
    return (GRASP_JOINTS, GRASP_VIEW) if task == "grasp" else (JOINT_NAMES, CENTER_VIEW)


def task_of(trials: Sequence[Trial]) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
    """The trials' task, the joints a model of it drives, and what it sees of the object."""
    task = "grasp" if trials and trials[0].task == "grasp" else "center"
    return (task, *task_spec(task))


def recorded_task(rec: Recording) -> str:
    """What its trials were: "grasp" if its first trial's start says so, else "center"."""
    spans = rec.trial_spans()
    return "grasp" if spans and spans[0][0].data.get("task") == "grasp" else "center"


def seen(data: dict[str, Any], view: Sequence[str]) -> list[float]:
    """A ``/vision/target`` message's columns of ``view`` (NaN where the object was not
    seen; its angle 0 where the detector could not tell it: nothing to turn by)."""
    out = []
    for key in view:
        if key == "size_px":  # as Target.size_px
            value = side_px(data["width"], data["height"], data.get("area") or 0.0,
                            bool(data.get("clipped"))) if data.get("detected") else None
        elif key == "angle_deg" and data.get("detected") and data.get(key) is None:
            value = 0.0  # seen, but no edge long enough: unknown, not the last one seen
        else:
            value = data.get(key)
        out.append(np.nan if value is None else float(value))
    return out


def trials_of(rec: Recording, include_failed: bool = False) -> list[Trial]:
    """The trials of one recording, split by its ``/trial`` events."""
    targets = rec.topic("/vision/target")
    commands = rec.topic("/arm/command")
    if not commands or not targets:
        raise BadInput(f"{rec.path}: no /arm/command or /vision/target messages: "
                       "not an hgtool recording")
    task = recorded_task(rec)
    names, view = task_spec(task)
    joints = len(names)
    cmd_t = np.array([m.log_time for m in commands], dtype=np.int64)
    theta_all = np.array([[j["position"] for j in m.data["joints"][:joints]] for m in commands],
                         dtype=float)
    tgt_t = np.array([m.log_time for m in targets], dtype=np.int64)
    obj_all = _carry_forward(np.array([seen(m.data, view) for m in targets]).reshape(-1, len(view)))
    truth = rec.topic("/sim/truth")
    truth_all = (np.array([m.log_time for m in truth], dtype=np.int64), truth)
    forces = rec.topic("/guidance/force")
    force_t = np.array([m.log_time for m in forces], dtype=np.int64)
    force_all = np.array([[m.data["fx"] or 0.0, m.data["fy"] or 0.0] for m in forces],
                         dtype=float).reshape(-1, 2)
    reports = _gripper_reports(rec) if task == "grasp" else None
    step = joint_step(rec)
    out: list[Trial] = []
    for start, end in rec.trial_spans():
        outcome = end.data["event"] if end is not None else "abort"
        if outcome in SUCCESS or include_failed:
            trial = _cut(rec, start, end, cmd_t, theta_all, tgt_t, obj_all, truth_all)
            if trial is not None:
                felt = None
                if len(force_t):  # the force at or just before each step
                    k = np.clip(np.searchsorted(force_t, trial.t_ns, "right") - 1, 0,
                                len(force_t) - 1)
                    felt = force_all[k]
                out.append(replace(trial, joint_step=step, force=felt, task=task,
                                   gripper_reported=_before(reports, trial.t_ns)))
    return out


def _gripper_reports(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The gripper's reported positions (``/arm/state``, its sixth joint) and their times."""
    states = [m for m in rec.topic("/arm/state") if len(m.data["joints"]) > N_JOINTS]
    if not states:
        raise BadInput(f"{rec.path}: a grasp recording without the gripper's reports "
                       "(/arm/state with 6 joints)")
    return (np.array([m.log_time for m in states], dtype=np.int64),
            np.array([m.data["joints"][N_JOINTS]["position"] for m in states], dtype=float))


def _before(reports: tuple[np.ndarray, np.ndarray] | None, t_ns: np.ndarray) -> np.ndarray | None:
    """The last report before each of ``t_ns`` (the first one before any): what a
    controller deciding at that tick knows, the arm read at the end of the one before."""
    if reports is None:
        return None
    times, values = reports
    return values[np.clip(np.searchsorted(times, t_ns, "left") - 1, 0, len(times) - 1)]


def joint_step(rec: Recording) -> np.ndarray | None:
    """The arm's finest step per joint (rad), from the metadata (older recordings lack it)."""
    text = rec.metadata.get("hgtool", {}).get("joint_step_rad")
    if text is None:
        return None
    try:
        step = np.array(json.loads(text), dtype=float)
    except (ValueError, TypeError):
        step = np.array([])
    if step.ndim != 1 or len(step) < N_JOINTS or not np.all(np.isfinite(step) & (step >= 0)):
        raise BadInput(f"{rec.path}: metadata hgtool.joint_step_rad: expected a list of "
                       f"{N_JOINTS} or more steps (rad, ≥ 0), got {text[:60]!r}")
    return step[:N_JOINTS]


def _carry_forward(obj: np.ndarray) -> np.ndarray:
    """Frames where the object was not seen take the last seen position (0, 0 before any);
    each column on its own (an angle unknown while the object is cut keeps the last)."""
    out = obj.copy()
    for col in out.T:
        bad = np.isnan(col)
        if bad.any():  # the index of the last good value at or before each frame
            idx = np.where(~bad, np.arange(len(col)), -1)
            np.maximum.accumulate(idx, out=idx)
            col[:] = np.where(idx >= 0, col[np.maximum(idx, 0)], 0.0)
    return out


def _cut(rec: Recording, start, end, cmd_t, theta_all, tgt_t, obj_all,
         truth_all) -> Trial | None:
    t0 = start.log_time
    t1 = end.log_time if end is not None else int(cmd_t[-1])
    lo, hi = np.searchsorted(cmd_t, t0, "left"), np.searchsorted(cmd_t, t1, "right")
    if hi - lo < 2:
        return None
    t_ns = cmd_t[lo:hi]
    # the target seen at or just before each command's time
    k = np.clip(np.searchsorted(tgt_t, t_ns, "right") - 1, 0, len(tgt_t) - 1)
    d = start.data
    outcome = end.data["event"] if end is not None else "abort"
    place, along = None, None
    truth_t, truth = truth_all
    i = int(np.searchsorted(truth_t, t0))
    if i < len(truth):  # where the simulated object lay at the trial's start
        x, y = truth[i].data["object"][:2]
        place = (float(x), float(y), float(truth[i].data.get("object_yaw_deg") or 0.0))
        # and at each step (the truth logged at or just before each command)
        j = np.clip(np.searchsorted(truth_t, t_ns, "right") - 1, 0, len(truth) - 1)
        along = np.array([[*truth[n].data["object"][:3],
                           np.radians(truth[n].data.get("object_yaw_deg") or 0.0)] for n in j],
                         dtype=float)
    return Trial(str(rec.path), int(d["trial"]), int(d["place"]), bool(d["guidance"]), outcome,
                 t_ns, obj_all[k], theta_all[lo:hi], place, truth=along)


def trials_in(rec: Recording, include_failed: bool = False) -> tuple[list[Trial], Rig | None]:
    """The trials of a recording read (:func:`trials_of`), on the arm and table of the rig
    its metadata holds, and that rig (None if it holds none)."""
    got = trials_of(rec, include_failed)
    rig = rig_file.rig_in_metadata(rec.metadata, str(rec.path))
    if rig is not None:
        arm = arm_kinematics(rig.arm)
        got = [replace(t, arm=arm, table_z=rig.sim.table_z_m) for t in got]
    law = rec.metadata.get("hgtool", {}).get("guidance_law")
    if law:
        got = [replace(t, guidance_law=law) for t in got]
    return got, rig


def load_trials(paths: Sequence[Path | str],
                include_failed: bool = False) -> tuple[list[Trial], list[Source]]:
    """Every (successful, by default) trial of the recordings, and where they came from."""
    trials: list[Trial] = []
    sources: list[Source] = []
    for path in find_recordings(paths):
        with gc_paused():  # until the recording's messages are gone again (see gc_paused)
            rec = read_recording(path, topics=TOPICS)
            if not rec.complete:
                span = (rec.messages[-1].log_time - rec.messages[0].log_time) / 1e9 if rec.messages else 0
                log.warning("%s was cut short: using its %d complete messages (%.1f s)", path,
                            len(rec.messages), span)
            got, rig = trials_in(rec, include_failed)
            complete = rec.complete
            del rec
        trials.extend(got)
        sources.append(Source(str(path), sha256(path), len(got), complete, rig))
    if not trials:
        raise BadInput("no usable trials in " + ", ".join(map(str, paths)) +
                       ("" if include_failed else " (only centred or lifted ones count; see "
                        "--include-failed)"))
    tasks = sorted({t.task for t in trials})
    if len(tasks) > 1:
        raise BadInput("the recordings hold trials of two tasks (" + " and ".join(tasks) +
                       "): a model learns one; train on each task's recordings apart")
    other = next((t for t in trials if t.arm != trials[0].arm), None)
    if other is not None:  # every arm's joints are j1..j5: their angles would be mixed
        raise BadInput(f"{other.source}: recorded on another arm than {trials[0].source} (their "
                       "rigs' [arm.kinematics]): a model drives one; train on each arm's apart")
    return trials, sources


def settled(trial: Trial, steps: int) -> Trial:
    """The trial with ``steps`` more steps of holding still at its end.

    Without the settling tail (``trials.settle_s`` = 0, or a recording from before it), a
    trial ends 0.1 s after the object reaches the centre, too soon for a net to learn
    that a centred object means *stop*; a person who has centred it does hold still, and
    while the arm is still the view does not change. Only centred trials are extended, and
    lifted ones (a grasp trial ends the moment the object has been held up 1 s: a person
    goes on holding it, and a model that never saw that lets go).
    """
    if steps <= 0 or trial.outcome not in SUCCESS:
        return trial
    period = int(np.median(np.diff(trial.t_ns))) if trial.steps else 33_333_333
    t_ns = np.concatenate([trial.t_ns, trial.t_ns[-1] + period * np.arange(1, steps + 1)])
    def longer(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], steps, 0)])

    return replace(trial, t_ns=t_ns, obj=longer(trial.obj), theta=longer(trial.theta),
                   force=None if trial.force is None else longer(trial.force),
                   truth=None if trial.truth is None else longer(trial.truth),
                   gripper_reported=None if trial.gripper_reported is None
                   else longer(trial.gripper_reported))


def idle_start(trial: Trial) -> int:
    """How many steps the trial begins with before its first commanded movement (the
    person deciding which way to push, the arm held still)."""
    moved = np.flatnonzero(np.any(np.abs(np.diff(trial.theta, axis=0)) > 1e-9, axis=1))
    return int(moved[0]) if moved.size else 0


def without_idle_start(trial: Trial) -> Trial:
    """The trial from the last still step before its first movement on.

    While a person decides which way to push, the view does not change and neither do the
    commands: those steps teach a model that an offset at rest means *stay*, which it
    cannot tell from the offset at rest that means *go* (when they end depends on the
    person, not on anything the model sees). The model learns the movement; when it
    starts is not a thing to copy."""
    k = idle_start(trial)
    if k == 0:
        return trial
    return replace(trial, t_ns=trial.t_ns[k:], obj=trial.obj[k:], theta=trial.theta[k:],
                   force=None if trial.force is None else trial.force[k:],
                   target=None if trial.target is None else trial.target[k:],
                   truth=None if trial.truth is None else trial.truth[k:],
                   gripper_reported=None if trial.gripper_reported is None
                   else trial.gripper_reported[k:])


def recorded_rig(trials: Sequence[Trial], sources: Sequence[Source]) -> Rig | None:
    """The rig the first trial's recording was made on (its metadata's rig file), if it
    says: read with the recording by :func:`load_trials`, not read again."""
    return next((s.rig for s in sources if s.path == trials[0].source), None)


def camera_geometry(rig: Rig | None) -> dict[str, Any]:
    """The rig's camera as its recordings describe it (from their metadata, if present)."""
    if rig is None:
        return {}
    intr = rig_intrinsics(rig)
    return {"width": intr.width, "height": intr.height, "f_px": intr.f,
            "fov_diag_deg": rig.camera.fov_diag_deg, "camera_offset_m": rig.arm.camera_offset_m,
            "kinematics": rig.arm.kinematics.model_dump(mode="json")}
