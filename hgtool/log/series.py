"""Per-trial time series from a recording: the object's distance from the image centre and
the end-effector's path (forward kinematics of ``/arm/state``), for figures and reports."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hgtool.arm_model import PIONEER, end_effector
from hgtool.geometry import arm_kinematics
from hgtool.log.reader import Recording
from hgtool.rig_file import rig_in_metadata


@dataclass(frozen=True)
class TrialSeries:
    trial: int
    place: int
    guided: bool
    outcome: str
    t_s: np.ndarray  # seconds since the trial's first frame
    distance_px: np.ndarray  # NaN where the object was not seen
    ee_xy: np.ndarray  # (n, 2) end-effector in the base frame, m
    time_ms: float  # time to centre (NaN unless centred)


def trial_series(rec: Recording) -> list[TrialSeries]:
    targets = rec.topic("/vision/target")
    states = rec.topic("/arm/state")
    tgt_t = np.array([m.log_time for m in targets], dtype=np.int64)
    dist = np.array([math.nan if m.data["offset_u"] is None else
                     math.hypot(m.data["offset_u"], m.data["offset_v"]) for m in targets])
    st_t = np.array([m.log_time for m in states], dtype=np.int64)
    rig = rig_in_metadata(rec.metadata, str(rec.path))
    arm = PIONEER if rig is None else arm_kinematics(rig.arm)
    out = []
    centred = rec.centrings()  # a pick's comes on the way, before it ends
    for start, ev in rec.trial_spans():
        if ev is None:
            continue
        d = ev.data
        at = centred.get(start.log_time)
        lo, hi = np.searchsorted(tgt_t, start.log_time), np.searchsorted(tgt_t, ev.log_time, "right")
        slo, shi = np.searchsorted(st_t, start.log_time), np.searchsorted(st_t, ev.log_time, "right")
        ee = np.array([end_effector([j["position"] for j in m.data["joints"][:5]], arm)[:3, 3][:2]
                       for m in states[slo:shi]]).reshape(-1, 2)
        out.append(TrialSeries(int(d["trial"]), int(d["place"]), bool(d["guidance"]), d["event"],
                               (tgt_t[lo:hi] - start.log_time) / 1e9, dist[lo:hi], ee,
                               float(at.data["elapsed_ms"]) if at is not None else math.nan))
    return out


def trial_truth(rec: Recording) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per finished trial of a simulated recording: its number, the frame times (s) and
    where the object truly projected (px from the image centre; NaN out of view), from
    ``/sim/truth``. Trials without it (a recording made before hgtool logged it, or of a
    real camera) are left out."""
    truths = [m for m in rec.topic("/sim/truth") if "object_px" in m.data]
    t_ns = np.array([m.log_time for m in truths], dtype=np.int64)
    px = np.array([m.data["object_px"] if m.data["object_px"] is not None else [math.nan] * 2
                   for m in truths], dtype=float).reshape(-1, 2)
    out = []
    for start, end in rec.trial_spans():
        if end is None:
            continue
        lo = np.searchsorted(t_ns, start.log_time, "left")
        hi = np.searchsorted(t_ns, end.log_time, "right")
        if hi > lo:
            out.append((int(start.data["trial"]), (t_ns[lo:hi] - start.log_time) / 1e9, px[lo:hi]))
    return out
