"""replay: a learned model drives the arm, closed loop through the camera.

Each step the camera's frame goes through the detector, the model gives the next joint
angles from the object's position and its own history, and the arm moves there (clamped
to its limits; the raw output is logged on ``/replay/prediction``). A dry run does this on
the simulated rig and touches no device; a live run does it on the rig file's arm and
camera, with the safety gates of :class:`PolicyController` and a confirmation first.

Every replay is recorded with the same topics as ``record``, so it can be inspected,
plotted and compared like a recording.
"""

from __future__ import annotations

import contextlib
import math
import shlex
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hgtool.errors import BadInput, RunFault
from hgtool.geometry import rig_geometry
from hgtool.guidance.mapping import make_mapping
from hgtool.learn.dataset import TOPICS as DATASET_TOPICS
from hgtool.learn.dataset import Trial, camera_geometry, load_trials, trials_in
from hgtool.learn.evaluation import TrialError, Yardsticks, ee_path, ee_path_mm, final_error
from hgtool.learn.policy import Policy
from hgtool.log.memory import MemoryLog
from hgtool.log.reader import Recording, read_recording
from hgtool.log.series import trial_truth
from hgtool.policy_controller import PolicyController, ReplayPresenter, plane_gate
from hgtool.replay_peers import Peers
from hgtool.rig import PlaceCfg, Rig
from hgtool.session import Hooks, RecordOptions, RecordResult, Session
from hgtool.trials import Judgement, judge, resolve_places, warn_if_impossible
from hgtool.visual_servo import VisualServo

JUDGED_TOPICS = ("/trial", "/sim/truth")  # what judging a run by truth reads
LAST_S = 0.5  # a fixed-length replay succeeds if the object is in '□' over its last 0.5 s
PLACES_SECONDS = 5.0  # how long each replay at a new place runs (``--steps`` overrides)


@dataclass
class ReplayTrial:
    label: str
    centered: bool  # held: in '□' over the last 0.5 s, by the simulation's truth
    time_ms: float  # to the first stay of hold_s in '□' (NaN if it never reached it)
    steps: int
    final_mm: float = math.nan
    final_pct: float = math.nan
    taught_xy: np.ndarray | None = None
    learned_xy: np.ndarray | None = None
    reached: bool = False


def quantile(values: Sequence[float], p: float) -> float | None:
    """The ``p``-th percentile of the values that are not NaN (None if there are none)."""
    ok = [v for v in values if not math.isnan(v)]
    return float(np.percentile(ok, p)) if ok else None


def ms_quantiles(times: Sequence[float]) -> dict[str, float | None]:
    """Median and p90 of times in ms, to the µs: a time is a difference of epoch seconds,
    whose floats step by 238 ns (8566.666603 for 8566.666667), as ``/trial`` rounds it."""
    out = {"median": quantile(times, 50), "p90": quantile(times, 90)}
    return {k: None if v is None else round(v, 3) for k, v in out.items()}


@dataclass
class Outcomes:
    """How the trials at a set of places ended (judged by truth): held, reached, how soon."""

    judgements: list[Judgement]

    def to_json(self) -> dict[str, Any]:
        n = max(len(self.judgements), 1)
        times = [j.time_to_center_ms for j in self.judgements if j.reached]
        return {"success_rate": sum(j.held for j in self.judgements) / n,
                "reached_rate": sum(j.reached for j in self.judgements) / n,
                "time_to_center_ms": ms_quantiles(times)}


@dataclass
class ReplayResult:
    mode: str
    out: Path | None
    trials: list[ReplayTrial]
    operator: Outcomes | None = None  # the simulated person at the same places, or in the taught trials
    baseline: Outcomes | None = None  # the hand-written visual servo at the same places
    train_places: int | None = None  # new places: how many places the model learned from
    yardsticks: Yardsticks | None = None  # recorded trials: train's figures, for the taught ones
    controller: str = "model"
    fault: str | None = None
    task: str = "center"  # grasp (live): success is lifted, its time the time to lift

    @property
    def outcomes(self) -> Outcomes:
        return Outcomes([Judgement(t.centered, t.reached, t.time_ms) for t in self.trials])

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode, "controller": self.controller,
                               "steps": sum(t.steps for t in self.trials),
                               "out": str(self.out) if self.out else None,
                               "trials": len(self.trials)}
        finals = [t.final_mm for t in self.trials if not math.isnan(t.final_mm)]
        if finals:
            out["final_error_mm"] = quantile(finals, 50)
            out["final_error_pct"] = quantile([t.final_pct for t in self.trials], 50)
        figures = self.outcomes.to_json()
        if self.task == "grasp":  # a live pick: lifted, and how soon
            figures = {"task": "grasp", "success_rate": figures["success_rate"],
                       "time_to_lift_ms": figures["time_to_center_ms"]}
        out.update(figures)
        if self.operator is not None:  # the same judgement of the person
            out.update({f"operator_{k}": v for k, v in self.operator.to_json().items()})
        if self.baseline is not None:
            out["baseline"] = self.baseline.to_json()
        y = self.yardsticks
        if y is not None and y.repeats:
            out["repeat_error_pct"] = quantile([e.final_pct for e in y.repeats], 50)
            out["repeat_mean_error_pct"] = quantile([e.final_pct for e in y.repeat_mean], 50)
        if y is not None and y.servo_step:
            out["servo_step_pct"] = quantile([e.final_pct for e in y.servo_step], 50)
            out["servo_rounding_pct"] = quantile([e.final_pct for e in y.servo_rounding], 50)
        if self.train_places is not None:
            out["train_places"] = self.train_places
        return out


