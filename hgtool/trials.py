"""The trial protocol: which trials, at which places, with or without guidance; and when
a trial is over.

A trial starts with its first frame. It ends *centred* once the object's centre has stayed
inside the centre area '□' for ``hold_s``, or with a *timeout*. The time to centre runs
from the first frame to the start of that final stay.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hgtool.arm_model import CameraMount, JointLimits, PlanarPose, camera_pose, planar_ik
from hgtool.errors import BadInput
from hgtool.guidance.divided_force import sigma_problem
from hgtool.guidance.vision import Target
from hgtool.pinhole import Intrinsics, backproject_to_plane, offset_in_view, to_camera
from hgtool.rig import PlaceCfg, Rig

log = logging.getLogger(__name__)

GuidanceMode = Literal["on", "off", "alternate"]


@dataclass(frozen=True)
class TrialSpec:
    index: int  # 0-based
    place: int  # index into the places
    guided: bool


def plan_trials(trials: int, places: int, guidance: GuidanceMode) -> list[TrialSpec]:
    """Trial i at place i mod K (the paper's rotation over its five places)."""
    def guided(i: int) -> bool:
        return guidance == "on" or (guidance == "alternate" and i % 2 == 0)

    return [TrialSpec(i, i % places, guided(i)) for i in range(trials)]


def resolve_places(rig: Rig, count: int | None, seed: int, intrinsics: Intrinsics,
                   mount: CameraMount, limits: JointLimits, spread: bool = True) -> list[PlaceCfg]:
    """The rig's first ``count`` places; beyond those, places drawn (seeded) from the region
    where the object starts whole in view at the home pose, off centre, and reachable.

    ``spread``: the drawn places cover that region evenly (each the candidate farthest, in
    the home view, from the places already chosen), so that a few demonstrations teach
    the whole of it; otherwise they are independent uniform draws (for testing).
    """
    places = list(rig.trials.places)
    warn_of_rig(rig, count, intrinsics, mount, limits)
    if count is None:
        return places
    if count < 1:
        raise BadInput(f"--places: expected at least 1, got {count}")
    if count <= len(places):
        return places[:count]
    rng = np.random.default_rng([seed, 0x91ACE])
    home = np.radians(rig.arm.home_deg)
    pose = camera_pose(home, mount)
    z = rig.sim.table_z_m
    margin = rig.trials.place_margin_px
    away = 3 * rig.vision.center_area_px
    w, h = intrinsics.width, intrinsics.height
    wanted = (count - len(places)) * (_SPREAD_POOL if spread else 1)
    drawn: list[tuple[float, float, PlaceCfg]] = []
    for _ in range(100_000 * (_SPREAD_POOL if spread else 1)):
        if len(drawn) >= wanted:
            break
        u, v = rng.uniform(margin, w - margin), rng.uniform(margin, h - margin)
        yaw = float(rng.uniform(-90.0, 90.0))
        if math.hypot(u - w / 2, v - h / 2) < away:
            continue
        p = backproject_to_plane(u, v, intrinsics, pose, z)
        if p is None or not _reachable(p, rig, pose[2, 3], mount, limits):
            continue
        drawn.append((u, v, PlaceCfg(x_m=round(float(p[0]), 4), y_m=round(float(p[1]), 4),
                                     yaw_deg=round(yaw, 1))))
    if len(drawn) < (count - len(places)):
        raise BadInput(f"--places {count}: could not find that many reachable places in view")
    if not spread:
        return places + [c for _, _, c in drawn]
    return places + _farthest_first(drawn, [_seen_at(c, intrinsics, pose, z) for c in places],
                                    count - len(places))


_SPREAD_POOL = 30  # candidates drawn per place, to choose spread places from


def _seen_at(place: PlaceCfg, intrinsics: Intrinsics, pose: np.ndarray, z: float) -> tuple[float, float]:
    """Where a place appears in the home view (px)."""
    u, v = intrinsics.project(to_camera(np.array([[place.x_m, place.y_m, z]]), pose))[0]
    return float(u), float(v)


def _farthest_first(candidates: list[tuple[float, float, PlaceCfg]],
                    chosen_uv: list[tuple[float, float]], count: int) -> list[PlaceCfg]:
    """Greedy farthest-point sampling in the image: ``count`` of the candidates, each the
    farthest from everything chosen so far."""
    uv = np.array([(u, v) for u, v, _ in candidates])
    gap = np.full(len(uv), np.inf)
    for c in chosen_uv:
        gap = np.minimum(gap, np.hypot(*(uv - c).T))
    picked: list[PlaceCfg] = []
    for _ in range(count):
        i = int(np.argmax(gap))
        picked.append(candidates[i][2])
        gap = np.minimum(gap, np.hypot(*(uv - uv[i]).T))
        gap[i] = -np.inf
    return picked


def _reachable(p: np.ndarray, rig: Rig, height: float, mount: CameraMount,
               limits: JointLimits) -> bool:
    """Can the camera get straight over ``p`` at ``height`` (the home pose's)?"""
    return _unreachable(p, rig, height, mount, limits) is None


def _unreachable(p: np.ndarray, rig: Rig, height: float, mount: CameraMount,
                 limits: JointLimits) -> str | None:
    """Why the camera cannot get straight over ``p`` at ``height``, or None if it can."""
    lateral = mount.offset[2]
    reach = math.sqrt(max(p[0] ** 2 + p[1] ** 2 - lateral**2, 0.0))
    lo, hi = rig.mapping.reach_min_m, rig.mapping.reach_max_m
    if not lo <= reach <= hi:
        return f"{reach:.3f} m out, outside the mapping's reach ({lo}–{hi} m, [mapping])"
    yaw = math.atan2(p[1], p[0]) + math.atan2(lateral, reach)
    q = planar_ik(PlanarPose(yaw, reach, height), mount)
    if q is None or not limits.contains(q):
        return "the arm cannot bring the camera over it within its joint limits"
    return None


def warn_of_rig(rig: Rig, count: int | None, intrinsics: Intrinsics, mount: CameraMount,
                limits: JointLimits) -> None:
    """What in the rig file makes trials fail, said once (a warning): a σ that moves the
    divided force's balance point off the centre, and :func:`warn_if_impossible` for the
    first ``count`` places (all for None; the places drawn beyond them are possible by
    construction)."""
    problem = sigma_problem(rig, intrinsics.center)
    if problem is not None:
        _warn_once(problem)
    for i, place in enumerate(rig.trials.places[:count]):
        warn_if_impossible(place, f"[trials] places[{i}]", rig, intrinsics, mount, limits)


def warn_if_impossible(place: PlaceCfg, what: str, rig: Rig, intrinsics: Intrinsics,
                       mount: CameraMount, limits: JointLimits) -> None:
    """Say so (a warning) where :func:`place_problem` finds the place impossible: its
    trials can only time out."""
    problem = place_problem(place, rig, intrinsics, mount, limits)
    if problem is not None:
        _warn_once(f"{what} ({place.x_m:.3f}, {place.y_m:.3f} m): {problem}; nobody can centre "
                   "the object there")


def _warn_once(said: str) -> None:
    """A warning, once a process: a study runs many sessions (and its workers, forked after
    the parent has said it, inherit what was said)."""
    if said not in _WARNED:
        _WARNED.add(said)
        log.warning("%s", said)


_WARNED: set[str] = set()


def place_problem(place: PlaceCfg, rig: Rig, intrinsics: Intrinsics, mount: CameraMount,
                  limits: JointLimits) -> str | None:
    """Why nobody could centre the object at ``place`` on the simulated rig, or None: the
    object's centre out of the home view (the person and the models start there, and look
    for nothing they cannot see), or where the camera cannot get over it."""
    pose = camera_pose(np.radians(rig.arm.home_deg), mount)
    p = np.array([[place.x_m, place.y_m, rig.sim.table_z_m]])
    if offset_in_view(p, intrinsics, pose) is None:
        return "not in the camera's view at the home pose"
    return _unreachable(p[0], rig, float(pose[2, 3]), mount, limits)


Outcome = Literal["centered", "timeout"]


class TrialJudge:
    """Decides, frame by frame, when a trial is over."""

    def __init__(self, center_area_px: float, hold_s: float, timeout_s: float,
                 stop_when_centered: bool = True) -> None:
        """``stop_when_centered=False``: run to the timeout whatever happens (a replay that
        takes as many steps as the teleoperated trial did); the outcome is then whether the
        object was centred at the end."""
        self.center_area_px, self.hold_s, self.timeout_s = center_area_px, hold_s, timeout_s
        self.stop_when_centered = stop_when_centered
        self.t_start = 0.0
        self.stay_start: float | None = None
        self.first_in: float | None = None  # the first frame in '□', however short the stay

    def start(self, t: float) -> None:
        self.t_start, self.stay_start, self.first_in = t, None, None

    def update(self, t: float, target: Target) -> Outcome | None:
        if target.inside(self.center_area_px):
            if self.stay_start is None:
                self.stay_start = t
            if self.first_in is None:
                self.first_in = t
        else:
            self.stay_start = None
        held = self.held(t)
        if held and self.stop_when_centered:
            return "centered"
        if t - self.t_start >= self.timeout_s:
            return "centered" if held else "timeout"
        return None

    def held(self, t: float) -> bool:
        """Whether the object has stayed in '□' for ``hold_s`` up to ``t``."""
        return self.stay_start is not None and t - self.stay_start >= self.hold_s - 1e-9

    def elapsed_ms(self, t: float) -> float:
        return (t - self.t_start) * 1000.0

    @property
    def time_to_center_ms(self) -> float:
        return math.nan if self.stay_start is None else self.elapsed_ms(self.stay_start)

    @property
    def time_to_reach_ms(self) -> float:
        """From the first frame to the first frame in '□' (NaN: never in it). Up to the
        time to centre; what lies between is time lost after the object first got there:
        overshooting, or drifting out of '□' again."""
        return math.nan if self.first_in is None else self.elapsed_ms(self.first_in)


@dataclass(frozen=True)
class Judgement:
    """How one trial of fixed length ended, judged by where the object truly was."""

    held: bool  # in '□' in every frame of the last ``last_s``: centred, and still centred
    reached: bool  # it stayed in '□' for ``hold_s`` at some time
    time_to_center_ms: float  # from the first frame to the start of the first such stay


def judge(t_s: Sequence[float] | np.ndarray, offsets: Sequence[Sequence[float]] | np.ndarray,
          center_area_px: float, hold_s: float, last_s: float) -> Judgement:
    """Judge a trial from its frame times (s) and the object's offsets from the image
    centre (px; NaN where it was out of view): the simulation's truth in a dry run, so
    that success does not depend on hgtool's own detector."""
    t = np.asarray(t_s, dtype=float)
    o = np.asarray(offsets, dtype=float).reshape(-1, 2)
    clock = TrialJudge(center_area_px, hold_s, math.inf, stop_when_centered=False)
    clock.start(float(t[0]))
    first = math.nan
    for ti, (u, v) in zip(t, o, strict=True):
        seen = not (math.isnan(u) or math.isnan(v))
        clock.update(float(ti), Target(detected=seen, offset_u=float(u), offset_v=float(v)))
        if math.isnan(first) and clock.held(float(ti)):
            first = clock.time_to_center_ms
    inside = np.all(np.abs(o) <= center_area_px, axis=1)  # NaN compares false: not inside
    tail = t > t[-1] - last_s + 1e-9
    return Judgement(bool(np.all(inside[tail])), not math.isnan(first), first)