def trained_places(policy: Policy | None) -> list[list[float]]:
    """Where the objects of a model's training trials lay (x, y m): new places keep away."""
    return [] if policy is None else list(policy.header.get("train_places", []))


def held_out_trials(policy: Policy, trials: Sequence[Trial]) -> list[Trial]:
    """The trials (of a recording) that the model held out in training."""
    held = {(Path(s).name, i) for s, i in policy.header.get("val_trials", [])}
    return [t for t in trials if (Path(t.source).name, t.index) in held]


def new_place_gap_m(taken: Sequence[Sequence[float]]) -> float:
    """Half the training places' median spacing (m): how far a new place keeps from each
    where 2 cm leaves none (a small arm's view, covered evenly by its 20 places, has no
    spot 2 cm from all of them; halfway between two is new)."""
    if len(taken) < 2:
        return 0.02
    xy = np.asarray(taken, dtype=float)[:, :2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(xy)) * 1e9
    return min(0.02, 0.5 * float(np.median(d.min(axis=1))))


def draw_new_places(rig: Rig, taken: Sequence[Sequence[float]], count: int,
                    seed: int) -> list[PlaceCfg]:
    """``count`` places from where the object starts in view, none within 2 cm of a place
    in ``taken`` (x, y: the training places), or, where that leaves too few, none within
    :func:`new_place_gap_m`."""
    intr, mount, limits = rig_geometry(rig)
    one = rig.model_copy(update={"trials": rig.trials.model_copy(
        update={"places": rig.trials.places[:1]})})
    fresh: list[PlaceCfg] = []
    for gap in (0.02, new_place_gap_m(taken)):
        for pool_size in (4 * count, 16 * count, 64 * count):  # more until enough are far enough
            pool = resolve_places(one, 1 + pool_size, seed + 7919, intr, mount, limits,
                                  spread=False)[1:]
            fresh = [p for p in pool
                     if all(math.hypot(p.x_m - x, p.y_m - y) > gap for x, y in taken)]
            if len(fresh) >= count:
                return fresh[:count]
    raise BadInput(f"--places {count}: only {len(fresh)} places found away from the training ones")


def judged(rig: Rig, recording: Path | Recording, last_s: float = LAST_S) -> dict[int, Judgement]:
    """Every trial of a simulated recording (a file, or one read) by its number, judged by
    where the object truly projected (``/sim/truth``), not by what the detector made of it."""
    rec = recording if isinstance(recording, Recording) else \
        read_recording(recording, topics=JUDGED_TOPICS)
    return {index: judge(t_s, offsets, rig.vision.center_area_px, rig.trials.hold_s, last_s)
            for index, t_s, offsets in trial_truth(rec)}


ControllerFactory = Callable[[Session], Any]


def policy_controller(policy: Policy, rig: Rig,
                      obj: Sequence[np.ndarray] | None = None) -> ControllerFactory:
    """The model as a dry run's controller: a bad output fails its trial, not the run."""
    return lambda s: PolicyController(policy, s.limits, obj=obj, fps=rig.camera.fps,
                                      max_step_rad=max_step_rad(rig), strict=False,
                                      **plane_gate(s, rig))


def max_step_rad(rig: Rig) -> float:
    """The most one model step may move a joint: the rig's ``[replay] max_joint_rate_deg_s``
    over one frame."""
    return math.radians(rig.replay.max_joint_rate_deg_s) / rig.camera.fps


def visual_servo(rig: Rig) -> ControllerFactory:
    """The hand-written baseline, through the rig's teleoperation mapping."""
    return lambda s: VisualServo(make_mapping(rig.mapping, s.mount, s.limits), rig.baseline)


CONTROLLERS = ("model", "visual-servo")


def run_at(rig: Rig, places: list[PlaceCfg], out: Path, *, seed: int, steps: list[int] | None,
           controller: ControllerFactory | None = None,
           command: str | None = None, task: str = "center",
           memory: MemoryLog | None = None) -> RecordResult:
    """A dry run at ``places``: ``controller`` drives the simulated arm (``None``: the
    simulated person, guided, as in a recording), for ``steps`` frames a trial (``None``:
    each trial as the person's protocol ends it), at the ``task``; recorded to ``out``, or
    kept in ``memory`` instead (``out`` then only names it)."""
    opts = RecordOptions(out=out, trials=len(places), guidance="off" if controller else "on",
                         seed=seed, command=command or shlex.join(["hgtool", *sys.argv[1:]]),
                         task=task)
    hooks = Hooks(controller=controller,
                  presenter=(lambda s: ReplayPresenter(s.world)) if controller else None,
                  places=places, steps=steps,
                  log=None if memory is None else memory.opened)
    return Session(rig, opts, hooks=hooks).run()


def judged_at(rig: Rig, places: list[PlaceCfg], steps: int, seed: int,
              controller: ControllerFactory | None, command: str) -> Outcomes:
    """Run at ``places`` for ``steps`` frames each (kept in memory) and judge them."""
    memory = MemoryLog(JUDGED_TOPICS)
    result = run_at(rig, places, Path("run.mcap"), seed=seed, steps=[steps] * len(places),
                    controller=controller, command=command, memory=memory)
    if result.fault:
        raise RunFault(f"{command}: {result.fault}")
    return Outcomes(list(judged(rig, memory.recording()).values()))


@dataclass(frozen=True)
class PeerRuns:
    """What a replay at new places is compared with (run beside it: :mod:`hgtool.replay_peers`):
    the simulated person and, with ``baseline``, the visual servo at ``spots``, ``steps``
    frames each, from ``seed``; ``command`` names them in their faults."""

    rig: Rig
    spots: list[PlaceCfg]
    steps: int
    seed: int
    baseline: bool
    command: str

    def run(self) -> tuple[Outcomes, Outcomes | None]:
        """The person's judged runs, and the visual servo's (None without ``baseline``)."""
        person = judged_at(self.rig, self.spots, self.steps, self.seed, None, self.command)
        servo = judged_at(self.rig, self.spots, self.steps, self.seed, visual_servo(self.rig),
                          self.command) if self.baseline else None
        return person, servo


def replay_at(rig: Rig, spots: list[PlaceCfg], lengths: list[int] | None, out: Path | None,
              drive: ControllerFactory, seed: int,
              taught: Sequence[Trial] = ()) -> tuple[list[ReplayTrial], str | None]:
    """``drive`` at ``spots`` for ``lengths`` frames each (recorded to ``out``; None: kept
    in memory): each trial judged by truth, and, for the ``taught`` trials it replays, its
    end against the person's (the paper's figure, closed loop)."""
    topics = sorted({*JUDGED_TOPICS, *DATASET_TOPICS})
    if out is None:
        memory = MemoryLog(topics)
        result = run_at(rig, spots, Path("replay.mcap"), seed=seed, steps=lengths,
                        controller=drive, memory=memory)
        rec = memory.recording()
    else:
        result = run_at(rig, spots, out, seed=seed, steps=lengths, controller=drive)
        rec = read_recording(out, topics=topics)
    verdicts = judged(rig, rec) if lengths is not None else {}
    learned = {t.index: t for t in trials_in(rec, include_failed=True)[0]}
    trials = []
    for i, r in enumerate(result.trials):
        lt = learned.get(i)
        learned_path = ee_path(lt) if lt else None
        v = verdicts.get(i) or Judgement(r.centered, r.centered, r.time_ms)
        where = spots[i]  # with the yaw: two new places can lie a millimetre apart
        rt = ReplayTrial(f"place {where.x_m:.3f}, {where.y_m:.3f}, {where.yaw_deg:.0f}°", v.held,
                         v.time_to_center_ms, lt.steps if lt else 0,
                         learned_xy=learned_path[:, :2] if learned_path is not None else None,
                         reached=v.reached)
        if taught and learned_path is not None:
            tt = taught[i]
            taught_path = ee_path(tt)
            rt.label = f"trial {tt.index + 1}"
            rt.final_mm, rt.final_pct, _ = final_error(learned_path[-1], taught_path)
            rt.taught_xy = taught_path[:, :2]
        trials.append(rt)
    return trials, result.fault


def closed_loop_errors(policy: Policy, rig: Rig, taught: Sequence[Trial],
                       seed: int = 0) -> list[TrialError]:
    """The paper's end error of ``taught`` (simulated) trials with the model driving from
    each one's start, closed loop through the camera, for as many steps as the person took."""
    spots = [PlaceCfg(x_m=t.object_place[0], y_m=t.object_place[1], yaw_deg=t.object_place[2])
             for t in taught if t.object_place is not None]
    if len(spots) != len(taught) or not taught:
        return []
    trials, fault = replay_at(rig, spots, [t.steps for t in taught], None,
                              policy_controller(policy, rig), seed, taught)
    if fault:
        raise RunFault(f"the held-out trials' dry run failed: {fault}")
    return [TrialError(t.source, t.index, r.final_mm, r.final_pct, ee_path_mm(t))
            for t, r in zip(taught, trials, strict=True)]


def check_trained_rig(policy: Policy, rig: Rig, model: Path) -> None:
    """A model drives the arm it learned on: the camera's place and the arm's geometry its
    recordings were made with (in its header) must be this rig's. Older models do not say."""
    trained = policy.header.get("camera")
    if not isinstance(trained, dict):
        return
    mine = camera_geometry(rig)
    for key, what in (("kinematics", "arm's geometry ([arm.kinematics])"),
                      ("camera_offset_m", "camera's place on the gripper ([arm] camera_offset_m)")):
        if key in trained and trained[key] != mine[key]:
            raise BadInput(f"{model}: learned on a rig with another {what} than this one's: "
                           "give the rig file its recordings were made on (--config)")


def dry_run(policy: Policy | None, rig: Rig, out: Path, *, recording: Path | None = None,
            trial: int | None = None, held_out: bool = False, place: tuple[float, float] | None = None,
            places: int | None = None, steps: int | None = None, seed: int = 0,
            open_loop: bool = False, controller: str = "model",
            baseline: bool = True) -> ReplayResult:
    """Replay on the simulated rig; see the module's docs for the modes. ``controller``:
    the model, or the hand-written visual servo in its place; ``baseline``: at new places,
    also run the visual servo there (and, always, the simulated person). ``policy`` may be
    None with the visual servo alone. ``trial``: the recording's own index, from 0 (the
    CLI's ``--trial N``, numbered as ``inspect`` lists them, is N − 1)."""
    if controller not in CONTROLLERS:
        raise BadInput(f"--controller: expected one of {', '.join(CONTROLLERS)}, got {controller!r}")
    taught: list[Trial] = []
    recorded: list[Trial] = []
    if recording is not None:
        recorded = load_trials([recording], include_failed=True)[0]
        taught = held_out_trials(policy, recorded) if held_out and policy is not None else \
            [t for t in recorded if t.index == trial]
        if not taught:
            what = ("held-out trials of this model" if held_out else
                    "trial named (give trial or held_out)" if trial is None else f"trial {trial + 1}")
            raise BadInput(f"{recording}: no {what}")
        if any(t.object_place is None for t in taught):
            raise BadInput(f"{recording}: no /sim/truth: a dry run needs a simulated recording "
                           "to know where the object lay")
        spots = [PlaceCfg(x_m=t.object_place[0], y_m=t.object_place[1], yaw_deg=t.object_place[2])
                 for t in taught if t.object_place]
        lengths = [t.steps for t in taught]
    elif open_loop:
        raise BadInput("--open-loop replays a recorded trial: give --recording and --trial")
    elif place is not None:
        spots, lengths = [PlaceCfg(x_m=place[0], y_m=place[1])], None
        warn_if_impossible(spots[0], "--place", rig, *rig_geometry(rig))
    else:
        spots = draw_new_places(rig, trained_places(policy), places or 20, seed)
        lengths = [round(PLACES_SECONDS * rig.camera.fps)] * len(spots)
    if steps is not None:
        lengths = [steps] * len(spots)
    obj = [t.obj for t in taught] if open_loop else None
    if controller == "model" and policy is None:
        raise BadInput("replay: the model drives: give a model file")
    drive = policy_controller(policy, rig, obj) if policy is not None and controller == "model" \
        else visual_servo(rig)
    new = recording is None and place is None  # new places (20 unless --places says)
    # at new places the person and the visual servo run there too, on the other core
    with Peers(PeerRuns(rig, spots, lengths[0], seed, baseline and controller == "model",
                        "replay: at the same places")) if new and lengths \
            else contextlib.nullcontext() as peers:
        trials, fault = replay_at(rig, spots, lengths, out, drive, seed, taught)
        compared = peers.result() if peers is not None and fault is None else None
    mode = "open-loop" if open_loop else "dry-run"
    res = ReplayResult(mode, out, trials, controller=controller, fault=fault)
    if taught:  # what the person's own repeats and the arm's step allow
        res.yardsticks = Yardsticks.of(taught, [t for t in recorded if t.centered])
        if steps is None and recording is not None:  # as long as the person's: judged alike
            mine = judged(rig, recording)
            res.operator = Outcomes([mine[t.index] for t in taught if t.index in mine])
    if compared is not None:
        res.operator, res.baseline = compared
    if new:
        res.train_places = len(trained_places(policy)) if policy is not None else None
    return res
